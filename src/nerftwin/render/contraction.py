"""Scene contraction (002 Eq. 2, mip-NeRF 360): unbounded space squeezed into a ball of radius 2.

f(x) = x for ‖x‖ ≤ 1, else (2 − 1/‖x‖)(x/‖x‖). The L2 norm gives a ball; the L∞ norm (as
nerfstudio's ``order=inf``) a cube, which keeps an axis-aligned scene box [−1, 1]³ exactly.
"""

from __future__ import annotations

import torch

from nerftwin.errors import InputError

CONTRACTIONS = ("none", "l2", "linf")
"""Contraction kinds: none (bounded scene), l2 (ball of radius 2), linf (cube of half-size 2)."""


def contract(x: torch.Tensor, kind: str = "l2") -> torch.Tensor:
    """Contract points: identity inside the unit ball (or cube), radius < 2 outside.

    Args:
        x: (N, 3) points in the normalised frame (the scene box maps into [−1, 1]³).
        kind: "l2", "linf" or "none".

    Returns:
        (N, 3) contracted points, all with norm < 2.
    """
    if kind == "none":
        return x
    if kind == "l2":
        norm = torch.linalg.vector_norm(x, dim=-1, keepdim=True)
    elif kind == "linf":
        norm = x.abs().amax(dim=-1, keepdim=True)
    else:
        raise InputError(f"contraction must be one of {', '.join(CONTRACTIONS)}, got {kind!r}")
    safe = norm.clamp_min(1.0)
    return torch.where(norm <= 1.0, x, (2.0 - 1.0 / safe) * (x / safe))
