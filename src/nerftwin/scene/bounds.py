"""Where a data set's scene is, from the cameras alone or with silhouettes: the camera layout, a loose
region the scene must lie in, the visual hull of alpha images, and the pixel footprint.

- ``camera_layout``: "inward" (the optical axes converge in front of cameras that surround a
  region: object and tabletop orbits, turntables), "forward" (every camera looks the same way:
  LLFF's forward-facing captures) or "outward" (walk-throughs, panoramas).
- ``loose_region``: a box that holds what inward-looking cameras see: a cube around the point the
  optical axes pass closest to, as wide as the cameras are far from it.
- ``visual_hull_box``: the box of the voxels whose projection falls inside (or within a voxel of)
  the silhouette of every view that sees them, refined once on a finer grid.
- ``pixel_footprint``: the world size of one pixel at the typical camera distance.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.errors import InputError
from nerftwin.scene.rays import project_points

LAYOUTS = ("inward", "forward", "outward")
FORWARD_SPREAD_DEG = 40.0
"""Cameras whose viewing directions all lie within this angle of their mean look forward (LLFF)."""
INWARD_MAX_MISS = 0.35
"""Inward: the optical axes pass the convergence point within this fraction of the camera distance (median)."""
MIN_AXIS_SPREAD_DEG = 3.0
"""Optical axes must spread by at least this angle (root mean square, about their mean) to meet at a point:
LLFF's fern spreads 6°, the synthetic forward paths 9°."""
HULL_RESOLUTION = 48
"""Voxels along the longest side of each of the visual hull's two passes."""
HULL_REJECT_FRACTION = 0.05
"""A voxel stays in the hull while at most this fraction of the views that see it (at least one) put it
outside their silhouette: a stray mask error does not cut the object."""
HULL_MIN_VIEWS = 0.25
"""A voxel must be seen by this share of the views (and at least two) to stay in the hull: space few views
constrain is not the scene the capture is of."""
HULL_MAX_RADIUS = 0.125
"""A view sees a voxel only when the voxel's image is smaller than this share of the image's side (a voxel
beside the camera covers the whole image and is constrained by nothing)."""
REGION_REACH = 1.5
"""The loose region reaches this many camera distances from the point the cameras look at (a tabletop's
floor reaches past the ring of cameras filming it)."""


def viewing_directions(cameras: Cameras) -> np.ndarray:
    """(N, 3) unit optical axes (the OpenGL camera looks down −z)."""
    forward = -cameras.c2w[:, :3, 2]
    return forward / np.linalg.norm(forward, axis=1, keepdims=True)


def convergence_point(cameras: Cameras) -> np.ndarray:
    """(3,) the point closest, in least squares, to every optical axis."""
    d = viewing_directions(cameras)
    c = cameras.centers
    projector = np.eye(3)[None] - d[:, :, None] * d[:, None, :]  # (N, 3, 3): removes the axis component
    a = projector.sum(axis=0)
    b = np.einsum("nij,nj->i", projector, c)
    return np.linalg.lstsq(a, b, rcond=None)[0]


def camera_layout(cameras: Cameras) -> str:
    """ "inward", "forward" or "outward" (see the module docstring), from the poses alone.

    Forward: all optical axes within ``FORWARD_SPREAD_DEG`` of their mean. Inward: the axes pass
    within ``INWARD_MAX_MISS`` of the camera distance (median) of a point in front of at least 90 %
    of the cameras. Otherwise outward. A single camera looks forward.
    """
    d = viewing_directions(cameras)
    mean = d.mean(axis=0)
    if len(cameras) < 2 or np.linalg.norm(mean) < 1e-9:
        return "forward" if len(cameras) < 2 else "inward" if converges(cameras) else "outward"
    mean /= np.linalg.norm(mean)
    spread = np.degrees(np.arccos(np.clip(d @ mean, -1.0, 1.0))).max()
    if spread <= FORWARD_SPREAD_DEG:
        return "forward"
    return "inward" if converges(cameras) else "outward"


