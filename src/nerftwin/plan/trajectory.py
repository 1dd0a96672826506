"""Contact trajectory from a density grid (003 §3.4).

1) keep the grid points whose density exceeds a threshold; 2) their variance measures "NeRF dust"
(a high value means the field needs retraining or the scene is unsuitable); 3) a line of best fit by
principal component analysis; 4) waypoints a user-chosen step either side of the centroid along it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from nerftwin.errors import InputError, NerftwinError
from nerftwin.io.grid import DensityGrid


class DustError(NerftwinError):
    """The occupied points are too spread out (floaters): the plan would not be trustworthy."""


@dataclass
class ContactConfig:
    """Options of ``nerftwin plan contact``."""

    threshold: float = 10.0
    """Density above which a grid point is occupied (003 uses 10)."""
    step: float = 0.5
    """Distance from the centroid to each waypoint along the axis, in world units."""
    principal_axis: int = 0
    """0 = the line of best fit (largest variance); 1, 2 = the minor axes."""
    max_variance: float | None = None
    """Largest acceptable variance (sum over axes, world units²); None = ``dust_ratio`` × the
    variance of points spread uniformly over the box."""
    dust_ratio: float = 0.25
    """Default variance limit as a fraction of the uniform-box variance."""


def occupied_points(grid: DensityGrid, threshold: float) -> np.ndarray:
    """(M, 3) world coordinates of grid points with density > ``threshold``."""
    index = np.argwhere(grid.density > threshold)
    if len(index) == 0:
        raise InputError(
            f"no grid point has density above {threshold} (max {float(grid.density.max()):.3g}); "
            "lower --threshold or check the box"
        )
    return grid.points(index)


def principal_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid (3,), axes (3, 3) as rows by decreasing variance, and variances (3,).

    Each axis is signed so that its largest-magnitude component is positive (a deterministic choice).
    """
    if len(points) < 2:
        raise InputError(f"need at least 2 occupied points for a line of best fit, got {len(points)}")
    centroid = points.mean(axis=0)
    cov = np.cov((points - centroid).T, bias=True)
    values, vectors = np.linalg.eigh(cov)
    order = np.argsort(values)[::-1]
    axes = vectors[:, order].T
    values = values[order]
    if values[0] <= 0:
        raise InputError("the occupied points coincide: no direction can be fitted")
    signs = np.sign(axes[np.arange(3), np.abs(axes).argmax(axis=1)])
    return centroid, axes * signs[:, None], values


def uniform_box_variance(bbox_min: np.ndarray, bbox_max: np.ndarray) -> float:
    """Total variance of points spread uniformly over a box: sum of size² / 12."""
    size = np.asarray(bbox_max) - np.asarray(bbox_min)
    return float((size**2).sum() / 12.0)


def path_clearance(grid: DensityGrid, start: np.ndarray, end: np.ndarray, threshold: float) -> dict[str, Any]:
    """Densities met along the straight path from ``start`` towards ``end``.

    Returns:
        ``max_density_before_target`` (highest density sampled before the path first exceeds the
        threshold), ``distance_to_target`` (path length until then, None if never), ``samples``.
    """
    length = float(np.linalg.norm(end - start))
    n = max(2, int(np.ceil(length / (0.5 * grid.spacing.min()))) + 1)
    t = np.linspace(0.0, 1.0, n)
    values = grid.sample(start + t[:, None] * (end - start))
    above = np.flatnonzero(values > threshold)
    first = int(above[0]) if len(above) else n
    before = values[:first]
    return {
        "max_density_before_target": float(before.max()) if len(before) else 0.0,
        "distance_to_target": float(t[first] * length) if len(above) else None,
        "samples": n,
    }


def plan_contact(grid: DensityGrid, config: ContactConfig = ContactConfig(), force: bool = False) -> dict[str, Any]:
    """The contact plan as waypoints.json's dict (DESIGN.md), plus diagnostics.

    Raises:
        InputError: no occupied point, degenerate points, bad options.
        DustError: variance above the limit and not ``force``.
    """
    if config.principal_axis not in (0, 1, 2):
        raise InputError(f"principal axis must be 0, 1 or 2, got {config.principal_axis}")
    if config.step <= 0:
        raise InputError(f"step must be positive, got {config.step}")
    points = occupied_points(grid, config.threshold)
    centroid, axes, values = principal_axes(points)
    variance = float(values.sum())
    limit = (
        config.max_variance
        if config.max_variance is not None
        else config.dust_ratio * uniform_box_variance(grid.bbox_min, grid.bbox_max)
    )
    if variance > limit and not force:
        raise DustError(
            f"the {len(points)} occupied points have variance {variance:.4g} > {limit:.4g}: "
            "the field is full of floaters "
            "('NeRF dust') or the scene is unsuitable; retrain, tighten --bbox or raise --threshold (or --force)"
        )
    direction = axes[config.principal_axis]
    start = centroid - config.step * direction
    end = centroid + config.step * direction
    return {
        "threshold": config.threshold,
        "n_points": int(len(points)),
        "variance": variance,
        "variance_limit": float(limit),
        "axis_variances": values.tolist(),
        "centroid": centroid.tolist(),
        "direction": direction.tolist(),
        "principal_axis": config.principal_axis,
        "step": config.step,
        "waypoints": [start.tolist(), end.tolist()],
        "clearance": path_clearance(grid, start, centroid, config.threshold),
        "bbox_min": grid.bbox_min.tolist(),
        "bbox_max": grid.bbox_max.tolist(),
        "resolution": list(grid.density.shape),
    }
