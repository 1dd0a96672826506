"""How precisely a model's sparse points fix its cameras: split-half bundle adjustment.

A model's reprojection error says how well it fits its matches, not how well they determine the cameras: a
small, low-resolution capture can fit to 0.3 px with its cameras half a degree off (issue 24). Here the sparse
points are split at random into two halves, each half is bundle-adjusted alone (poses, the focal length and the
distortion refined, as the mapper does), and the two sets of cameras are compared after a similarity alignment.
Each half has about twice the variance of the whole, so the halves disagree by about twice the model's own
error; a model whose halves disagree by more than a limit is not fixed well enough to trust.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from nerftwin.capture.pose_math import opencv_w2c_to_opengl_c2w, pose_errors
from nerftwin.capture.sfm import quiet_colmap, stderr_to_devnull
from nerftwin.capture.verify import SplitHalf

SPLITS = 5
"""Random splits measured; the figures are their medians (one split's disagreement varies by ±50 %)."""
MIN_POINTS = 40
"""Fewer sparse points than this: no split is measured (a half could not hold the cameras)."""


def _c2w(reconstruction: object, image_ids: list[int]) -> np.ndarray:
    """(N, 4, 4) OpenGL camera-to-world poses of ``image_ids`` in ``reconstruction``."""
    w2c = np.tile(np.eye(4), (len(image_ids), 1, 1))
    for k, image_id in enumerate(image_ids):
        w2c[k, :3] = reconstruction.images[image_id].cam_from_world().matrix()  # type: ignore[attr-defined]
    return opencv_w2c_to_opengl_c2w(w2c)


def split_half(model_path: str | Path, splits: int = SPLITS, seed: int = 0) -> SplitHalf | None:
    """Split-half disagreement of the registered cameras of the COLMAP model in ``model_path``.

    Returns None when the folder holds no model (binary or text), the model has fewer than 3 registered images
    or ``MIN_POINTS`` points, or a half's adjustment leaves a camera's pose undefined.
    """
    import pycolmap

    start = time.perf_counter()
    if not any((Path(model_path) / f"points3D.{ext}").is_file() for ext in ("bin", "txt")):
        return None
    whole = pycolmap.Reconstruction(str(model_path))
    for point_id, point in list(whole.points3D.items()):
        if point.track.length() < 2:  # a point seen once fixes nothing (and bundle adjustment refuses it)
            whole.delete_point3D(int(point_id))
    image_ids = sorted(int(i) for i in whole.reg_image_ids())
    point_ids = np.array(sorted(int(p) for p in whole.point3D_ids()), dtype=np.int64)
    if len(image_ids) < 3 or len(point_ids) < MIN_POINTS:
        return None
    options = pycolmap.BundleAdjustmentOptions()  # poses, focal length and distortion refined, as the mapper does
    options.print_summary = False
    rng = np.random.default_rng(seed)
    figures = []
    for _ in range(splits):
        first = rng.random(len(point_ids)) < 0.5
        halves = []
        for keep in (first, ~first):
            half = pycolmap.Reconstruction(whole)
            for point_id in point_ids[~keep]:
                half.delete_point3D(int(point_id))
            try:
                with quiet_colmap(), stderr_to_devnull():
                    pycolmap.bundle_adjustment(half, options)
            except (ValueError, RuntimeError):  # COLMAP's own checks on a degenerate half
                return None
            c2w = _c2w(half, image_ids)
            if not np.isfinite(c2w).all():
                return None
            halves.append(c2w)
        errors = pose_errors(halves[0], halves[1]).summary()
        figures.append((errors["median_rotation_deg"], errors["median_centre_error_rel"]))
    table = np.asarray(figures, dtype=np.float64)
    return SplitHalf(
        rotation_deg=float(np.median(table[:, 0])),
        centre_rel=float(np.median(table[:, 1])),
        splits=table,
        n_points=len(point_ids),
        seconds=time.perf_counter() - start,
    )
