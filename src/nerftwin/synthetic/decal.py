"""Image decals for synthetic scenes: a flat textured square lying on a horizontal surface, such as
an ArUco marker of known size for metric-scale tests.

The decal is a thin box (its top face carries the image); the solid noise texture of the scene
is not applied to it, so the printed pattern stays black and white.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerftwin.errors import InputError
from nerftwin.synthetic.primitives import Box, _rot_z
from nerftwin.synthetic.scene import SceneObject

DECAL_THICKNESS = 0.0005
"""Half-thickness of the decal box in metres (it sits this much above the surface)."""


@dataclass
class Decal(SceneObject):
    """A square image lying flat (facing +z) on a surface.

    Attributes:
        image: (T, T) or (T, T, 3) float albedo in [0, 1]; row 0 is the decal's +y edge and
            column 0 its −x edge (the image reads upright seen from above, before ``yaw``).
        center: (3,) centre of the decal's top face.
        half: half edge of the whole decal (image) in metres.
        yaw: turn about z in radians.
    """

    image: np.ndarray | None = None
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    half: float = 0.05
    yaw: float = 0.0

    def __post_init__(self) -> None:
        if self.image is None:
            raise InputError("a decal needs an image")
        image = np.asarray(self.image, dtype=np.float64)
        if image.ndim == 2:
            image = np.repeat(image[:, :, None], 3, axis=2)
        if image.ndim != 3 or image.shape[0] != image.shape[1] or image.shape[2] != 3:
            raise InputError(f"a decal image must be square (T, T) or (T, T, 3), got {image.shape}")
        self.image = image
        self.textured = False

    def albedo(self, points: np.ndarray) -> np.ndarray:
        """(M, 3) image colour (nearest texel) at points (M, 3) on the decal; its base colour elsewhere."""
        out = np.broadcast_to(np.asarray(self.colour, dtype=np.float64), points.shape).copy()
        local = (points - np.asarray(self.center)) @ _rot_z(self.yaw)
        size = self.image.shape[0]  # type: ignore[union-attr]
        col = np.floor((local[:, 0] + self.half) / (2 * self.half) * size).astype(np.int64)
        row = np.floor((self.half - local[:, 1]) / (2 * self.half) * size).astype(np.int64)
        inside = (col >= 0) & (col < size) & (row >= 0) & (row < size)
        out[inside] = self.image[row[inside], col[inside]]  # type: ignore[index]
        return out


def aruco_image(
    marker_id: int, dictionary: str = "DICT_4X4_50", cell_pixels: int = 32, margin_cells: int = 1
) -> tuple[np.ndarray, float]:
    """A black-on-white ArUco marker image with a white margin (OpenCV's ``generateImageMarker``).

    Returns:
        (T, T) float image in [0, 1], and the fraction of its edge covered by the black square.
    """
    import cv2

    key = dictionary.upper()
    if not hasattr(cv2.aruco, key):
        raise InputError(f"unknown ArUco dictionary {dictionary!r}")
    aruco = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, key))
    cells = aruco.markerSize + 2  # data bits plus a one-cell black border
    if not 0 <= marker_id < aruco.bytesList.shape[0]:
        raise InputError(f"marker id {marker_id} is not in {dictionary} (0..{aruco.bytesList.shape[0] - 1})")
    marker = cv2.aruco.generateImageMarker(aruco, marker_id, cells * cell_pixels, borderBits=1)
    pad = margin_cells * cell_pixels
    image = np.pad(marker, pad, constant_values=255).astype(np.float64) / 255.0
    return image, cells / (cells + 2 * margin_cells)


def aruco_decal(
    size: float,
    center: tuple[float, float, float],
    marker_id: int = 0,
    dictionary: str = "DICT_4X4_50",
    yaw: float = 0.0,
    name: str = "marker",
) -> Decal:
    """An ArUco marker whose black square has edge ``size`` metres, lying on the plane z = center[2].

    The decal's box sits on the surface; its top face is at ``center[2] + 2 * DECAL_THICKNESS``.
    """
    if not size > 0:
        raise InputError(f"the marker size must be positive, got {size}")
    image, fraction = aruco_image(marker_id, dictionary)
    half = 0.5 * size / fraction
    box = Box(
        (center[0], center[1], center[2] + DECAL_THICKNESS), (half, half, DECAL_THICKNESS), yaw=yaw, faces=("+z",)
    )
    top = (center[0], center[1], center[2] + 2 * DECAL_THICKNESS)
    return Decal(name, "marker", (1.0, 1.0, 1.0), [box], image=image, center=top, half=half, yaw=yaw)


def marker_corners(decal: Decal, size: float) -> np.ndarray:
    """(4, 3) world corners of the black square in ArUco's order (top-left, top-right, bottom-right, bottom-left)."""
    s = 0.5 * size
    local = np.array([[-s, s, 0.0], [s, s, 0.0], [s, -s, 0.0], [-s, -s, 0.0]])
    return local @ _rot_z(decal.yaw).T + np.asarray(decal.center)
