"""Metric scale from an ArUco marker of known size: detect its corners (OpenCV's aruco) in the
posed frames, triangulate them with the poses (COLMAP's multi-view triangulation) and compare
the triangulated edge length with the printed one.

The marker size is the edge of its black square (the usual ArUco definition), in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.capture.pose_math import opengl_c2w_to_opencv_w2c
from nerftwin.errors import InputError, PoseError
from nerftwin.scene.rays import image_plane_coordinates, project_points

DEFAULT_DICTIONARY = "DICT_4X4_50"
MIN_VIEWS = 2
"""A marker must be detected in at least this many posed frames."""
MAX_REPROJECTION_PX = 3.0
"""Views whose detected corners are farther than this from the triangulated ones are dropped."""


def aruco_dictionary(name: str):  # -> cv2.aruco.Dictionary
    """OpenCV's predefined ArUco dictionary called ``name`` (e.g. "DICT_4X4_50")."""
    import cv2

    key = name.upper()
    if not key.startswith("DICT_") or not hasattr(cv2.aruco, key):
        options = ", ".join(n for n in dir(cv2.aruco) if n.startswith("DICT_4X4") or n.startswith("DICT_6X6"))
        raise InputError(f"unknown ArUco dictionary {name!r}; use an OpenCV name such as {options}")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, key))


