"""Compositing along rays (NeRF, 004 Eqs. 7–10): weights w_i = T_i (1 − exp(−σ_i δ_i)).

Rendering is small pure functions on flat (R, S) tensors: R rays, S samples per ray sorted by t.
"""

from __future__ import annotations

import torch

from nerftwin.errors import InputError

BACKGROUNDS = ("white", "black", "random", "learned")
"""Background modes: a fixed colour, a random colour per ray (training only), or a learned colour."""


def alphas(sigma: torch.Tensor, deltas: torch.Tensor) -> torch.Tensor:
    """α_i = 1 − exp(−σ_i δ_i). sigma, deltas: (R, S) → (R, S)."""
    return 1.0 - torch.exp(-sigma * deltas)


def transmittance(sigma: torch.Tensor, deltas: torch.Tensor) -> torch.Tensor:
    """T_i = exp(−Σ_{j<i} σ_j δ_j) (Eq. 8), the light left when reaching sample i. (R, S) → (R, S)."""
    optical = sigma * deltas
    exclusive = torch.cumsum(optical, dim=-1) - optical
    return torch.exp(-exclusive)


def compositing_weights(sigma: torch.Tensor, deltas: torch.Tensor) -> torch.Tensor:
    """w_i = T_i α_i (Eq. 10's weights). sigma, deltas: (R, S) → (R, S), Σ_i w_i ≤ 1."""
    return transmittance(sigma, deltas) * alphas(sigma, deltas)


def composite(weights: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """Σ_i w_i v_i. weights (R, S), values (R, S, C) → (R, C)."""
    return torch.einsum("rs,rsc->rc", weights, values)


def expected_depth(weights: torch.Tensor, t: torch.Tensor, near: torch.Tensor, far: torch.Tensor) -> torch.Tensor:
    """Expected termination distance given that the ray terminates: Σ w_i t_i / Σ w_i.

    Clipped to [near, far]; a ray with no weight at all gets ``far``. Returns (R,).
    """
    acc = weights.sum(dim=-1)
    depth = (weights * t).sum(dim=-1) / acc.clamp_min(1e-10)
    depth = torch.where(acc > 1e-10, depth, far)
    return torch.minimum(torch.maximum(depth, near), far)


def _first_reaching(
    cumulative: torch.Tensor, level: torch.Tensor | float, t: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """t of the first sample whose accumulated weight reaches ``level`` (R,), and whether any does (R,).

    cumulative, t: (R, S); level: a scalar or (R, 1).
    """
    reached = cumulative >= level
    index = torch.argmax(reached.to(torch.int8), dim=-1)
    return torch.gather(t, -1, index[:, None])[:, 0], reached.any(dim=-1)


def median_depth(weights: torch.Tensor, t: torch.Tensor, far: torch.Tensor) -> torch.Tensor:
    """t of the first sample at which the accumulated weight reaches 0.5; ``far`` if it never does. (R,)."""
    depth, reached = _first_reaching(torch.cumsum(weights, dim=-1), 0.5, t)
    return torch.where(reached, depth, far)


def depth_spread(weights: torch.Tensor, t: torch.Tensor, far: torch.Tensor) -> torch.Tensor:
    """Interquartile range of the termination distance given that the ray terminates (R,): the t of
    the first sample at which the accumulated weight reaches 3/4 of the ray's accumulation, less that
    at 1/4. Small on a ray that meets a sharp surface, long on one whose weight is smeared through a
    haze; 0 for a ray with no weight (``far`` − ``far``). weights, t: (R, S)."""
    cumulative = torch.cumsum(weights, dim=-1)
    acc = cumulative[:, -1:]
    upper, _ = _first_reaching(cumulative, 0.75 * acc - 1e-12, t)
    lower, _ = _first_reaching(cumulative, 0.25 * acc - 1e-12, t)
    weighted = acc[:, 0] > 1e-6
    return torch.where(weighted, upper, far) - torch.where(weighted, lower, far)


def volume_render(
    rgb: torch.Tensor,
    sigma: torch.Tensor,
    t: torch.Tensor,
    deltas: torch.Tensor,
    near: torch.Tensor,
    far: torch.Tensor,
    background: torch.Tensor,
) -> dict[str, torch.Tensor]:
    """Composite per-sample colours and densities into pixels (Eqs. 7–10).

    Args:
        rgb: (R, S, 3) sample colours; sigma: (R, S) densities.
        t: (R, S) sample distances; deltas: (R, S) interval lengths δ_i.
        near, far: (R,) ray bounds (for clipping the depths).
        background: (R, 3) colour seen through what the ray does not absorb.

    Returns:
        "rgb" (R, 3) = Σ w_i c_i + (1 − Σ w_i)·background, "accumulation" (R,), "depth" (R,)
        expected, "depth_median" (R,), "depth_spread" (R,) (``depth_spread``), "weights" (R, S).
    """
    weights = compositing_weights(sigma, deltas)
    acc = weights.sum(dim=-1)
    colour = composite(weights, rgb) + (1.0 - acc)[:, None] * background
    return {
        "rgb": colour,
        "accumulation": acc,
        "depth": expected_depth(weights, t, near, far),
        "depth_median": median_depth(weights, t, far),
        "depth_spread": depth_spread(weights, t, far),
        "weights": weights,
    }


def background_colours(
    kind: str,
    n: int,
    device: torch.device | str = "cpu",
    generator: torch.Generator | None = None,
    learned: torch.Tensor | None = None,
) -> torch.Tensor:
    """(n, 3) background colours for ``kind`` in ``BACKGROUNDS``.

    "random" draws a uniform colour per ray from ``generator`` (on the generator's device);
    "learned" broadcasts ``learned`` (3,) and keeps its gradient.
    """
    if kind == "white":
        return torch.ones(n, 3, device=device)
    if kind == "black":
        return torch.zeros(n, 3, device=device)
    if kind == "random":
        gen_device = generator.device if generator is not None else device
        return torch.rand(n, 3, generator=generator, device=gen_device).to(device)
    if kind == "learned":
        if learned is None:
            raise InputError("a learned background needs the model's learned colour")
        return learned.to(device)[None, :].expand(n, 3)
    raise InputError(f"background must be one of {', '.join(BACKGROUNDS)}, got {kind!r}")
