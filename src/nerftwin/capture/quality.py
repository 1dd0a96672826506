"""Per-frame quality measures: sharpness, exposure (clipped fraction), colour misalignment.

All three are cheap, deterministic image measures (no trained network), so the reason a frame is
dropped can be checked by hand:

- sharpness: variance of the Laplacian of the grey image, on the 0–255 scale (Pech-Pacheco et
  al. 2000); blur removes high frequencies and the variance falls sharply.
- exposure: the fraction of the subject's pixels whose grey level is clipped (≤ ``low`` or
  ≥ ``high``). A uniform black or white backdrop (a clipped region connected to the image border)
  is not the subject and is left out, unless too little is left for a subject
  (``MIN_SUBJECT_FRACTION``): a frame blown out or crushed as a whole is then judged whole.
- colour misalignment (004 §2.1): when the red, green and blue planes are captured at different
  positions the channels are displaced against each other. The displacement of the red and blue
  channels' gradient-magnitude maps against the green one is measured by (low-pass weighted)
  phase correlation, in pixels of the frame; an aligned frame measures a fraction of a pixel.
"""

from __future__ import annotations

import numpy as np

from nerftwin.errors import InputError

ANALYSIS_SIZE = 1024
"""Misalignment is measured on the frame downscaled so its longer side is at most this (pixels)."""
PRE_BLUR = 1.0
"""Gaussian sigma (pixels) applied to each channel before its edge map is taken."""
CUTOFF = 0.12
"""Scale (cycles per pixel) of the Gaussian low-pass weighting of the phase correlation."""
MIN_RESPONSE = 0.12
"""Correlation peaks below this mean the channels share too little structure to register (unrelated
channels peak near 0.05, aligned real photos near 0.9, synthetic frames shifted by 3–5 px above 0.2)."""
MIN_SUBJECT_FRACTION = 0.2
"""A clipped backdrop is left out only when the rest of the frame (the subject) covers at least this fraction
of it. A photo of an object on black or white fills more (a 640×480 ring of a plaster temple on black: 30–57 %);
a frame blown out by 5–10× over a textured scene keeps 5–16 % unclipped and is judged whole."""
BACKDROP_CLOSING = 3
"""Side (pixels) of the square closing that joins a clipped backdrop across sensor-noise specks before labelling."""


def to_gray(image: np.ndarray) -> np.ndarray:
    """Grey levels on the 0–255 scale.

    Args:
        image: (H, W) grey or (H, W, 3|4) RGB(A); uint8, or float in [0, 1].

    Returns:
        (H, W) uint8 for uint8 input, float32 on the 0–255 scale for float input
        (ITU-R BT.601 luma: 0.299 R + 0.587 G + 0.114 B).
    """
    import cv2

    array = np.asarray(image)
    if array.ndim == 3 and array.shape[2] in (3, 4):
        array = array[:, :, :3]
    elif array.ndim != 2:
        raise InputError(f"expected an (H, W) or (H, W, 3) image, got shape {array.shape}")
    if array.shape[0] < 3 or array.shape[1] < 3:
        raise InputError(f"image of shape {array.shape} is too small to measure (needs at least 3×3 pixels)")
    if array.dtype != np.uint8:
        array = np.asarray(array, dtype=np.float32) * np.float32(255.0)
    if array.ndim == 3:
        array = cv2.cvtColor(np.ascontiguousarray(array), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(array)


def sharpness(image: np.ndarray) -> float:
    """Variance of the Laplacian (3×3, 4-neighbour kernel, reflected borders) of the grey image.

    Args:
        image: (H, W) grey or (H, W, 3) RGB; uint8 or float in [0, 1] (measured on 0–255).

    Returns:
        The variance (0 for a flat image); larger is sharper. Only comparable between frames of
        the same size and content scale, which is why nerftwin compares it to the video's median.
    """
    import cv2

    gray = to_gray(image)
    depth = cv2.CV_16S if gray.dtype == np.uint8 else cv2.CV_32F
    _, std = cv2.meanStdDev(cv2.Laplacian(gray, depth, ksize=1))
    return float(std[0, 0]) ** 2


def sharpness_reference(image: np.ndarray) -> float:
    """Slow, obviously correct :func:`sharpness` in numpy (float64, explicit stencil)."""
    gray = to_gray(image).astype(np.float64)
    p = np.pad(gray, 1, mode="reflect")  # numpy "reflect" is OpenCV's BORDER_REFLECT_101
    lap = p[:-2, 1:-1] + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:] - 4.0 * p[1:-1, 1:-1]
    return float(lap.var())


