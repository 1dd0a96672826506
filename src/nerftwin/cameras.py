"""Pinhole cameras with optional OpenCV distortion, camera-to-world in the OpenGL convention.

Convention (DESIGN.md): x right, y up, the camera looks down −z; pixel (u, v) has u to the right
and v downwards, with pixel centres at integer + 0.5.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nerftwin.errors import InputError, PoseError

CAMERA_MODELS = ("PINHOLE", "OPENCV", "OPENCV_FISHEYE")
"""Supported models. Distortion parameters are always stored as (k1, k2, k3, k4, p1, p2), as in
nerfstudio; OPENCV uses k1, k2, k3, p1, p2 and OPENCV_FISHEYE uses k1..k4."""

DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")

# OpenCV (x right, y down, looks down +z) <-> OpenGL (x right, y up, looks down -z): flip y and z.
OPENCV_TO_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass
class Cameras:
    """A set of N cameras.

    Attributes:
        c2w: (N, 4, 4) float64 camera-to-world matrices, OpenGL convention.
        fx, fy, cx, cy: (N,) float64 intrinsics in pixels.
        width, height: (N,) int64 image size in pixels.
        distortion: (N, 6) float64 (k1, k2, k3, k4, p1, p2); zeros for PINHOLE.
        camera_model: one of ``CAMERA_MODELS``, shared by all cameras.
    """

    c2w: np.ndarray
    fx: np.ndarray
    fy: np.ndarray
    cx: np.ndarray
    cy: np.ndarray
    width: np.ndarray
    height: np.ndarray
    distortion: np.ndarray = field(default=None)  # type: ignore[assignment]
    camera_model: str = "PINHOLE"

    def __post_init__(self) -> None:
        self.c2w = np.asarray(self.c2w, dtype=np.float64)
        if self.c2w.ndim == 2:
            self.c2w = self.c2w[None]
        if self.c2w.ndim != 3 or self.c2w.shape[1:] not in ((4, 4), (3, 4)):
            raise InputError(f"c2w must have shape (N, 4, 4) or (N, 3, 4), got {self.c2w.shape}")
        if self.c2w.shape[1] == 3:
            bottom = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (len(self.c2w), 1, 4))
            self.c2w = np.concatenate([self.c2w, bottom], axis=1)
        n = len(self.c2w)
        if not np.isfinite(self.c2w).all():
            bad = int(np.flatnonzero(~np.isfinite(self.c2w).reshape(n, -1).all(axis=1))[0])
            raise PoseError(f"camera {bad} has a non-finite pose (NaN or inf)")
        for name in ("fx", "fy", "cx", "cy"):
            setattr(self, name, _broadcast(getattr(self, name), n, name, np.float64))
        for name in ("width", "height"):
            setattr(self, name, _broadcast(getattr(self, name), n, name, np.int64))
        if self.distortion is None:
            self.distortion = np.zeros((n, 6))
        self.distortion = np.broadcast_to(np.asarray(self.distortion, dtype=np.float64), (n, 6)).copy()
        if self.camera_model not in CAMERA_MODELS:
            raise InputError(
                f"camera model {self.camera_model!r} is not supported; use one of {', '.join(CAMERA_MODELS)}"
            )
        if (self.fx <= 0).any() or (self.fy <= 0).any():
            raise InputError("focal lengths must be positive")
        if (self.width <= 0).any() or (self.height <= 0).any():
            raise InputError("image sizes must be positive")

    def __len__(self) -> int:
        return len(self.c2w)

    def __getitem__(self, index: int | slice | np.ndarray) -> "Cameras":
        """The cameras selected by an index, slice, index array or boolean mask (always a set)."""
        if isinstance(index, (int, np.integer)):
            index = np.array([int(index)])
        return Cameras(
            c2w=self.c2w[index],
            fx=self.fx[index],
            fy=self.fy[index],
            cx=self.cx[index],
            cy=self.cy[index],
            width=self.width[index],
            height=self.height[index],
            distortion=self.distortion[index],
            camera_model=self.camera_model,
        )

    @property
    def centers(self) -> np.ndarray:
        """(N, 3) camera centres in world coordinates."""
        return self.c2w[:, :3, 3].copy()

    @property
    def has_distortion(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return self.camera_model != "PINHOLE" and bool(np.any(self.distortion != 0))

    def intrinsics_matrix(self, i: int) -> np.ndarray:
        """(3, 3) pinhole matrix K of camera ``i`` (OpenCV pixel convention)."""
        return np.array([[self.fx[i], 0.0, self.cx[i]], [0.0, self.fy[i], self.cy[i]], [0.0, 0.0, 1.0]])

    def scaled(self, factor: float) -> "Cameras":
        """The same cameras for images resized by ``factor`` (e.g. 0.5 halves width and height)."""
        width = np.maximum(1, np.rint(self.width * factor)).astype(np.int64)
        height = np.maximum(1, np.rint(self.height * factor)).astype(np.int64)
        sx, sy = width / self.width, height / self.height
        return Cameras(
            self.c2w,
            self.fx * sx,
            self.fy * sy,
            self.cx * sx,
            self.cy * sy,
            width,
            height,
            self.distortion,
            self.camera_model,
        )

    def transformed(self, transform: np.ndarray) -> "Cameras":
        """The cameras moved by a 4×4 similarity ``transform`` (world → new world).

        Rotation columns are renormalised so c2w stays a rigid transform when ``transform`` scales.
        """
        c2w = np.asarray(transform, dtype=np.float64) @ self.c2w
        c2w[:, :3, :3] /= np.linalg.norm(c2w[:, :3, :3], axis=1, keepdims=True)
        return Cameras(
            c2w, self.fx, self.fy, self.cx, self.cy, self.width, self.height, self.distortion, self.camera_model
        )


def _broadcast(value: object, n: int, name: str, dtype: type) -> np.ndarray:
    array = np.asarray(value, dtype=dtype)
    if array.ndim == 0:
        return np.full(n, array, dtype=dtype)
    if array.shape != (n,):
        raise InputError(f"{name} must be a scalar or have shape ({n},), got {array.shape}")
    return array.copy()


def focal_from_fov(fov_rad: float, size_px: float) -> float:
    """Focal length in pixels for a full field of view ``fov_rad`` across ``size_px`` pixels."""
    if not 0.0 < fov_rad < np.pi:
        raise InputError(f"field of view must be in (0, pi) radians, got {fov_rad}")
    return 0.5 * size_px / np.tan(0.5 * fov_rad)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """(4, 4) OpenGL camera-to-world matrix at ``eye`` looking at ``target`` (world z up by default)."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    back = eye - target
    norm = np.linalg.norm(back)
    if norm == 0:
        raise InputError("look_at: eye and target coincide")
    back /= norm
    right = np.cross(up, back)
    if np.linalg.norm(right) < 1e-9:  # looking straight along up: pick any perpendicular
        right = np.cross(np.array([0.0, 1.0, 0.0]), back)
    right /= np.linalg.norm(right)
    true_up = np.cross(back, right)
    c2w = np.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, true_up, back, eye
    return c2w
