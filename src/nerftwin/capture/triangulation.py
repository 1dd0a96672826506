"""Sparse points for known cameras: SIFT, matching and COLMAP's point triangulator with the poses held fixed.

Known poses (``nerftwin poses --from-csv`` / ``--from-middlebury``) come without the sparse points SfM leaves, and
the points are the best evidence of where the scene is (``train.bounds``: the box of the sparse points). COLMAP
makes them for known cameras as it does for its own: features and matches as in ``capture.sfm``, then
``triangulate_points`` on a model holding the given cameras (its ``point_triangulator``), which never moves them.
The points come back in the world frame of the poses.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.capture.pose_math import opengl_c2w_to_opencv_w2c
from nerftwin.capture.sfm import (
    SfmConfig,
    check_config,
    colmap_threads,
    extract_features,
    match_features,
    quiet_colmap,
    remove_tree,
    resolve_matcher,
    temporary_work_dir,
)

MIN_TRIANGULATED = 20
"""Fewer triangulated points than this say nothing reliable about the scene: none are kept."""


@dataclass
class TriangulatedPoints:
    """Points triangulated from known cameras.

    Attributes:
        xyz: (M, 3) float64 positions in the cameras' world frame.
        rgb: (M, 3) uint8 colours.
        error: (M,) mean reprojection error in pixels.
        track_length: (M,) images that see each point.
        seconds: time taken (features, matches, triangulation).
    """

    xyz: np.ndarray
    rgb: np.ndarray
    error: np.ndarray
    track_length: np.ndarray
    seconds: float


def colmap_model(cameras: Cameras) -> str:
    """The COLMAP camera model that holds all of ``cameras``: PINHOLE, or OPENCV when any has distortion.

    Raises:
        ValueError: a camera has k3 or k4 terms, which COLMAP's OPENCV model lacks.
    """
    if np.any(cameras.distortion[:, 2:4] != 0):
        raise ValueError("k3 and k4 have no COLMAP OPENCV counterpart")
    return "OPENCV" if np.any(cameras.distortion != 0) else "PINHOLE"


def colmap_parameters(cameras: Cameras, index: int, model: str) -> list[float]:
    """Camera ``index``'s parameters in COLMAP's ``model`` (PINHOLE: fx, fy, cx, cy; OPENCV: then k1, k2, p1, p2)."""
    intrinsics = [float(v[index]) for v in (cameras.fx, cameras.fy, cameras.cx, cameras.cy)]
    if model == "PINHOLE":
        return intrinsics
    k1, k2, _, _, p1, p2 = (float(v) for v in cameras.distortion[index])
    return [*intrinsics, k1, k2, p1, p2]


def _write_known_model(folder: Path, cameras: Cameras, rel_paths: list[str], database: Path, model: str) -> None:
    """A COLMAP text model of the given cameras, with the database's image and camera ids, and no points."""
    import pycolmap
    from scipy.spatial.transform import Rotation

    with pycolmap.Database.open(str(database)) as db:
        ids = {im.name: (im.image_id, im.camera_id) for im in db.read_all_images()}
    folder.mkdir(parents=True)
    world_to_camera = opengl_c2w_to_opencv_w2c(cameras.c2w)
    camera_lines, image_lines = [], []
    for k, name in enumerate(rel_paths):
        image_id, camera_id = ids[name]
        params = colmap_parameters(cameras, k, model)
        size = f"{int(cameras.width[k])} {int(cameras.height[k])}"
        camera_lines.append(f"{camera_id} {model} {size} {' '.join(f'{v:.17g}' for v in params)}")
        w2c = world_to_camera[k]
        qx, qy, qz, qw = Rotation.from_matrix(w2c[:3, :3]).as_quat()
        pose = " ".join(f"{v:.17g}" for v in (qw, qx, qy, qz, *w2c[:3, 3]))
        image_lines += [f"{image_id} {pose} {camera_id} {name}", ""]
    (folder / "cameras.txt").write_text("\n".join(camera_lines) + "\n")
    (folder / "images.txt").write_text("\n".join(image_lines) + "\n")
    (folder / "points3D.txt").write_text("")


def triangulate_known_cameras(
    data: str | os.PathLike[str],
    cameras: Cameras,
    rel_paths: list[str],
    config: SfmConfig | None = None,
    is_video: bool = False,
) -> TriangulatedPoints | None:
    """Sparse points seen by the known ``cameras`` of the images ``rel_paths`` (relative to ``data``).

    Features as ``capture.sfm`` extracts them (one camera per image, its intrinsics those given), matched
    sequentially for a video's frames and exhaustively otherwise (``config.matcher``), then triangulated with
    every pose held fixed. The work folder inside ``data`` is removed afterwards.

    Returns:
        The points in the cameras' world frame; None when fewer than ``MIN_TRIANGULATED`` were triangulated.

    Raises:
        PoseError: the images are (nearly) textureless or could not be read.
        ValueError: a camera has distortion terms COLMAP cannot hold (k3, k4).
    """
    import pycolmap

    data = Path(data)
    model_name = colmap_model(cameras)  # fails before any work on a camera COLMAP cannot hold
    config = dataclasses.replace(config or SfmConfig(), camera_model=model_name)  # the database's cameras: the same
    check_config(config)
    start = time.perf_counter()
    work = temporary_work_dir(data)
    try:
        database = work / "database.db"
        pycolmap.set_random_seed(config.seed)
        with quiet_colmap():
            extract_features(data, rel_paths, database, config, per_image_camera=True)
            match_features(database, len(rel_paths), work, config, resolve_matcher(config.matcher, is_video))
            _write_known_model(work / "known", cameras, rel_paths, database, model_name)
            model = pycolmap.Reconstruction(str(work / "known"))
            (work / "triangulated").mkdir()
            options = pycolmap.IncrementalPipelineOptions()
            options.num_threads = colmap_threads(config.num_threads)
            model = pycolmap.triangulate_points(
                model, str(database), str(data), str(work / "triangulated"), options=options
            )
        points = list(model.points3D.values())
        if len(points) < MIN_TRIANGULATED:
            return None
        return TriangulatedPoints(
            xyz=np.array([p.xyz for p in points], dtype=np.float64),
            rgb=np.array([p.color for p in points], dtype=np.uint8),
            error=np.array([p.error for p in points], dtype=np.float64),
            track_length=np.array([p.track.length() for p in points], dtype=np.int64),
            seconds=time.perf_counter() - start,
        )
    finally:
        remove_tree(work)