def clipped_fractions(image: np.ndarray, low: float = 5.0, high: float = 250.0) -> tuple[float, float]:
    """Fractions of under- and over-exposed pixels.

    Args:
        image: (H, W) or (H, W, 3) RGB; uint8 or float in [0, 1].
        low: grey levels at or below this (0–255) count as under-exposed.
        high: grey levels at or above this (0–255) count as over-exposed.

    Returns:
        (under, over), each in [0, 1].
    """
    if not 0 <= low < high <= 255:
        raise InputError(f"clip levels must satisfy 0 <= low < high <= 255, got low={low}, high={high}")
    gray = to_gray(image)
    n = gray.size
    return float(np.count_nonzero(gray <= low)) / n, float(np.count_nonzero(gray >= high)) / n


def backdrop_mask(
    image: np.ndarray, low: float = 5.0, high: float = 250.0, valid: np.ndarray | None = None
) -> np.ndarray:
    """Pixels of a uniform black or white backdrop: clipped regions connected to the image border.

    The under-exposed (≤ ``low``) and the over-exposed (≥ ``high``) pixels are each closed
    (``BACKDROP_CLOSING``, so noise specks do not split a backdrop) and labelled (8-connected);
    the components that touch the image border are the backdrop. Clipped pixels enclosed by the
    subject (a shadow, a highlight) are not.

    Args:
        image: (H, W) grey or (H, W, 3) RGB; uint8 or float in [0, 1].
        low, high: clip levels on the 0–255 scale, as in :func:`clipped_fractions`.
        valid: (H, W) bool pixels to consider (e.g. opaque ones); None = all.

    Returns:
        (H, W) bool, True on the backdrop (never on an invalid pixel).
    """
    return _backdrop(to_gray(image), low, high, valid)


def _backdrop(gray: np.ndarray, low: float, high: float, valid: np.ndarray | None) -> np.ndarray:
    """:func:`backdrop_mask` of a (H, W) grey image already on the 0–255 scale."""
    import cv2

    if not 0 <= low < high <= 255:
        raise InputError(f"clip levels must satisfy 0 <= low < high <= 255, got low={low}, high={high}")
    if valid is not None and np.shape(valid) != gray.shape:
        raise InputError(f"valid mask of shape {np.shape(valid)} does not match the image's {gray.shape}")
    kernel = np.ones((BACKDROP_CLOSING, BACKDROP_CLOSING), np.uint8)
    out = np.zeros(gray.shape, dtype=bool)
    for clipped in (gray <= low, gray >= high):
        if valid is not None:
            clipped &= valid
        if not clipped.any():
            continue
        closed = cv2.morphologyEx(clipped.astype(np.uint8), cv2.MORPH_CLOSE, kernel)
        n, labels = cv2.connectedComponents(closed, connectivity=8)
        on_border = np.zeros(n, dtype=bool)
        on_border[np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])] = True
        on_border[0] = False  # label 0: the unclipped pixels
        out |= on_border[labels]
    if valid is not None:
        out &= valid
    return out