def converges(cameras: Cameras) -> bool:
    """True when the optical axes meet in front of the cameras (``convergence_point`` in front of 90 % of them)
    within ``INWARD_MAX_MISS`` of the camera distance (median): they film one region. Axes closer to parallel
    than ``MIN_AXIS_SPREAD_DEG`` (a scan along a wall) meet nowhere in particular: False."""
    d = viewing_directions(cameras)
    across = (np.eye(3)[None] - d[:, :, None] * d[:, None, :]).mean(axis=0)  # its least eigenvalue: sin² of the spread
    if np.linalg.eigvalsh(across)[0] < np.sin(np.radians(MIN_AXIS_SPREAD_DEG)) ** 2:
        return False
    point = convergence_point(cameras)
    offset = point - cameras.centers
    along = np.einsum("ij,ij->i", offset, d)
    if np.mean(along > 0) < 0.9:
        return False
    miss = np.linalg.norm(offset - along[:, None] * d, axis=1)
    distance = np.linalg.norm(offset, axis=1)
    return bool(np.median(miss / np.maximum(distance, 1e-12)) <= INWARD_MAX_MISS)


def loose_region(cameras: Cameras) -> np.ndarray:
    """(2, 3) a cube around the axes' convergence point, of half-side ``REGION_REACH`` times the median
    camera distance to it: what inward-looking cameras film lies inside."""
    point = convergence_point(cameras)
    half = REGION_REACH * float(np.median(np.linalg.norm(cameras.centers - point, axis=1)))
    if not np.isfinite(half) or half <= 0:
        raise InputError("cannot bound the scene: the cameras' optical axes meet at a camera")
    return np.stack([point - half, point + half])


def frustum_corners(cameras: Cameras, near_far: np.ndarray) -> np.ndarray:
    """(8N, 3) world points: every camera's four image corners at its near and its far depth ``near_far``
    (N, 2), depths along the optical axis."""
    corners = []
    for i in range(len(cameras)):
        pose, (near, far) = cameras.c2w[i], near_far[i]
        for u in (0.0, float(cameras.width[i])):
            for v in (0.0, float(cameras.height[i])):
                pixel = np.array([(u - cameras.cx[i]) / cameras.fx[i], -(v - cameras.cy[i]) / cameras.fy[i], -1.0])
                ray = pose[:3, :3] @ pixel
                corners += [pose[:3, 3] + depth * ray for depth in (near, far)]
    return np.asarray(corners)


def frusta_box(cameras: Cameras, near_far: np.ndarray) -> np.ndarray:
    """(2, 3) the box around every camera's view between its depth bounds ``near_far`` (N, 2)."""
    corners = frustum_corners(cameras, near_far)
    return np.stack([corners.min(axis=0), corners.max(axis=0)])


def pixel_footprint(cameras: Cameras, target: np.ndarray) -> float:
    """World size of one pixel at the median distance of the cameras from ``target`` (3,)."""
    distance = np.linalg.norm(cameras.centers - np.asarray(target, dtype=np.float64), axis=1)
    return float(np.median(distance / np.sqrt(cameras.fx * cameras.fy)))


