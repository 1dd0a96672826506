"""Known defects for synthetic captures: blur, colour misalignment, over-exposure of chosen frames.

Used to build videos whose bad frames are known exactly, so the frame-quality filter can be
scored (detections and false rejections) against ground truth.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from nerftwin.errors import InputError
from nerftwin.io.images import to_uint8


def gaussian_blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur with standard deviation ``sigma`` pixels (kernel ±4σ, reflected borders).

    Args:
        image: (H, W) or (H, W, C), uint8 or float.

    Returns:
        Same shape and dtype.
    """
    import cv2

    if sigma <= 0:
        raise InputError(f"blur sigma must be positive, got {sigma}")
    radius = max(1, int(np.ceil(4.0 * sigma)))
    return cv2.GaussianBlur(
        np.ascontiguousarray(image),
        (2 * radius + 1, 2 * radius + 1),
        sigmaX=sigma,
        sigmaY=sigma,
        borderType=cv2.BORDER_REFLECT_101,
    )


def shift_channels(image: np.ndarray, shifts: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
    """Translate each colour channel by its own (dx, dy), sub-pixel (bilinear, replicated borders).

    Reproduces the colour-misalignment artefact of 004: red, green and blue captured at
    different positions.

    Args:
        image: (H, W, 3) RGB, uint8 or float.
        shifts: (3, 2) per-channel (dx, dy) in pixels (positive = right / down).

    Returns:
        Same shape and dtype.
    """
    import cv2

    shifts = np.asarray(shifts, dtype=np.float64)
    if shifts.shape != (3, 2):
        raise InputError(f"shifts must be (3, 2) per-channel (dx, dy), got shape {shifts.shape}")
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] < 3:
        raise InputError(f"shift_channels needs an (H, W, 3) image, got shape {array.shape}")
    out = array.copy()
    h, w = array.shape[:2]
    for c in range(3):
        if not shifts[c].any():
            continue
        matrix = np.array([[1.0, 0.0, shifts[c, 0]], [0.0, 1.0, shifts[c, 1]]])
        out[:, :, c] = cv2.warpAffine(
            np.ascontiguousarray(array[:, :, c]),
            matrix,
            (w, h),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
    return out


def overexpose(image: np.ndarray, gain: float) -> np.ndarray:
    """Multiply brightness by ``gain`` and clip, as a blown-out exposure would.

    Args:
        image: (H, W, 3) uint8 or float in [0, 1].
    """
    if gain <= 0:
        raise InputError(f"exposure gain must be positive, got {gain}")
    array = np.asarray(image)
    if array.dtype == np.uint8:
        return to_uint8(np.clip(array.astype(np.float64) * gain / 255.0, 0.0, 1.0))
    return np.clip(array * gain, 0.0, 1.0).astype(array.dtype)


def degrade_frames(
    frames: Sequence[np.ndarray],
    blur: Mapping[int, float] | None = None,
    shift: Mapping[int, Sequence[Sequence[float]]] | None = None,
    gain: Mapping[int, float] | None = None,
) -> list[np.ndarray]:
    """Copy of ``frames`` with chosen frames blurred, colour-shifted or over-exposed.

    Args:
        frames: (H, W, 3) images in filming order.
        blur: frame index -> Gaussian sigma in pixels.
        shift: frame index -> (3, 2) per-channel (dx, dy) shifts in pixels.
        gain: frame index -> brightness gain (clipped).

    Returns:
        New list; frames not named are the same objects as the input's.
    """
    out = list(frames)
    for name, table in (("blur", blur), ("shift", shift), ("gain", gain)):
        for index in table or {}:
            if not 0 <= index < len(out):
                raise InputError(f"{name} names frame {index}, but there are only {len(out)} frames")
    for index, sigma in (blur or {}).items():
        out[index] = gaussian_blur(out[index], sigma)
    for index, shifts in (shift or {}).items():
        out[index] = shift_channels(out[index], shifts)
    for index, factor in (gain or {}).items():
        out[index] = overexpose(out[index], factor)
    return out