def subject_clipped_fractions(
    image: np.ndarray, low: float = 5.0, high: float = 250.0, valid: np.ndarray | None = None
) -> tuple[float, float, float]:
    """Fractions of under- and over-exposed pixels of the subject, a uniform clipped backdrop left out.

    The backdrop is :func:`backdrop_mask`; it is left out only when the subject (the valid pixels
    not on it) covers at least ``MIN_SUBJECT_FRACTION`` of the valid pixels. Otherwise the frame is
    judged whole, so an all-black or blown-out frame still counts as clipped.

    Args:
        image: (H, W) grey or (H, W, 3) RGB; uint8 or float in [0, 1].
        low, high: clip levels on the 0–255 scale.
        valid: (H, W) bool pixels to consider (e.g. opaque ones); None = all.

    Returns:
        (under, over, backdrop): under and over in [0, 1] of the subject's pixels; backdrop the
        fraction of the valid pixels left out (0 when the frame is judged whole).
    """
    gray = to_gray(image)
    valid_mask = np.ones(gray.shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    if valid_mask.shape != gray.shape:
        raise InputError(f"valid mask of shape {valid_mask.shape} does not match the image's {gray.shape}")
    n_valid = int(np.count_nonzero(valid_mask))
    if n_valid == 0:
        raise InputError("no valid pixel to judge the exposure of")
    backdrop = _backdrop(gray, low, high, valid_mask)
    subject = valid_mask & ~backdrop
    n_subject = int(np.count_nonzero(subject))
    if n_subject < MIN_SUBJECT_FRACTION * n_valid:
        subject, n_subject, left_out = valid_mask, n_valid, 0.0
    else:
        left_out = 1.0 - n_subject / n_valid
    levels = gray[subject]
    under = float(np.count_nonzero(levels <= low)) / n_subject
    over = float(np.count_nonzero(levels >= high)) / n_subject
    return under, over, left_out


def _gradient_magnitude(channel: np.ndarray) -> np.ndarray:
    """(H, W) float32 Sobel gradient magnitude of one channel."""
    import cv2

    gx = cv2.Sobel(channel, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(channel, cv2.CV_32F, 0, 1, ksize=3)
    return cv2.magnitude(gx, gy)


def _parabolic_offset(minus: float, centre: float, plus: float) -> float:
    """Sub-sample offset of a peak from three samples (a parabola through them), in [-0.5, 0.5]."""
    curvature = minus - 2.0 * centre + plus
    if curvature >= 0:
        return 0.0
    return float(np.clip(0.5 * (minus - plus) / curvature, -0.5, 0.5))


def _spectrum(a: np.ndarray, window: np.ndarray) -> np.ndarray:
    """Real FFT (complex64) of a Hann-windowed (H, W) array."""
    from scipy import fft

    return fft.rfft2(np.asarray(a, dtype=np.float32) * window)


def _hann(h: int, w: int) -> np.ndarray:
    return np.outer(np.hanning(h), np.hanning(w)).astype(np.float32)


def _correlate_spectra(
    fa: np.ndarray, fb: np.ndarray, shape: tuple[int, int], cutoff: float | None
) -> tuple[tuple[float, float], float]:
    """Peak of the (weighted) normalised cross-power spectrum of two rfft2 spectra; see
    :func:`weighted_phase_correlation`."""
    from scipy import fft

    h, w = shape
    cross = fb * np.conj(fa)
    cross /= np.abs(cross) + np.float32(1e-12)
    weight_sum = float(h * w)
    if cutoff is not None:
        fy = fft.fftfreq(h).astype(np.float32)[:, None]
        fx = fft.rfftfreq(w).astype(np.float32)[None, :]
        weight = np.exp(-0.5 * (fx**2 + fy**2) / np.float32(cutoff) ** 2)
        cross *= weight
        mirrored = np.ones(weight.shape[1], dtype=np.float32)  # rfft columns that stand for two
        mirrored[1 : (w + 1) // 2] = 2.0
        weight_sum = float((weight * mirrored).sum())
    surface = fft.irfft2(cross, s=(h, w))
    iy, ix = np.unravel_index(int(np.argmax(surface)), surface.shape)
    peak = float(surface[iy, ix]) * h * w / weight_sum
    dy = iy + _parabolic_offset(surface[(iy - 1) % h, ix], surface[iy, ix], surface[(iy + 1) % h, ix])
    dx = ix + _parabolic_offset(surface[iy, (ix - 1) % w], surface[iy, ix], surface[iy, (ix + 1) % w])
    if dy > h / 2:
        dy -= h
    if dx > w / 2:
        dx -= w
    return (float(dx), float(dy)), peak


def weighted_phase_correlation(
    a: np.ndarray, b: np.ndarray, cutoff: float | None = CUTOFF
) -> tuple[tuple[float, float], float]:
    """Translation of ``b`` relative to ``a`` by phase correlation, optionally low-pass weighted.

    The normalised cross-power spectrum is multiplied by a Gaussian exp(-f² / 2 cutoff²)
    (f in cycles per pixel) before the inverse transform, so the estimate rests on the coarse
    structure. Video and JPEG store colour at half resolution (4:2:0): their colour channels'
    fine detail is the luma's, aligned, and unweighted phase correlation then reads a shifted
    channel as aligned. Both inputs are Hann-windowed; the peak is refined by a parabola per axis.

    Args:
        a, b: (H, W) float arrays of the same shape.
        cutoff: Gaussian weighting scale in cycles per pixel; None = plain phase correlation.

    Returns:
        ((dx, dy), peak): shift in pixels (positive = ``b`` is right / below ``a``) and the peak
        height of the correlation surface (1 for identical inputs, near 0 for unrelated ones).
    """
    if a.shape != b.shape or a.ndim != 2:
        raise InputError(f"phase correlation needs two (H, W) arrays of the same shape, got {a.shape} and {b.shape}")
    window = _hann(*a.shape)
    return _correlate_spectra(_spectrum(a, window), _spectrum(b, window), a.shape, cutoff)


def channel_shifts(image: np.ndarray, analysis_size: int = ANALYSIS_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """Displacement of the red and blue channels against the green one.

    Each channel is smoothed (Gaussian, ``PRE_BLUR`` pixels), turned into a gradient-magnitude
    (edge) map, so that channels whose brightness differs still match, and the edge maps are
    registered by low-pass weighted phase correlation (:func:`weighted_phase_correlation`).

    Args:
        image: (H, W, 3) RGB, uint8 or float in [0, 1].
        analysis_size: the frame is downscaled (area filter) so its longer side is at most this
            before measuring; shifts are scaled back to the frame's pixels.

    Returns:
        shifts: (2, 2) float64, rows (dx, dy) of red and of blue relative to green, in pixels of
            ``image`` (positive x = right, positive y = down).
        response: (2,) correlation peak heights; low values mean little shared structure (a
            flat frame), where the shift is unreliable.
    """
    import cv2

    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] < 3:
        raise InputError(f"colour misalignment needs an (H, W, 3) RGB image, got shape {array.shape}")
    if min(array.shape[:2]) < 8:
        raise InputError(f"image of shape {array.shape} is too small to measure colour misalignment (needs 8×8 pixels)")
    rgb = np.ascontiguousarray(array[:, :, :3])
    h, w = rgb.shape[:2]
    scale_x = scale_y = 1.0
    if max(h, w) > analysis_size:
        scale = analysis_size / max(h, w)
        rgb = cv2.resize(rgb, (max(8, round(w * scale)), max(8, round(h * scale))), interpolation=cv2.INTER_AREA)
        scale_x, scale_y = w / rgb.shape[1], h / rgb.shape[0]
    rgb = rgb.astype(np.float32) / np.float32(255.0) if rgb.dtype == np.uint8 else rgb.astype(np.float32)
    rgb = cv2.GaussianBlur(np.ascontiguousarray(rgb), (0, 0), PRE_BLUR)
    window = _hann(*rgb.shape[:2])
    spectra = [_spectrum(_gradient_magnitude(np.ascontiguousarray(rgb[:, :, c])), window) for c in range(3)]
    shifts = np.zeros((2, 2))
    response = np.zeros(2)
    for row, c in enumerate((0, 2)):
        (dx, dy), peak = _correlate_spectra(spectra[1], spectra[c], rgb.shape[:2], CUTOFF)
        shifts[row] = (dx * scale_x, dy * scale_y)
        response[row] = peak
    return shifts, response


def misalignment(image: np.ndarray, analysis_size: int = ANALYSIS_SIZE) -> float:
    """Colour misalignment of a frame: the largest channel displacement, in pixels.

    Args:
        image: (H, W, 3) RGB, uint8 or float in [0, 1].

    Returns:
        max(|shift red→green|, |shift blue→green|) in pixels (near 0 for an aligned frame),
        over the channels whose correlation peak reaches ``MIN_RESPONSE``; NaN when neither
        does (a flat frame, or channels with unrelated content: not measurable).
    """
    shifts, response = channel_shifts(image, analysis_size)
    reliable = response >= MIN_RESPONSE
    if not reliable.any():
        return float("nan")
    return float(np.linalg.norm(shifts[reliable], axis=1).max())
