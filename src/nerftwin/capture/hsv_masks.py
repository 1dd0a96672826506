"""HSV image masks (003 §3.2.2): threshold a backdrop colour, invert, dilate, fill the background.

Thresholds are in OpenCV's 8-bit HSV scale: H in 0–179 (degrees / 2), S and V in 0–255. A hue
range whose lower bound exceeds its upper bound wraps around red (e.g. H 170–10). A mask is
True (written 255) where the pixel belongs to the target and is used for training.

``auto`` thresholds come from the images' hue histogram: its dominant peak (over pixels with
enough saturation to have a hue) is taken as the backdrop, widened until the histogram falls
below ``auto_fraction`` of the peak; S and V bounds are percentiles of the pixels in that hue
range, so a green screen under uneven light is covered.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerftwin.errors import InputError
from nerftwin.io.images import check_hsv, rgb_to_hsv

BACKGROUNDS = ("black", "white", "keep")


@dataclass
class MasksConfig:
    """Options of ``nerftwin masks``."""

    hsv_lower: tuple[int, int, int] | None = None
    """Lower H,S,V bound of the thresholded colour (OpenCV scale: H 0–179, S/V 0–255), e.g. 66,24,141; None or auto:
    found from the images (the dominant hue peak)."""
    hsv_upper: tuple[int, int, int] | None = None
    """Upper H,S,V bound (inclusive), e.g. 101,67,206; None or auto: found. Lower H > upper H wraps around red."""
    invert: bool = True
    """The range is the backdrop and the mask keeps what is outside it (003); False: the range is the target."""
    dilate: int = 2
    """Grow the kept region by this many pixels (square (2·dilate+1)² max filter, 003's dilation); 0 = off."""
    background: str = "black"
    """Write background-filled copies to DATA/masked/: black (003 trains better on black), white, or keep (none)."""
    plot: bool = True
    """Also draw DATA/masks_hsv.png (hue histogram with the range, and the first image masked)."""
    # auto
    auto_min_saturation: int = 20
    """Pixels with less saturation (0–255) have no reliable hue and are left out of the hue histogram."""
    auto_fraction: float = 0.05
    """The hue range extends from the peak until the (smoothed) histogram falls below this fraction of it."""
    auto_percentile: float = 0.5
    """S and V bounds are the this-th and (100 − this)-th percentiles of the backdrop-hue pixels."""
    auto_margin: int = 5
    """Extra units added on each side of the S and V bounds (and of the hue range)."""
    auto_max_pixels: int = 2_000_000
    """At most this many pixels (sampled evenly from every image) feed the histogram."""

    def validate(self) -> None:
        """Raise InputError on out-of-range options."""
        if (self.hsv_lower is None) != (self.hsv_upper is None):
            raise InputError("give both --hsv-lower and --hsv-upper, or set both to auto")
        for name, value in (("--hsv-lower", self.hsv_lower), ("--hsv-upper", self.hsv_upper)):
            if value is not None:
                check_hsv(value, name)
        if self.hsv_lower is not None and self.hsv_upper is not None:
            for axis, lo, hi in zip("SV", self.hsv_lower[1:], self.hsv_upper[1:]):
                if lo > hi:
                    raise InputError(
                        f"{axis} lower bound {lo} is above the upper bound {hi}; only the hue range may wrap"
                    )
        if self.dilate < 0:
            raise InputError(f"--dilate must be 0 or a positive number of pixels, got {self.dilate}")
        if self.background not in BACKGROUNDS:
            raise InputError(f"--background must be one of {', '.join(BACKGROUNDS)}, got {self.background!r}")
        if not 0 < self.auto_fraction < 1:
            raise InputError(f"auto_fraction must be in (0, 1), got {self.auto_fraction}")
        if not 0 <= self.auto_percentile < 50:
            raise InputError(f"auto_percentile must be in [0, 50), got {self.auto_percentile}")


def hsv_in_range(hsv: np.ndarray, lower: tuple[int, int, int], upper: tuple[int, int, int]) -> np.ndarray:
    """Pixels whose H, S and V lie in the inclusive ranges; a hue range with lower > upper wraps.

    Args:
        hsv: (..., 3) uint8 HSV on OpenCV's scale.

    Returns:
        (...) bool.
    """
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    if lower[0] <= upper[0]:
        hue = (h >= lower[0]) & (h <= upper[0])
    else:
        hue = (h >= lower[0]) | (h <= upper[0])
    return hue & (s >= lower[1]) & (s <= upper[1]) & (v >= lower[2]) & (v <= upper[2])


def dilate_mask(mask: np.ndarray, pixels: int) -> np.ndarray:
    """Grow a mask by ``pixels`` with a square (2·pixels+1)² kernel (003: d(x,y) = max over the kernel).

    Args:
        mask: (H, W) bool.

    Returns:
        (H, W) bool.
    """
    import cv2

    if pixels < 0:
        raise InputError(f"dilation must be 0 or more pixels, got {pixels}")
    if pixels == 0:
        return mask.copy()
    kernel = np.ones((2 * pixels + 1, 2 * pixels + 1), np.uint8)
    return cv2.dilate(mask.astype(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0


def image_mask(
    rgb: np.ndarray, lower: tuple[int, int, int], upper: tuple[int, int, int], invert: bool = True, dilate: int = 0
) -> np.ndarray:
    """Target mask of one image: HSV threshold, optional inversion, then dilation of the kept region.

    Args:
        rgb: (H, W, 3) RGB, uint8 or float in [0, 1].
        lower, upper: inclusive H,S,V bounds on OpenCV's scale.
        invert: the range describes the backdrop (keep what is outside it).
        dilate: pixels to grow the kept region by.

    Returns:
        (H, W) bool, True = target (used for training).
    """
    inside = hsv_in_range(rgb_to_hsv(rgb), lower, upper)
    keep = ~inside if invert else inside
    return dilate_mask(keep, dilate)


def fill_background(rgb: np.ndarray, mask: np.ndarray, background: str) -> np.ndarray:
    """Set the pixels outside ``mask`` to black or white (``keep`` returns the image unchanged).

    Args:
        rgb: (H, W, 3) image, uint8 or float.
        mask: (H, W) bool, True = keep the pixel.
    """
    if background not in BACKGROUNDS:
        raise InputError(f"background must be one of {', '.join(BACKGROUNDS)}, got {background!r}")
    if background == "keep":
        return rgb
    out = np.array(rgb, copy=True)
    fill = 0 if background == "black" else (255 if out.dtype == np.uint8 else 1.0)
    out[~mask] = fill
    return out


def _hue_run(hist: np.ndarray, peak: int, floor: float) -> tuple[int, int]:
    """Circular run of bins around ``peak`` whose value is at least ``floor``: (first, last) bin."""
    n = len(hist)
    lo = peak
    for _ in range(n - 1):
        if hist[(lo - 1) % n] < floor:
            break
        lo -= 1
    hi = peak
    for _ in range(n - 1 - (peak - lo)):
        if hist[(hi + 1) % n] < floor:
            break
        hi += 1
    return lo % n, hi % n


def hue_histogram(hsv: np.ndarray, min_saturation: int) -> np.ndarray:
    """(180,) counts of hue over pixels with saturation ≥ ``min_saturation`` (and value ≥ it too)."""
    pixels = hsv.reshape(-1, 3)
    chromatic = (pixels[:, 1] >= min_saturation) & (pixels[:, 2] >= min_saturation)
    return np.bincount(pixels[chromatic, 0], minlength=180)[:180].astype(np.float64)


def auto_hsv_range(
    hsv_pixels: np.ndarray, config: MasksConfig | None = None
) -> tuple[tuple[int, int, int], tuple[int, int, int], dict]:
    """The backdrop's HSV range from the dominant peak of the hue histogram.

    Args:
        hsv_pixels: (N, 3) uint8 HSV pixels (OpenCV scale) sampled from the images.

    Returns:
        (lower, upper, details): inclusive bounds and ``{"hue_histogram": (180,), "peak": int}``.

    Raises:
        InputError: no pixel is saturated enough to have a hue (a grey backdrop: give
            --hsv-lower/--hsv-upper by hand).
    """
    from scipy.ndimage import gaussian_filter1d

    config = config or MasksConfig()
    hist = hue_histogram(hsv_pixels, config.auto_min_saturation)
    if hist.sum() < 100:
        raise InputError(
            "auto HSV: the images have almost no saturated pixels (a grey or white backdrop?); "
            "give --hsv-lower H,S,V --hsv-upper H,S,V by hand"
        )
    smooth = gaussian_filter1d(hist, sigma=1.5, mode="wrap")
    peak = int(np.argmax(smooth))
    lo, hi = _hue_run(smooth, peak, config.auto_fraction * smooth[peak])
    lo, hi = (lo - config.auto_margin) % 180, (hi + config.auto_margin) % 180
    width = (hi - lo) % 180
    if width >= 179 - 2 * config.auto_margin:
        raise InputError(
            "auto HSV: the hue histogram has no distinct peak (no single-colour backdrop); "
            "give --hsv-lower/--hsv-upper by hand"
        )
    lower_h, upper_h = int(lo), int(hi)
    in_hue = hsv_in_range(hsv_pixels, (lower_h, config.auto_min_saturation, 0), (upper_h, 255, 255))
    sv = hsv_pixels[in_hue, 1:].astype(np.float64)
    q = config.auto_percentile
    s_lo, v_lo = np.percentile(sv, q, axis=0) - config.auto_margin
    s_hi, v_hi = np.percentile(sv, 100 - q, axis=0) + config.auto_margin
    lower = (lower_h, int(np.clip(np.floor(s_lo), 0, 255)), int(np.clip(np.floor(v_lo), 0, 255)))
    upper = (upper_h, int(np.clip(np.ceil(s_hi), 0, 255)), int(np.clip(np.ceil(v_hi), 0, 255)))
    return lower, upper, {"hue_histogram": hist, "peak": peak}


def sample_pixels(images: list[np.ndarray], max_pixels: int) -> np.ndarray:
    """(N, 3) pixels taken on an even grid from every image, N ≤ ``max_pixels`` (about)."""
    total = sum(im.shape[0] * im.shape[1] for im in images)
    step = max(1, int(np.ceil(np.sqrt(total / max(1, max_pixels)))))
    return np.concatenate([im[::step, ::step, :3].reshape(-1, 3) for im in images])
