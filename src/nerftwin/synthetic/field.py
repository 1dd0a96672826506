"""An analytic radiance field of a synthetic scene: known density and colour everywhere.

Useful to test stages that consume a field (density grids, exports, planning) against exact ground
truth without training one. Density is ``sigma`` inside any solid and 0 outside; optional
"floaters" add small dense blobs in free space, the "NeRF dust" of 003.
"""

from __future__ import annotations

import numpy as np

from nerftwin.synthetic.scene import Scene


class AnalyticField:
    """Density and colour of a ``Scene`` (numpy, world units).

    Args:
        scene: the synthetic scene.
        sigma: density inside solids.
        objects: indices of the objects that have density (default: all).
        floaters: (K, 3) centres of spherical blobs of density ``sigma`` in free space.
        floater_radius: radius of each blob.
    """

    def __init__(
        self,
        scene: Scene,
        sigma: float = 100.0,
        objects: list[int] | None = None,
        floaters: np.ndarray | None = None,
        floater_radius: float = 0.01,
    ) -> None:
        self.scene = scene
        self.sigma = sigma
        self.objects = list(range(len(scene.objects))) if objects is None else list(objects)
        self.floaters = np.zeros((0, 3)) if floaters is None else np.asarray(floaters, dtype=np.float64)
        self.floater_radius = floater_radius

    def label(self, points: np.ndarray) -> np.ndarray:
        """(M,) label (object index + 1) of the solid containing each point, 0 for free space."""
        out = np.zeros(len(points), dtype=np.int64)
        for k in self.objects:
            for prim in self.scene.objects[k].primitives:
                out[(out == 0) & prim.contains(points)] = k + 1
        return out

    def density(self, points: np.ndarray) -> np.ndarray:
        """(M,) density at world points (M, 3)."""
        points = np.asarray(points, dtype=np.float64)
        inside = self.label(points) > 0
        if len(self.floaters):
            from scipy.spatial import cKDTree

            dist, _ = cKDTree(self.floaters).query(points)
            inside |= dist <= self.floater_radius
        return np.where(inside, self.sigma, 0.0)

    def rgb(self, points: np.ndarray) -> np.ndarray:
        """(M, 3) albedo at world points (background colour in free space)."""
        return self.scene.albedo(np.asarray(points, dtype=np.float64), self.label(points))
