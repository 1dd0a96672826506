"""Ray generation and projection for ``Cameras`` (numpy, float64).

Pixel (u, v): u to the right, v downwards; the centre of pixel (col, row) is (col + 0.5, row + 0.5).
Normalised image coordinates follow OpenCV (y down, z forward) and are turned into OpenGL camera
directions (x, −y, −1) before the camera-to-world rotation.
"""

from __future__ import annotations

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.errors import InputError


def pixel_grid(width: int, height: int) -> np.ndarray:
    """(H*W, 2) pixel-centre coordinates (u, v), row-major (row 0 first)."""
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    return np.stack([u.ravel(), v.ravel()], axis=1)


def pixel_centres(width: int, height: int, numbers: np.ndarray) -> np.ndarray:
    """(M, 2) centre coordinates (u, v) of row-major pixel numbers (M,): ``pixel_grid(width, height)[numbers]``."""
    numbers = np.asarray(numbers, dtype=np.int64)
    return np.stack([numbers % width + 0.5, numbers // width + 0.5], axis=1).astype(np.float64)


def distort(xy: np.ndarray, params: np.ndarray, camera_model: str) -> np.ndarray:
    """Apply lens distortion to normalised OpenCV coordinates.

    Args:
        xy: (M, 2) undistorted normalised coordinates (x right, y down).
        params: (6,) (k1, k2, k3, k4, p1, p2), or (M, 6), one row per point.
        camera_model: "PINHOLE", "OPENCV" or "OPENCV_FISHEYE".

    Returns:
        (M, 2) distorted normalised coordinates.
    """
    if camera_model == "PINHOLE":
        return xy.copy()
    k1, k2, k3, k4, p1, p2 = np.asarray(params).T
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    if camera_model == "OPENCV":
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=1)
    if camera_model == "OPENCV_FISHEYE":
        r = np.sqrt(r2)
        theta = np.arctan(r)
        t2 = theta * theta
        theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        scale = np.where(r > 1e-12, theta_d / np.maximum(r, 1e-12), 1.0)
        return xy * scale[:, None]
    raise InputError(f"unknown camera model {camera_model!r}")


def undistort(xy_distorted: np.ndarray, params: np.ndarray, camera_model: str, iterations: int = 20) -> np.ndarray:
    """Invert ``distort`` by Newton's method (2×2 Jacobian by central differences).

    Args:
        xy_distorted: (M, 2) distorted normalised coordinates.

    Returns:
        (M, 2) undistorted normalised coordinates.
    """
    if camera_model == "PINHOLE" or not np.any(params):
        return xy_distorted.copy()
    xy = xy_distorted.copy()
    h = 1e-6
    ex, ey = np.array([h, 0.0]), np.array([0.0, h])
    for _ in range(iterations):
        residual = distort(xy, params, camera_model) - xy_distorted
        jx = (distort(xy + ex, params, camera_model) - distort(xy - ex, params, camera_model)) / (2 * h)
        jy = (distort(xy + ey, params, camera_model) - distort(xy - ey, params, camera_model)) / (2 * h)
        a, b, c, d = jx[:, 0], jy[:, 0], jx[:, 1], jy[:, 1]
        det = a * d - b * c
        det = np.where(np.abs(det) < 1e-12, 1e-12, det)
        step_x = (d * residual[:, 0] - b * residual[:, 1]) / det
        step_y = (-c * residual[:, 0] + a * residual[:, 1]) / det
        xy[:, 0] -= step_x
        xy[:, 1] -= step_y
        if np.max(np.abs(residual)) < 1e-12:
            break
    return xy


def image_plane_coordinates(cameras: Cameras, index: int | np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """(M, 2) undistorted coordinates on camera ``index``'s image plane at depth 1 (OpenCV axes: x right, y down)
    of pixels (M, 2) (u, v); ``index`` is one camera or (M,), the camera of each pixel."""
    pixels = np.asarray(pixels, dtype=np.float64)
    xy = np.stack(
        [
            (pixels[:, 0] - cameras.cx[index]) / cameras.fx[index],
            (pixels[:, 1] - cameras.cy[index]) / cameras.fy[index],
        ],
        axis=1,
    )
    return undistort(xy, cameras.distortion[index], cameras.camera_model)


def camera_rays(
    cameras: Cameras, index: int | np.ndarray, pixels: np.ndarray | None = None, normalize: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """World-space rays through pixels of camera ``index``.

    Args:
        index: one camera, or (M,) the camera of each pixel (``pixels`` then required).
        pixels: (M, 2) pixel coordinates (u, v); default every pixel centre of one camera, row-major.
        normalize: return unit directions; otherwise directions have camera-space z = −1, so the
            ray parameter equals depth along the optical axis.

    Returns:
        origins (M, 3) and directions (M, 3), float64, in world coordinates.
    """
    many = np.ndim(index) > 0
    numbers = np.asarray(index)
    if numbers.size and (numbers.min() < 0 or numbers.max() >= len(cameras)):
        shown = int(numbers.min()) if numbers.min() < 0 else int(numbers.max())
        raise InputError(f"camera index {shown} out of range for {len(cameras)} cameras")
    if pixels is None:
        if many:
            raise InputError("rays of many cameras need their pixels")
        pixels = pixel_grid(int(cameras.width[index]), int(cameras.height[index]))
    xy = image_plane_coordinates(cameras, index, pixels)
    dirs_cam = np.stack([xy[:, 0], -xy[:, 1], -np.ones(len(xy))], axis=1)
    rotation = cameras.c2w[index, :3, :3]  # (3, 3) or (M, 3, 3)
    directions = np.matmul(rotation, dirs_cam[:, :, None])[:, :, 0] if many else dirs_cam @ rotation.T
    if normalize:
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    origins = np.broadcast_to(cameras.c2w[index, :3, 3], directions.shape).copy()
    return origins, directions


def project_points(cameras: Cameras, index: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points into camera ``index``.

    Args:
        points: (M, 3) world coordinates.

    Returns:
        pixels (M, 2) as (u, v) and depth (M,) along the optical axis (positive in front of the
        camera; pixels of points behind it are meaningless).
    """
    points = np.asarray(points, dtype=np.float64)
    w2c = np.linalg.inv(cameras.c2w[index])
    cam = points @ w2c[:3, :3].T + w2c[:3, 3]
    depth = -cam[:, 2]
    safe = np.where(np.abs(depth) < 1e-12, 1e-12, depth)
    xy = np.stack([cam[:, 0] / safe, -cam[:, 1] / safe], axis=1)
    xy = distort(xy, cameras.distortion[index], cameras.camera_model)
    pixels = np.stack(
        [xy[:, 0] * cameras.fx[index] + cameras.cx[index], xy[:, 1] * cameras.fy[index] + cameras.cy[index]], axis=1
    )
    return pixels, depth


def seen_on_distance_map(
    cameras: Cameras, index: int, points: np.ndarray, distances: np.ndarray, tolerance: float, pixels: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points camera ``index`` sees on its rendered distance map.

    A point is seen when it projects into the image and its distance to the camera agrees with the
    map at its pixel within ``tolerance`` × distance plus ``pixels`` pixel footprints (distance / f_x).

    Args:
        points: (M, 3) world coordinates.
        distances: (H, W) distance along each pixel's ray to the rendered surface (inf: none), at the
            cameras' resolution.

    Returns:
        indices (K,) into ``points`` of the seen ones, their pixels (K, 2) as (u, v), and their
        distances to the camera (K,).
    """
    points = np.asarray(points, dtype=np.float64)
    h, w = distances.shape
    uv, z = project_points(cameras, index, points)
    inside = np.flatnonzero((z > 1e-6) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h))
    distance = np.linalg.norm(points[inside] - cameras.c2w[index, :3, 3], axis=1)
    there = distances[uv[inside, 1].astype(np.int64), uv[inside, 0].astype(np.int64)]
    ok = np.abs(distance - there) <= tolerance * distance + pixels * distance / float(cameras.fx[index])
    return inside[ok], uv[inside[ok]], distance[ok]
