"""HSV analysis of point colours: conversion, histograms, backdrop ranges and the background mask.

Everything is in OpenCV's 8-bit HSV scale (H 0–179, S and V 0–255), the scale the source paper's
thresholds are written in (H ∈ [66, 101], S ∈ [24, 67], V ∈ [141, 206]). A hue range whose lower
bound exceeds its upper bound wraps around 180 (a red backdrop: H ∈ [170, 8]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerftwin.errors import InputError
from nerftwin.io.images import HSV_MAX, rgb_to_hsv

H_MAX, SV_MAX = HSV_MAX[0], HSV_MAX[1]
"""Largest hue and saturation/value in OpenCV's 8-bit HSV scale."""


@dataclass(frozen=True)
class HSVRange:
    """Inclusive HSV ranges of the backdrop colour, in OpenCV's 8-bit scale.

    Attributes:
        h: (lo, hi) hue in 0–179; lo > hi wraps around 180.
        s: (lo, hi) saturation in 0–255, lo <= hi.
        v: (lo, hi) value in 0–255, lo <= hi.
        auto: the ranges were found from the histograms (``auto_hsv_range``), not given.
    """

    h: tuple[int, int]
    s: tuple[int, int]
    v: tuple[int, int]
    auto: bool = False

    def __post_init__(self) -> None:
        for name, (lo, hi), top in (("H", self.h, H_MAX), ("S", self.s, SV_MAX), ("V", self.v, SV_MAX)):
            if not (0 <= lo <= top and 0 <= hi <= top):
                raise InputError(
                    f"{name} range [{lo}, {hi}] is outside 0–{top} (OpenCV 8-bit HSV scale: H 0–179, S and V 0–255)"
                )
        for name, (lo, hi) in (("S", self.s), ("V", self.v)):
            if lo > hi:
                raise InputError(f"{name} range [{lo}, {hi}] has its lower bound above its upper bound; swap them")

    @classmethod
    def from_bounds(cls, lower: tuple[int, int, int], upper: tuple[int, int, int]) -> "HSVRange":
        """Ranges from OpenCV-style lower and upper (H, S, V) triplets, as ``cv2.inRange`` takes them."""
        return cls(h=(int(lower[0]), int(upper[0])), s=(int(lower[1]), int(upper[1])), v=(int(lower[2]), int(upper[2])))

    def to_json(self) -> dict:
        """``{"h": [lo, hi], "s": [lo, hi], "v": [lo, hi], "auto": bool}`` (summary.json's ``hsv``)."""
        return {"h": list(self.h), "s": list(self.s), "v": list(self.v), "auto": self.auto}


def _as_uint8(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb)
    if rgb.ndim != 2 or rgb.shape[1] != 3:
        raise InputError(f"colours must have shape (N, 3), got {rgb.shape}")
    if rgb.dtype == np.uint8:
        return rgb
    if np.issubdtype(rgb.dtype, np.floating):
        return np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)
    return np.clip(rgb, 0, 255).astype(np.uint8)


