"""Where to sample along rays: ray/box bounds, stratified samples with jitter, importance resampling.

Samples are distances t (R, S) along unit-direction rays, sorted; ``sample_deltas`` gives the
interval lengths δ_i that compositing needs (δ_i = t_{i+1} − t_i, and far − t_S for the last).
"""

from __future__ import annotations

import numpy as np
import torch

from nerftwin.errors import InputError

SPACINGS = ("linear", "disparity", "piecewise")
"""Sample spacing: uniform in t; uniform in 1/t; or piecewise (uniform in g(t) = t/2 for t < 1 and
1 − 1/(2t) beyond, as nerfstudio's lin-disp sampler): half the range inside the unit scene box,
half out to the far plane, for unbounded, contracted scenes."""


def ray_aabb(
    origins: torch.Tensor, directions: torch.Tensor, box_min: torch.Tensor, box_max: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Entry and exit distances of rays through an axis-aligned box (slab method).

    Args:
        origins, directions: (R, 3).
        box_min, box_max: (3,).

    Returns:
        t_enter (R,) clamped at 0 and t_exit (R,); rays that miss have t_exit ≤ t_enter.
    """
    safe = torch.where(directions.abs() < 1e-12, torch.full_like(directions, 1e-12), directions)
    inv = 1.0 / safe
    t0 = (box_min - origins) * inv
    t1 = (box_max - origins) * inv
    t_enter = torch.minimum(t0, t1).amax(dim=-1).clamp_min(0.0)
    t_exit = torch.maximum(t0, t1).amin(dim=-1)
    return t_enter, t_exit


def _spaced(near: torch.Tensor, far: torch.Tensor, u: torch.Tensor, spacing: str) -> torch.Tensor:
    """Map fractions u (R, S) in [0, 1] to distances between near and far (R,)."""
    near, far = near[:, None], far[:, None]
    if spacing == "linear":
        return near + (far - near) * u
    if spacing == "disparity":
        if (near <= 0).any():
            raise InputError("disparity spacing needs near > 0")
        return 1.0 / ((1.0 - u) / near + u / far)
    if spacing == "piecewise":
        g = lambda t: torch.where(t < 1.0, 0.5 * t, 1.0 - 0.5 / t.clamp_min(1e-12))  # noqa: E731
        s = g(near) + (g(far) - g(near)) * u
        return torch.where(s < 0.5, 2.0 * s, 0.5 / (1.0 - s).clamp_min(1e-12))
    raise InputError(f"spacing must be one of {', '.join(SPACINGS)}, got {spacing!r}")


def _stratified_unit(
    r: int, n_samples: int, like: torch.Tensor, perturb: bool, generator: torch.Generator | None
) -> torch.Tensor:
    """(r, n_samples) positions in [0, 1): bin k's centre, or a uniform draw in bin k when ``perturb``."""
    base = torch.arange(n_samples, dtype=like.dtype, device=like.device)
    if perturb:
        gen_device = generator.device if generator is not None else like.device
        jitter = torch.rand(r, n_samples, generator=generator, device=gen_device, dtype=like.dtype).to(like.device)
    else:
        jitter = torch.full((r, n_samples), 0.5, dtype=like.dtype, device=like.device)
    return (base + jitter) / n_samples


def stratified_samples(
    near: torch.Tensor,
    far: torch.Tensor,
    n_samples: int,
    perturb: bool = False,
    generator: torch.Generator | None = None,
    spacing: str = "linear",
) -> torch.Tensor:
    """S samples per ray, one in each of S equal strata between near and far (NeRF Eq. 6).

    Args:
        near, far: (R,) bounds.
        perturb: draw each sample uniformly inside its stratum (training); otherwise take the
            stratum centres (deterministic rendering).
        spacing: strata equal in t ("linear") or in 1/t ("disparity").

    Returns:
        (R, S) sorted distances.
    """
    if n_samples < 1:
        raise InputError(f"the number of samples must be at least 1, got {n_samples}")
    return _spaced(near, far, _stratified_unit(len(near), n_samples, near, perturb, generator), spacing)


def sample_deltas(t: torch.Tensor, far: torch.Tensor) -> torch.Tensor:
    """δ_i = t_{i+1} − t_i, and far − t_S for the last sample (Eq. 8 with a finite far bound). (R, S)."""
    return torch.cat([t[:, 1:] - t[:, :-1], (far[:, None] - t[:, -1:]).clamp_min(0.0)], dim=-1)


def bin_edges(t: torch.Tensor, near: torch.Tensor, far: torch.Tensor) -> torch.Tensor:
    """(R, S + 1) bin edges around samples t (R, S): near, the midpoints, far."""
    mids = 0.5 * (t[:, 1:] + t[:, :-1])
    return torch.cat([near[:, None], mids, far[:, None]], dim=-1)


def sample_pdf(
    edges: torch.Tensor,
    weights: torch.Tensor,
    n_samples: int,
    perturb: bool = False,
    generator: torch.Generator | None = None,
    padding: float = 1e-5,
) -> torch.Tensor:
    """Hierarchical (importance) sampling: draw t from the piecewise-constant pdf ∝ weights.

    Args:
        edges: (R, S + 1) sorted bin edges.
        weights: (R, S) non-negative bin weights (the coarse compositing weights).
        n_samples: samples to draw per ray.
        perturb: stratified random fractions (training); otherwise evenly spaced fractions
            (j + 0.5) / n, which makes rendering deterministic.
        padding: added to every weight so that empty rays sample uniformly.

    Returns:
        (R, n_samples) sorted distances, without gradient.
    """
    return invert_cdf(edges, weights, _stratified_unit(len(edges), n_samples, edges, perturb, generator), padding)


def invert_cdf(edges: torch.Tensor, weights: torch.Tensor, u: torch.Tensor, padding: float = 1e-5) -> torch.Tensor:
    """Distances at which the piecewise-linear CDF of ``weights`` over ``edges`` reaches ``u``.

    Args:
        edges: (R, S + 1) sorted bin edges; weights: (R, S) ≥ 0; u: (R, n) fractions in [0, 1].

    Returns:
        (R, n) distances, without gradient.
    """
    weights = weights.detach() + padding
    pdf = weights / weights.sum(dim=-1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[:, :1]), torch.cumsum(pdf, dim=-1)], dim=-1).clamp_max(1.0)
    u = u.contiguous()
    above = torch.searchsorted(cdf.contiguous(), u, right=True).clamp(1, cdf.shape[-1] - 1)
    below = above - 1
    cdf_lo, cdf_hi = torch.gather(cdf, -1, below), torch.gather(cdf, -1, above)
    edge_lo, edge_hi = torch.gather(edges, -1, below), torch.gather(edges, -1, above)
    span = cdf_hi - cdf_lo
    fraction = torch.where(span > 1e-12, (u - cdf_lo) / span.clamp_min(1e-12), torch.zeros_like(u))
    return (edge_lo + fraction * (edge_hi - edge_lo)).detach()


