"""Image files: read as float RGB(A) in [0, 1], write PNG atomically (OpenCV)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from nerftwin.errors import FormatError, InputError
from nerftwin.io.atomic import atomic_path

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp", ".exr")


def read_image(path: str | os.PathLike[str]) -> np.ndarray:
    """Read an image as float32 in [0, 1].

    Returns:
        (H, W, 3) RGB, or (H, W, 4) RGBA when the file has an alpha channel. 16-bit files keep
        their precision.
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError(f"image not found: {path}")
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise FormatError(
            f"{path} is not a readable image (corrupt, truncated or not an image); replace or re-extract it"
        )
    scale = 65535.0 if raw.dtype == np.uint16 else (1.0 if np.issubdtype(raw.dtype, np.floating) else 255.0)
    image = raw.astype(np.float32) / scale
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    elif image.shape[2] == 4:
        image = image[:, :, [2, 1, 0, 3]]
    else:
        image = image[:, :, 2::-1]
    return np.ascontiguousarray(image)


def read_mask(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a mask image as (H, W) bool: True where the pixel is used (non-zero)."""
    image = read_image(path)
    return image[:, :, :3].max(axis=2) > 0.5 / 255.0


def read_image_size(path: str | os.PathLike[str]) -> tuple[int, int]:
    """(width, height) of an image file, read from its header where possible."""
    from PIL import Image

    path = Path(path)
    if not path.is_file():
        raise InputError(f"image not found: {path}")
    try:
        with Image.open(path) as im:
            return int(im.width), int(im.height)
    except Exception as exc:
        raise FormatError(f"{path} is not a readable image ({exc})") from exc


def composite(image: np.ndarray, background: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """Composite straight-alpha RGBA over a background colour.

    Args:
        image: (H, W, 4) RGBA or (H, W, 3) RGB float in [0, 1] (RGB is returned unchanged).
        background: (3,) RGB in [0, 1].

    Returns:
        (H, W, 3) float32 RGB.
    """
    if image.shape[-1] == 3:
        return image
    alpha = image[..., 3:4]
    bg = np.asarray(background, dtype=np.float32).reshape(1, 1, 3)
    return (image[..., :3] * alpha + bg * (1.0 - alpha)).astype(np.float32)


def to_uint8(image: np.ndarray) -> np.ndarray:
    """Float [0, 1] image to uint8 with rounding; uint8 input passes through."""
    if image.dtype == np.uint8:
        return image
    return np.clip(np.rint(np.asarray(image, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)


def write_image(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write an image atomically (format from the suffix; PNG recommended).

    Args:
        image: (H, W), (H, W, 3) RGB or (H, W, 4) RGBA; float in [0, 1], uint8, or uint16
            (written as 16-bit where the format allows).
    """
    import cv2

    array = np.asarray(image)
    if array.dtype != np.uint16:
        array = to_uint8(array)
    if array.ndim == 3 and array.shape[2] == 3:
        array = array[:, :, ::-1]
    elif array.ndim == 3 and array.shape[2] == 4:
        array = array[:, :, [2, 1, 0, 3]]
    elif array.ndim != 2:
        raise InputError(f"cannot write an image of shape {array.shape}")
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(array)):
            raise InputError(f"could not write image {path} (unsupported suffix?)")
    return Path(path)


def resize_image(image: np.ndarray, downscale: int) -> np.ndarray:
    """Shrink an (H, W, C) or (H, W) float image by an integer factor with area averaging (OpenCV)."""
    if downscale == 1:
        return image
    import cv2

    h, w = image.shape[:2]
    size = (max(1, int(round(w / downscale))), max(1, int(round(h / downscale))))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


HSV_MAX = (179, 255, 255)
"""Largest H, S and V on OpenCV's 8-bit HSV scale (H is degrees / 2)."""


def check_hsv(value: tuple[int, int, int], name: str = "HSV") -> tuple[int, int, int]:
    """Validate an H,S,V triple on OpenCV's scale and return it as ints."""
    if len(value) != 3:
        raise InputError(f"{name} needs three numbers H,S,V, got {value}")
    triple = tuple(int(v) for v in value)
    for axis, v, top in zip("HSV", triple, HSV_MAX):
        if not 0 <= v <= top:
            raise InputError(f"{name}: {axis} = {v} is outside 0–{top} (OpenCV HSV scale: H 0–179, S and V 0–255)")
    return triple  # type: ignore[return-value]


def parse_hsv(text: str, name: str = "HSV") -> tuple[int, int, int] | None:
    """Parse ``"H,S,V"`` (OpenCV's 8-bit scale, e.g. ``"66,24,141"``; numbers are rounded) or ``"auto"`` (None).

    Raises:
        InputError: not three numbers, or one out of range (``name`` says which option).
    """
    if text.strip().lower() == "auto":
        return None
    parts = [p for p in text.replace(" ", "").split(",") if p]
    try:
        values = tuple(int(round(float(p))) for p in parts)
    except ValueError as exc:
        raise InputError(f"{name} must be H,S,V numbers (e.g. 66,24,141) or auto, got {text!r}") from exc
    return check_hsv(values, name)


def rgb_to_hsv(rgb: np.ndarray) -> np.ndarray:
    """RGB to HSV on OpenCV's 8-bit scale (``cv2.cvtColor``).

    Args:
        rgb: (..., 3) colours (extra channels after the third are ignored): uint8, other integers in
            0–255, or float in [0, 1] (rounded to 8 bits).

    Returns:
        The same leading shape, uint8 H (0–179), S and V (0–255).
    """
    import cv2

    array = np.asarray(rgb)[..., :3]
    if np.issubdtype(array.dtype, np.integer) and array.dtype != np.uint8:
        array = np.clip(array, 0, 255).astype(np.uint8)
    else:
        array = to_uint8(array)
    if array.size == 0:
        return np.zeros(array.shape, dtype=np.uint8)
    hsv = cv2.cvtColor(np.ascontiguousarray(array.reshape(-1, 1, 3)), cv2.COLOR_RGB2HSV)
    return hsv.reshape(array.shape)