def hsv_histograms(hsv: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel histograms with one bin per integer level.

    Args:
        hsv: (N, 3) uint8 from ``rgb_to_hsv``.

    Returns:
        ``h`` (180,), ``s`` (256,), ``v`` (256,) int64 counts.
    """
    return {
        "h": np.bincount(hsv[:, 0], minlength=H_MAX + 1)[: H_MAX + 1],
        "s": np.bincount(hsv[:, 1], minlength=SV_MAX + 1),
        "v": np.bincount(hsv[:, 2], minlength=SV_MAX + 1),
    }


def in_range(values: np.ndarray, lo: int, hi: int, circular: bool = False) -> np.ndarray:
    """(N,) bool ``lo <= values <= hi``; with ``circular`` and lo > hi, the range wraps around."""
    if circular and lo > hi:
        return (values >= lo) | (values <= hi)
    return (values >= lo) & (values <= hi)


def hsv_mask(hsv: np.ndarray, thresholds: HSVRange) -> np.ndarray:
    """(N,) bool: the HSV colour lies inside all three ranges (the hue range may wrap)."""
    return (
        in_range(hsv[:, 0], *thresholds.h, circular=True)
        & in_range(hsv[:, 1], *thresholds.s)
        & in_range(hsv[:, 2], *thresholds.v)
    )


HUE_NAMES = ((10, "red"), (22, "orange"), (35, "yellow"), (85, "green"), (130, "blue"), (165, "purple"), (180, "red"))
"""Upper hue bound (OpenCV scale, exclusive) of each named hue."""


def backdrop_kind(thresholds: HSVRange) -> str:
    """What the backdrop is, from its ranges: ``white``, ``grey`` or ``black`` when its hue says nothing
    (the hue range is the whole circle: low saturation or dark), else the name of its hue (``green``).
    """
    if (thresholds.h[1] - thresholds.h[0]) % (H_MAX + 1) >= H_MAX:
        value = (thresholds.v[0] + thresholds.v[1]) / 2.0
        return "white" if value >= 160 else "black" if value < 70 else "grey"
    centre = _circular_centre(thresholds.h)
    return next(name for top, name in HUE_NAMES if centre < top)


def shading_mask(hsv: np.ndarray, thresholds: HSVRange) -> np.ndarray:
    """(N,) bool: the backdrop's colour under other light — its hue and saturation, any value outside its range.

    Shading scales a colour's R, G and B alike, which leaves OpenCV's H and S (ratios of them) as
    they are and moves V: a shadow on a green floor is dark green, on a white sweep grey; the
    corner nearest a lamp is the same green, brighter. Only meaningful on the backdrop's surfaces:
    a dark or bright part of the backdrop's hue and saturation would match too. A backdrop whose
    ranges leave hue and saturation open (black velvet) has no colour to recognise in other light:
    nothing matches.
    """
    if (thresholds.h[1] - thresholds.h[0]) % (H_MAX + 1) >= H_MAX and thresholds.s == (0, SV_MAX):
        return np.zeros(len(hsv), dtype=bool)
    hue = in_range(hsv[:, 0], *thresholds.h, circular=True)
    saturation = in_range(hsv[:, 1], *thresholds.s)
    value = hsv[:, 2].astype(np.int64)
    # In shadow the same colour noise is a larger share of V: allow the chroma (S × V, i.e. max − min)
    # of the darkest colour in range, the most an unshaded backdrop point may have there.
    dim_chroma = hsv[:, 1].astype(np.int64) * value <= thresholds.s[1] * thresholds.v[0]
    darker = (value < thresholds.v[0]) & (saturation | (dim_chroma & (hsv[:, 1] >= thresholds.s[0])))
    return hue & (darker | ((value > thresholds.v[1]) & saturation))


def chromaticity(rgb: np.ndarray) -> np.ndarray:
    """(N, 2) red and green shares ``r / (r + g + b)``, ``g / (r + g + b)``: colour without brightness."""
    rgb = _as_uint8(rgb).astype(np.float64) + 1.0  # +1: black is grey, not undefined
    return rgb[:, :2] / rgb.sum(axis=1, keepdims=True)


BACKDROP_SPREAD_PERCENTILE = 99.0
"""The backdrop's own spread of chromaticity: this percentile of its points' distances to its median."""


def closer_to_backdrop(
    xyz: np.ndarray,
    rgb: np.ndarray,
    candidates: np.ndarray,
    backdrop: np.ndarray,
    neighbours: np.ndarray,
    radius: float,
    k: int = 8,
) -> np.ndarray:
    """Which candidate points look more like the backdrop than like the surface beside them.

    A point on the floor next to a part that the colour ranges did not call backdrop (a shadow
    whose noise pushed its saturation out of range, the floor's colour bleeding) is compared, in
    chromaticity (colour without brightness, which shading leaves alone), with the backdrop's
    median colour and with the median colour of its ``k`` nearest ``neighbours`` points (the part
    above it) within ``radius``; it is backdrop when it is the nearer of the two, and either within the
    backdrop's own spread of chromaticity (``BACKDROP_SPREAD_PERCENTILE``) or nearer the backdrop than
    those neighbours are. A candidate with no such neighbour is left alone.

    Args:
        xyz: (N, 3) positions.
        rgb: (N, 3) colours.
        candidates: (N,) bool, the points to judge (on a backdrop plane, not backdrop-coloured).
        backdrop: (N,) bool, backdrop-coloured points.
        neighbours: (N,) bool, the points that stand for the parts (off the planes, not backdrop).
        radius: how far a neighbour may be.
        k: neighbours whose median colour is taken.

    Returns:
        (N,) bool, True for the candidates that are backdrop.
    """
    from scipy.spatial import cKDTree

    out = np.zeros(len(xyz), dtype=bool)
    todo, near = np.flatnonzero(candidates), np.flatnonzero(neighbours)
    if len(todo) == 0 or len(near) == 0 or not backdrop.any():
        return out
    chroma = chromaticity(rgb)
    reference = np.median(chroma[backdrop], axis=0)
    _, index = cKDTree(xyz[near]).query(xyz[todo], k=min(k, len(near)), distance_upper_bound=radius)
    index = index.reshape(len(todo), -1)
    has = index[:, 0] < len(near)
    padded = np.vstack([chroma[near], np.full((1, 2), np.nan)])  # a missing neighbour's index is len(near)
    local = np.full((len(todo), 2), np.nan)
    local[has] = np.nanmedian(padded[index[has]], axis=1)
    own = chroma[todo]
    to_backdrop = np.linalg.norm(own - reference, axis=1)
    to_local = np.linalg.norm(own - local, axis=1)
    # Nearer the backdrop says something only where the point lies within the backdrop's own spread of
    # colour or the surface beside differs from the backdrop by more than the point does: beside a part
    # of the backdrop's colour there (a stripe), a point of the part's own colour is nearer neither.
    spread = np.percentile(np.linalg.norm(chroma[backdrop] - reference, axis=1), BACKDROP_SPREAD_PERCENTILE)
    apart = np.linalg.norm(local - reference, axis=1)
    like = (to_backdrop <= spread) | (to_backdrop < apart)
    out[todo[has & (to_backdrop < to_local) & like]] = True
    return out


def hsv_background_mask(rgb: np.ndarray, thresholds: HSVRange) -> np.ndarray:
    """Which points have the backdrop's colour.

    Args:
        rgb: (N, 3) uint8 point colours.
        thresholds: the backdrop's HSV ranges (OpenCV 8-bit scale).

    Returns:
        (N,) bool, True for backdrop-coloured points (to remove: ``xyz[~mask]``).
    """
    return hsv_mask(rgb_to_hsv(rgb), thresholds)


def _smooth(hist: np.ndarray, circular: bool) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(hist.astype(np.float64), sigma=1.0, mode="wrap" if circular else "nearest")


def peak_extent(
    hist: np.ndarray, circular: bool = False, tail: float = 0.002, valley: float = 0.1, start: int | None = None
) -> tuple[int, int]:
    """The bins of the histogram's dominant peak.

    From the highest bin of the (lightly smoothed) histogram, walk outwards on each side while the
    count stays above ``tail`` × the peak, and stop early at a valley: a bin below ``valley`` ×
    the peak after which the histogram rises again (another colour's peak).

    Args:
        hist: (B,) counts.
        circular: the bins wrap around (hue); the extent may then wrap (lo > hi).
        tail: where the peak ends, as a fraction of its height.
        valley: how deep a dip must be to separate two peaks, as a fraction of the peak height.
        start: walk from this bin instead of the highest one.

    Returns:
        (lo, hi) inclusive bin indices.
    """
    h = _smooth(hist, circular)
    n = len(h)
    top = int(np.argmax(h)) if start is None else int(start)
    peak = h[top]
    if peak <= 0:
        return top, top
    ends = []
    for step in (-1, 1):
        cur = top
        for _ in range(n - 1):
            nxt = cur + step
            if circular:
                nxt %= n
            elif not 0 <= nxt < n:
                break
            if nxt == top or h[nxt] < tail * peak:
                break
            if h[cur] < valley * peak and h[nxt] > h[cur]:
                break
            cur = nxt
        ends.append(cur)
    lo, hi = ends
    if circular and (hi - lo) % n < (top - lo) % n:  # the two walks met around the circle
        return 0, n - 1
    return lo, hi


def _widen(lo: int, hi: int, margin: int, top: int, circular: bool) -> tuple[int, int]:
    n = top + 1
    if circular:
        if (hi - lo) % n + 2 * margin + 1 >= n:
            return 0, top
        return (lo - margin) % n, (hi + margin) % n
    return max(0, lo - margin), min(top, hi + margin)


MIN_CHROMA = 20
"""A backdrop whose saturation mode lies below this (8 % of full) has no hue to speak of, whatever tint
its noise shares: a white or grey screen (the paper's pale green screen has S 24–67)."""

DARK_VALUE = 64
"""A hueless backdrop whose value mode lies below this is black: its saturation is left unconstrained."""


def hue_is_concentrated(hue: np.ndarray, width: int = 15, share: float = 0.6) -> bool:
    """True when ``share`` of the hues lie within ± ``width`` of their circular mode.

    Hue is meaningless for greys (white, grey or black screens): there it is spread by noise.
    """
    if len(hue) == 0:
        return False
    hist = np.bincount(hue, minlength=H_MAX + 1)[: H_MAX + 1].astype(np.float64)
    window = np.convolve(np.concatenate([hist[-width:], hist, hist[:width]]), np.ones(2 * width + 1), mode="valid")
    return bool(window.max() >= share * len(hue))


def auto_hsv_range(
    rgb: np.ndarray,
    tail: float = 0.002,
    valley: float = 0.1,
    margin: tuple[int, int, int] = (2, 8, 8),
    iterations: int = 3,
) -> HSVRange:
    """Find the backdrop's HSV ranges from the histograms (the paper's Fig. 7, without hand-tuning).

    The backdrop is the cloud's dominant colour. Its mode is the densest cell of a coarse H×S×V
    histogram; then, a few times over, each channel's range is the extent (``peak_extent``) of the
    peak in the histogram of the points inside the other two channels' ranges, widened by
    ``margin``. When the backdrop's hues are not concentrated, or its saturation mode is below
    ``MIN_CHROMA`` (a white, grey or black screen), the
    hue range is the whole circle and only S and V are used; on a black one (value mode below
    ``DARK_VALUE``) saturation is noise too, and only V is used.

    Args:
        rgb: (N, 3) uint8 point colours.
        tail: where a peak ends, as a fraction of its height.
        valley: dip depth that separates two peaks, as a fraction of the peak height.
        margin: (H, S, V) levels added on each side of each range.
        iterations: refinement rounds.

    Returns:
        The ranges, with ``auto=True``.

    Raises:
        InputError: no colours.
    """
    hsv = rgb_to_hsv(rgb)
    if len(hsv) == 0:
        raise InputError("cannot find HSV ranges of an empty cloud")
    h, s, v = (hsv[:, i].astype(np.int64) for i in range(3))
    coarse, _ = np.histogramdd(
        np.stack([h // 10, s // 16, v // 16], axis=1), bins=(18, 16, 16), range=((0, 18), (0, 16), (0, 16))
    )
    from scipy.ndimage import uniform_filter

    coarse = uniform_filter(coarse, size=3, mode=("wrap", "nearest", "nearest"))
    hb, sb, vb = np.unravel_index(int(np.argmax(coarse)), coarse.shape)
    s_rng = (max(0, 16 * (sb - 1)), min(SV_MAX, 16 * (sb + 2) - 1))
    v_rng = (max(0, 16 * (vb - 1)), min(SV_MAX, 16 * (vb + 2) - 1))
    near_mode = in_range(s, *s_rng) & in_range(v, *v_rng)
    chromatic = _centre(s_rng) >= MIN_CHROMA and hue_is_concentrated(hsv[near_mode, 0])
    h_rng = ((10 * hb - 10) % 180, (10 * hb + 19) % 180) if chromatic else (0, H_MAX)
    dark = not chromatic and _centre(v_rng) < DARK_VALUE
    if dark:  # black velvet: saturation is noise over a near-zero value, only V says backdrop
        s_rng = (0, SV_MAX)
    for _ in range(iterations):
        if chromatic:
            sel = in_range(s, *s_rng) & in_range(v, *v_rng)
            centre = _circular_centre(h_rng)
            hist = np.bincount(h[sel], minlength=180)[:180]
            start = centre if hist[centre] > 0 else None
            if start is not None:
                start = _local_max(hist, start, circular=True)
            h_rng = _widen(*peak_extent(hist, True, tail, valley, start=start), margin[0], H_MAX, True)
        in_h = in_range(h, *h_rng, circular=True)
        if not dark:
            hist = np.bincount(s[in_h & in_range(v, *v_rng)], minlength=256)
            s_rng = _widen(
                *peak_extent(hist, False, tail, valley, start=_local_max(hist, _centre(s_rng))),
                margin[1],
                SV_MAX,
                False,
            )
        hist = np.bincount(v[in_h & in_range(s, *s_rng)], minlength=256)
        v_rng = _widen(
            *peak_extent(hist, False, tail, valley, start=_local_max(hist, _centre(v_rng))), margin[2], SV_MAX, False
        )
    return HSVRange(
        h=tuple(int(x) for x in h_rng), s=tuple(int(x) for x in s_rng), v=tuple(int(x) for x in v_rng), auto=True
    )  # type: ignore[arg-type]


def _centre(rng: tuple[int, int]) -> int:
    return (rng[0] + rng[1]) // 2


def _circular_centre(rng: tuple[int, int]) -> int:
    lo, hi = rng
    return (lo + ((hi - lo) % 180) // 2) % 180


def _local_max(hist: np.ndarray, start: int, circular: bool = False) -> int:
    """Climb the smoothed histogram from ``start`` to the top of the peak it sits on."""
    h = _smooth(hist, circular)
    n = len(h)
    cur = int(start)
    while True:
        left, right = cur - 1, cur + 1
        if circular:
            left, right = left % n, right % n
        best = cur
        for nb in (left, right):
            if 0 <= nb < n and h[nb] > h[best]:
                best = nb
        if best == cur:
            return cur
        cur = best