def grid_centres(box: np.ndarray, resolution: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Voxel centres of a grid over ``box`` (2, 3) with ``resolution`` voxels along its longest side.

    Returns:
        centres (X*Y*Z, 3), the shape (3,) and the voxel side.
    """
    size = box[1] - box[0]
    side = float(size.max()) / resolution
    shape = np.maximum(1, np.ceil(size / side - 1e-9)).astype(int)
    axes = [box[0, k] + (np.arange(shape[k]) + 0.5) * side for k in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return centres, shape, side


def _hull_pass(
    cameras: Cameras, outside_distance: list[np.ndarray], box: np.ndarray, resolution: int
) -> np.ndarray | None:
    """One carving pass over ``box``: the box of the voxels that stay, or None when none does."""
    import scipy.ndimage as ndi

    centres, shape, side = grid_centres(box, resolution)
    seen = np.zeros(len(centres), dtype=np.int32)
    rejected = np.zeros(len(centres), dtype=np.int32)
    radius_world = side * np.sqrt(3.0) / 2.0
    for i, distance in enumerate(outside_distance):
        h, w = distance.shape
        uv, depth = project_points(cameras, i, centres)
        front = depth > 1e-9
        radius_px = np.where(front, radius_world * float(cameras.fx[i]) / np.maximum(depth, 1e-9), 0.0)
        in_frame = (
            (uv[:, 0] >= -radius_px)
            & (uv[:, 0] < w + radius_px)
            & (uv[:, 1] >= -radius_px)
            & (uv[:, 1] < h + radius_px)
        )
        inside = front & (radius_px < HULL_MAX_RADIUS * max(h, w)) & in_frame
        u = np.clip(uv[inside, 0], 0, w - 1).astype(np.int64)
        v = np.clip(uv[inside, 1], 0, h - 1).astype(np.int64)
        seen[inside] += 1
        rejected[np.flatnonzero(inside)[distance[v, u] > radius_px[inside] + 1.0]] += 1
    allowed = np.maximum(0, np.floor(HULL_REJECT_FRACTION * seen))
    keep = (seen >= max(2, HULL_MIN_VIEWS * len(outside_distance))) & (rejected <= allowed)
    if not keep.any():
        return None
    labels, n = ndi.label(keep.reshape(tuple(shape)))
    sizes = np.bincount(labels.ravel())[1:]
    big = np.flatnonzero(sizes >= 0.01 * sizes.sum()) + 1  # specks of a mask's noise are not the scene
    kept = centres[np.isin(labels.ravel(), big)]
    return np.stack([kept.min(axis=0) - side, kept.max(axis=0) + side])


def visual_hull_box(
    cameras: Cameras,
    silhouette: Callable[[int], np.ndarray],
    region: np.ndarray,
    resolution: int = HULL_RESOLUTION,
) -> np.ndarray | None:
    """(2, 3) box of the visual hull of the silhouettes inside ``region``, or None when it is empty.

    A voxel is carved away when more than ``HULL_REJECT_FRACTION`` of the views that see it find it
    farther than its own projected radius (plus a pixel) from their silhouette; a second pass
    repeats this on a grid of the same size over the first pass's box (grown by a tenth).

    Args:
        silhouette: frame index → (H, W) bool foreground (alpha > 0.5, or a mask used as alpha).
        region: (2, 3) world box the scene lies in.
    """
    import cv2

    region = np.asarray(region, dtype=np.float64)
    outside = []
    for i in range(len(cameras)):
        fg = np.asarray(silhouette(i), dtype=bool)
        if not fg.any():
            outside.append(np.full(fg.shape, np.inf, dtype=np.float32))
            continue
        outside.append(cv2.distanceTransform((~fg).astype(np.uint8), cv2.DIST_L2, 5))
    box = _hull_pass(cameras, outside, region, resolution)
    if box is None:
        return None
    pad = 0.1 * (box[1] - box[0]).max()
    grown = np.stack([np.maximum(box[0] - pad, region[0]), np.minimum(box[1] + pad, region[1])])
    refined = _hull_pass(cameras, outside, grown, resolution)
    return box if refined is None else refined


def sparse_points_box(xyz: np.ndarray, percentile: float = 1.0, margin: float = 0.1) -> np.ndarray:
    """(2, 3) box holding the sparse points between the ``percentile``-th and (100 − it)-th on each
    axis (stray triangulations left out), widened on every side by ``margin`` of its longest side
    (a flat table seen from above still gets room for the parts standing on it).

    Args:
        xyz: (N, 3) sparse points, N ≥ 4.
    """
    if len(xyz) < 4:
        raise InputError(
            f"only {len(xyz)} sparse points: cannot bound the scene; run `nerftwin poses` with more frames"
        )
    lo, hi = np.percentile(xyz, percentile, axis=0), np.percentile(xyz, 100.0 - percentile, axis=0)
    pad = margin * max(float((hi - lo).max()), 1e-6)
    return np.stack([lo - pad, hi + pad])