def detect_markers(image: np.ndarray, dictionary: str = DEFAULT_DICTIONARY) -> dict[int, np.ndarray]:
    """Detect ArUco markers in an image.

    Corners are refined with OpenCV's AprilTag edge fit, which measures the marker's size with
    the least bias in small, blurred images.

    Args:
        image: (H, W, 3) RGB or (H, W) grey, float in [0, 1] or uint8.

    Returns:
        marker id → (4, 2) float64 corner pixels (u, v) in the marker's order (top-left, top-right,
        bottom-right, bottom-left of the printed marker).
    """
    import cv2

    array = np.asarray(image)
    if array.dtype != np.uint8:
        array = np.clip(np.rint(array.astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
    if array.ndim == 3:
        array = cv2.cvtColor(np.ascontiguousarray(array[:, :, :3]), cv2.COLOR_RGB2GRAY)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(dictionary), params)
    corners, ids, _ = detector.detectMarkers(array)
    if ids is None:
        return {}
    found: dict[int, np.ndarray] = {}
    for marker_id, quad in zip(ids.ravel().tolist(), corners):
        if marker_id not in found:  # a duplicate id in one image is ambiguous: keep the first
            found[int(marker_id)] = np.asarray(quad, dtype=np.float64).reshape(4, 2)
    return found


def _cam_from_world(cameras: Cameras, index: int) -> np.ndarray:
    """(3, 4) OpenCV world-to-camera of camera ``index``."""
    return opengl_c2w_to_opencv_w2c(cameras.c2w[index])[0, :3]


def bearing_vectors(cameras: Cameras, index: int, pixels: np.ndarray) -> np.ndarray:
    """(M, 3) unit viewing directions in OpenCV camera axes of pixels (M, 2), lens distortion removed."""
    xy = image_plane_coordinates(cameras, index, pixels)
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def triangulate(cameras: Cameras, views: list[int], pixels: np.ndarray) -> np.ndarray:
    """Triangulate one point seen at ``pixels`` (V, 2) by cameras ``views`` (V) (COLMAP, multi-view).

    Returns:
        (3,) world point.
    """
    import pycolmap

    if len(views) < 2:
        raise PoseError("triangulation needs at least two views")
    rays = np.stack([bearing_vectors(cameras, v, pixels[k : k + 1])[0] for k, v in enumerate(views)])
    point = pycolmap.triangulate_multi_view_point([_cam_from_world(cameras, v) for v in views], rays)
    if point is None:
        raise PoseError("the marker's views are degenerate (no baseline between them); film it from several places")
    return np.asarray(point, dtype=np.float64).reshape(3)


@dataclass
class MarkerScale:
    """A marker-based scale estimate.

    Attributes:
        factor: multiply the data set's lengths by this to get metres.
        marker_id: the marker used.
        views: frame indices in which it was detected and kept.
        corners: (4, 3) triangulated corners (data-set units, before scaling).
        edge_lengths: (4,) triangulated edge lengths (data-set units).
        reprojection_error_px: mean distance of detected from reprojected corners.
        dropped_views: frames whose detection disagreed with the others.
    """

    factor: float
    marker_id: int
    views: list[int]
    corners: np.ndarray
    edge_lengths: np.ndarray
    reprojection_error_px: float
    dropped_views: list[int] = field(default_factory=list)

    @property
    def edge_spread(self) -> float:
        """Relative spread (max − min) / mean of the four edges: how square the triangulated marker is."""
        return float(np.ptp(self.edge_lengths) / self.edge_lengths.mean())


def _triangulate_corners(
    cameras: Cameras, views: list[int], detections: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    corners = np.stack([triangulate(cameras, views, np.stack([d[c] for d in detections])) for c in range(4)])
    errors = np.array(
        [np.linalg.norm(project_points(cameras, v, corners)[0] - d, axis=1).mean() for v, d in zip(views, detections)]
    )
    return corners, errors


def marker_scale(
    cameras: Cameras,
    images: Iterable[np.ndarray],
    marker_size: float,
    dictionary: str = DEFAULT_DICTIONARY,
    marker_id: int | None = None,
) -> MarkerScale:
    """Estimate the metric scale of posed cameras from an ArUco marker seen in their images.

    Args:
        cameras: (N) posed cameras (any consistent scale).
        images: the N images, in camera order (an iterator is fine: each is used once).
        marker_size: edge length of the marker's black square in metres.
        marker_id: the marker to use; default the one detected in the most frames.

    Raises:
        PoseError: the marker is seen in fewer than two frames, or its views are degenerate.
    """
    if not marker_size > 0 or not np.isfinite(marker_size):
        raise InputError(f"--marker-size must be a positive length in metres, got {marker_size}")
    seen: dict[int, list[tuple[int, np.ndarray]]] = {}
    for index, image in enumerate(images):
        for found_id, quad in detect_markers(image, dictionary).items():
            seen.setdefault(found_id, []).append((index, quad))
    if marker_id is None:
        if not seen:
            raise PoseError(
                f"no {dictionary} ArUco marker was found in the frames; "
                "check --dictionary, or use --distance I J METRES"
            )
        marker_id = max(seen, key=lambda k: (len(seen[k]), -k))
    hits = seen.get(marker_id, [])
    if len(hits) < MIN_VIEWS:
        raise PoseError(
            f"ArUco marker {marker_id} was found in {len(hits)} frame(s); at least {MIN_VIEWS} posed frames must see it"
        )
    views = [v for v, _ in hits]
    detections = [q for _, q in hits]
    corners, errors = _triangulate_corners(cameras, views, detections)
    dropped: list[int] = []
    keep = errors <= max(MAX_REPROJECTION_PX, 3.0 * float(np.median(errors)))
    if not keep.all() and keep.sum() >= MIN_VIEWS:
        dropped = [v for v, k in zip(views, keep) if not k]
        views = [v for v, k in zip(views, keep) if k]
        detections = [d for d, k in zip(detections, keep) if k]
        corners, errors = _triangulate_corners(cameras, views, detections)
    edges = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)
    if edges.mean() < 1e-12:
        raise PoseError("the triangulated marker has no size; its views are degenerate")
    return MarkerScale(
        factor=float(marker_size / edges.mean()),
        marker_id=int(marker_id),
        views=views,
        corners=corners,
        edge_lengths=edges,
        reprojection_error_px=float(errors.mean()),
        dropped_views=dropped,
    )
