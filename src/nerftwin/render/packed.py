"""Compositing on packed samples (nerfacc-style): M samples of R rays in flat (M,) tensors.

``ray`` (M,) gives each sample's ray; the samples of a ray are contiguous and in increasing t. Every
function is the packed twin of a dense one in ``render.volume`` (which works on (R, S) tensors) and
is tested against it; rays may hold any number of samples, none included.
"""

from __future__ import annotations

import torch


def exclusive_cumsum(values: torch.Tensor, ray: torch.Tensor, n_rays: int) -> torch.Tensor:
    """(M,) per-ray sum of ``values`` (M,) over the samples before each one.

    Summed in float64, so long packed lists keep their precision.
    """
    v = values.double()
    before = torch.cumsum(v, dim=0) - v  # running total before each sample
    first = torch.ones_like(ray, dtype=torch.bool)
    first[1:] = ray[1:] != ray[:-1]
    start = torch.zeros(n_rays, dtype=v.dtype, device=v.device)
    start = start.index_put((ray[first],), before[first])
    return (before - start[ray]).to(values.dtype)


def transmittance(optical: torch.Tensor, ray: torch.Tensor, n_rays: int) -> torch.Tensor:
    """(M,) T_i = exp(−Σ_{j<i} σ_j δ_j) from each sample's optical depth σ_i δ_i (M,)."""
    return torch.exp(-exclusive_cumsum(optical, ray, n_rays))


def compositing_weights(
    sigma: torch.Tensor, delta: torch.Tensor, ray: torch.Tensor, n_rays: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Weights w_i = T_i (1 − exp(−σ_i δ_i)) (M,), with the transmittance T_i (M,) and σ_i δ_i (M,)."""
    optical = sigma * delta
    trans = transmittance(optical, ray, n_rays)
    return trans * (1.0 - torch.exp(-optical)), trans, optical


def sum_per_ray(values: torch.Tensor, ray: torch.Tensor, n_rays: int) -> torch.Tensor:
    """Σ over each ray's samples of ``values`` (M,) or (M, C) → (R,) or (R, C)."""
    out = torch.zeros((n_rays, *values.shape[1:]), dtype=values.dtype, device=values.device)
    return out.index_add(0, ray, values)


def expected_depth(
    weights: torch.Tensor, t: torch.Tensor, ray: torch.Tensor, acc: torch.Tensor, near: torch.Tensor, far: torch.Tensor
) -> torch.Tensor:
    """(R,) Σ w_i t_i / Σ w_i, clipped to [near, far]; ``far`` where the accumulation ``acc`` (R,) is under 1e-6."""
    depth_sum = sum_per_ray(weights * t, ray, len(acc))
    depth = torch.where(acc > 1e-6, depth_sum / acc.clamp_min(1e-6), far)
    return torch.minimum(torch.maximum(depth, near), far)


def inclusive_cumsum(weights: torch.Tensor, ray: torch.Tensor, n_rays: int) -> torch.Tensor:
    """(M,) per-ray accumulated weight up to and including each sample."""
    return exclusive_cumsum(weights, ray, n_rays) + weights


def weight_quantile(
    cum: torch.Tensor, acc: torch.Tensor, t: torch.Tensor, ray: torch.Tensor, q: float, far: torch.Tensor
) -> torch.Tensor:
    """(R,) t of the first sample whose accumulated weight ``cum`` (M, ``inclusive_cumsum``) reaches ``q``
    of its ray's accumulation ``acc`` (R,); ``far`` where the ray has no weight (acc ≤ 1e-6)."""
    crossed = cum >= q * acc[ray] - 1e-12
    at = torch.full((len(acc),), float("inf"), dtype=t.dtype, device=t.device)
    if crossed.any():
        at = at.scatter_reduce(0, ray[crossed], t[crossed], reduce="amin")
    return torch.where(torch.isfinite(at) & (acc > 1e-6), at, far)


def depth_spread(
    cum: torch.Tensor, acc: torch.Tensor, t: torch.Tensor, ray: torch.Tensor, far: torch.Tensor
) -> torch.Tensor:
    """(R,) interquartile range of the termination distance (``volume.depth_spread``); 0 without weight."""
    return weight_quantile(cum, acc, t, ray, 0.75, far) - weight_quantile(cum, acc, t, ray, 0.25, far)


def interpolated_median_depth(
    cum: torch.Tensor,
    trans: torch.Tensor,
    sigma: torch.Tensor,
    t: torch.Tensor,
    delta: torch.Tensor,
    ray: torch.Tensor,
    far: torch.Tensor,
) -> torch.Tensor:
    """(R,) where a ray's accumulated weight reaches 0.5, inside the first sample that crosses it.

    ``volume.median_depth`` returns that sample's t; this places the crossing within the sample's
    interval [t − δ/2, t + δ/2], for a constant σ there: T (1 − exp(−σ x)) = 0.5 − (1 − T), so
    x = ln(2T) / σ. Rays whose weight never reaches 0.5 get ``far``. cum, trans, sigma, t, delta: (M,).
    """
    crossed = cum >= 0.5
    median = torch.full((len(far),), float("inf"), dtype=t.dtype, device=t.device)
    if crossed.any():
        inside = torch.log(2.0 * trans[crossed]) / sigma[crossed].clamp_min(1e-10)
        at = t[crossed] - 0.5 * delta[crossed] + torch.minimum(inside.clamp_min(0.0), delta[crossed])
        median = median.scatter_reduce(0, ray[crossed], at, reduce="amin")
    return torch.where(torch.isfinite(median), median, far)


def distortion_loss(
    weights: torch.Tensor, t: torch.Tensor, delta: torch.Tensor, ray: torch.Tensor, n_rays: int
) -> torch.Tensor:
    """mip-NeRF 360's distortion loss of packed samples, averaged over rays (scalar).

    Per ray: Σ_ij w_i w_j |t_i − t_j| + ⅓ Σ_i w_i² δ_i, in O(samples) as
    2 Σ_i w_i (t_i W_<i − S_<i) + ⅓ Σ_i w_i² δ_i with W_<i = Σ_{j<i} w_j and S_<i = Σ_{j<i} w_j t_j.
    It pulls each ray's weight together: a semi-transparent slab in front of a surface costs, a thin
    opaque surface does not. weights, t, delta, ray: (M,).
    """
    before_w = exclusive_cumsum(weights, ray, n_rays)
    before_wt = exclusive_cumsum(weights * t, ray, n_rays)
    pairs = 2.0 * (weights * (t * before_w - before_wt)).sum()
    own = (weights * weights * delta).sum() / 3.0
    return (pairs + own) / n_rays
