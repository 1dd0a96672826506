"""density.npz: a density (and optional colour) grid over a world-space box (DESIGN.md).

``density[i, j, k]`` is the value at ``bbox_min + (i, j, k) / (shape - 1) * (bbox_max - bbox_min)``.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nerftwin.errors import FormatError, InputError
from nerftwin.io.atomic import atomic_path


@dataclass
class DensityGrid:
    """A sampled field.

    Attributes:
        density: (X, Y, Z) float32.
        bbox_min, bbox_max: (3,) world coordinates of the first and last grid points.
        rgb: (X, Y, Z, 3) float32 in [0, 1], or None.
    """

    density: np.ndarray
    bbox_min: np.ndarray
    bbox_max: np.ndarray
    rgb: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.density = np.asarray(self.density, dtype=np.float32)
        self.bbox_min = np.asarray(self.bbox_min, dtype=np.float64).reshape(3)
        self.bbox_max = np.asarray(self.bbox_max, dtype=np.float64).reshape(3)
        if self.density.ndim != 3 or min(self.density.shape) < 2:
            raise InputError(
                f"density grid must be (X, Y, Z) with at least 2 samples per axis, got {self.density.shape}"
            )
        if not (self.bbox_min < self.bbox_max).all():
            raise InputError(
                f"bbox_min {self.bbox_min.tolist()} must be below bbox_max {self.bbox_max.tolist()} on every axis"
            )
        if self.rgb is not None:
            self.rgb = np.asarray(self.rgb, dtype=np.float32)
            if self.rgb.shape != self.density.shape + (3,):
                raise InputError(f"rgb grid must have shape {self.density.shape + (3,)}, got {self.rgb.shape}")

    @property
    def spacing(self) -> np.ndarray:
        """(3,) distance between neighbouring grid points per axis."""
        return (self.bbox_max - self.bbox_min) / (np.asarray(self.density.shape) - 1)

    def points(self, index: np.ndarray) -> np.ndarray:
        """World coordinates (M, 3) of grid indices (M, 3)."""
        return self.bbox_min + np.asarray(index, dtype=np.float64) * self.spacing

    def sample(self, points: np.ndarray) -> np.ndarray:
        """Trilinear interpolation of the density at world points (M, 3); 0 outside the box."""
        from scipy.ndimage import map_coordinates

        coords = ((np.asarray(points, dtype=np.float64) - self.bbox_min) / self.spacing).T
        return map_coordinates(self.density, coords, order=1, mode="constant", cval=0.0)


def grid_axes(bbox_min: np.ndarray, bbox_max: np.ndarray, shape: tuple[int, int, int]) -> list[np.ndarray]:
    """The three 1-D coordinate arrays of a grid (inclusive of both box corners)."""
    return [np.linspace(bbox_min[a], bbox_max[a], shape[a]) for a in range(3)]


def write_density_grid(path: str | os.PathLike[str], grid: DensityGrid) -> Path:
    """Write ``grid`` as a compressed ``.npz`` atomically."""
    arrays = {"density": grid.density, "bbox_min": grid.bbox_min, "bbox_max": grid.bbox_max}
    if grid.rgb is not None:
        arrays["rgb"] = grid.rgb
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, **arrays)
    return Path(path)


def read_density_grid(path: str | os.PathLike[str]) -> DensityGrid:
    """Read a density grid written by ``write_density_grid`` (or any npz with the same keys)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"density grid not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = {"density", "bbox_min", "bbox_max"} - set(data.files)
            if missing:
                raise FormatError(f"{path} lacks {', '.join(sorted(missing))}; is it a nerftwin density grid?")
            return DensityGrid(
                data["density"], data["bbox_min"], data["bbox_max"], data["rgb"] if "rgb" in data.files else None
            )
    except (zipfile.BadZipFile, ValueError, OSError) as exc:
        raise FormatError(f"{path} is not a readable .npz density grid ({exc})") from exc
