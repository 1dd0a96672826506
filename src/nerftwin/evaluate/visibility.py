"""Which ground-truth surface points any camera saw: the fair reference for a reconstruction.

A surface nobody filmed (the underside of a part standing on the table) cannot be reconstructed;
scoring recall against it measures the capture, not the method. A point is visible in a view when it
projects inside the image in front of the camera and its depth matches the view's depth map there.
"""

from __future__ import annotations

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.errors import InputError
from nerftwin.scene.rays import project_points


def visible_mask(
    xyz: np.ndarray, cameras: Cameras, depth_maps: np.ndarray, tolerance: float = 0.003, pixels: float = 2.0
) -> np.ndarray:
    """(N,) True for points seen by at least one camera.

    Args:
        xyz: (N, 3) world points on the true surfaces.
        depth_maps: (V, H, W) depth along each camera's optical axis (inf where nothing is hit).
        tolerance: depth agreement needed, in world units, plus ``pixels`` pixel footprints at the
            point's depth (grazing surfaces change depth quickly across a pixel).
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    if depth_maps.ndim != 3 or len(depth_maps) != len(cameras):
        raise InputError(f"need one depth map per camera, got {depth_maps.shape} for {len(cameras)} cameras")
    seen = np.zeros(len(xyz), dtype=bool)
    height, width = depth_maps.shape[1:]
    for i in range(len(cameras)):
        uv, depth = project_points(cameras, i, xyz)
        u, v = uv[:, 0], uv[:, 1]
        inside = (depth > 0) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
        idx = np.flatnonzero(inside & ~seen)
        if len(idx) == 0:
            continue
        rendered = depth_maps[i, v[idx].astype(int), u[idx].astype(int)]
        allowed = tolerance + pixels * depth[idx] / cameras.fx[i]
        seen[idx[np.abs(rendered - depth[idx]) <= allowed]] = True
    return seen