def sample_pdf_reference(edges: np.ndarray, weights: np.ndarray, u: np.ndarray, padding: float = 1e-5) -> np.ndarray:
    """Slow, obviously correct twin of ``invert_cdf``: inverse CDF by ``np.interp``, ray by ray.

    Args:
        edges: (R, S + 1); weights: (R, S); u: (R, n) fractions in [0, 1].

    Returns:
        (R, n) distances.
    """
    out = np.empty_like(u, dtype=np.float64)
    for r in range(len(edges)):
        w = weights[r].astype(np.float64) + padding
        cdf = np.concatenate([[0.0], np.cumsum(w / w.sum())])
        out[r] = np.interp(u[r], cdf, edges[r])
    return out


def filter_weights(weights: torch.Tensor) -> torch.Tensor:
    """mip-NeRF's 2-tap max then 2-tap blur of bin weights: w'_k = ½(max(w_{k−1}, w_k) + max(w_k, w_{k+1})).

    Point samples cannot tell where inside an interval a surface starts, so the bin before the first
    dense sample gets weight too and importance samples straddle the surface. (R, S) → (R, S).
    """
    padded = torch.cat([weights[:, :1], weights, weights[:, -1:]], dim=-1)
    left = torch.maximum(padded[:, :-2], padded[:, 1:-1])
    right = torch.maximum(padded[:, 1:-1], padded[:, 2:])
    return 0.5 * (left + right)


def merge_samples(t_a: torch.Tensor, t_b: torch.Tensor) -> torch.Tensor:
    """Union of two sample sets, sorted per ray. (R, A), (R, B) → (R, A + B)."""
    return torch.sort(torch.cat([t_a, t_b], dim=-1), dim=-1).values
