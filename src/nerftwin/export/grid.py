"""Sample a field's density (and colour) on a regular grid over a world-space box."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from nerftwin.errors import InputError
from nerftwin.io.grid import DensityGrid

DensityFn = Callable[[np.ndarray], np.ndarray]
"""Maps world points (M, 3) float64 to densities (M,)."""


MAX_GRID_POINTS = 2**31
"""Most grid samples (8 GB of float32 density, 32 GB with colour); a larger grid is refused."""


@dataclass
class GridConfig:
    """Options of ``nerftwin export grid``."""

    resolution: int = 256
    """Samples per axis of the longest box side; the other axes keep the same spacing (003: 256³ over a 2.4 m cube)."""
    chunk: int = 1 << 18
    """Points per density query (bounds memory)."""


def grid_shape(bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: int) -> tuple[int, int, int]:
    """Grid shape with ``resolution`` samples along the longest side and equal spacing elsewhere."""
    if resolution < 2:
        raise InputError(f"--resolution (grid samples along the longest side) must be at least 2, got {resolution}")
    size = np.asarray(bbox_max, float) - np.asarray(bbox_min, float)
    if not (size > 0).all():
        raise InputError(f"the box has zero or negative size {size.tolist()}: bbox min must be below max on every axis")
    spacing = size.max() / (resolution - 1)
    shape = tuple(int(max(2, round(s / spacing) + 1)) for s in size)
    if int(np.prod(shape, dtype=np.float64)) > MAX_GRID_POINTS:
        raise InputError(
            f"--resolution {resolution} gives a {shape[0]}×{shape[1]}×{shape[2]} grid "
            f"({np.prod(shape, dtype=np.float64):.3g} samples, "
            f"over the {MAX_GRID_POINTS:.3g} that fit in memory); lower --resolution or crop with --bbox"
        )
    return shape  # type: ignore[return-value]


def sample_grid(
    density_fn: DensityFn,
    bbox_min: np.ndarray,
    bbox_max: np.ndarray,
    config: GridConfig = GridConfig(),
    rgb_fn: DensityFn | None = None,
    on_chunk: Callable[[int, int], None] | None = None,
) -> DensityGrid:
    """Evaluate ``density_fn`` (and ``rgb_fn`` -> (M, 3)) at every grid point, chunk by chunk.

    Args:
        on_chunk: progress callback (points done, points total).
    """
    bbox_min = np.asarray(bbox_min, dtype=np.float64)
    bbox_max = np.asarray(bbox_max, dtype=np.float64)
    shape = grid_shape(bbox_min, bbox_max, config.resolution)
    axes = [np.linspace(bbox_min[a], bbox_max[a], shape[a]) for a in range(3)]
    n = int(np.prod(shape))
    density = np.empty(n, dtype=np.float32)
    rgb = np.empty((n, 3), dtype=np.float32) if rgb_fn is not None else None
    # x-major order (i slowest), so density.reshape(shape)[i, j, k] is the value at (x_i, y_j, z_k)
    for start in range(0, n, config.chunk):
        flat = np.arange(start, min(n, start + config.chunk))
        i, j, k = np.unravel_index(flat, shape)
        points = np.stack([axes[0][i], axes[1][j], axes[2][k]], axis=1)
        density[flat] = density_fn(points)
        if rgb is not None:
            rgb[flat] = rgb_fn(points)  # type: ignore[misc]
        if on_chunk is not None:
            on_chunk(int(flat[-1]) + 1, n)
    return DensityGrid(density.reshape(shape), bbox_min, bbox_max, None if rgb is None else rgb.reshape(shape + (3,)))
