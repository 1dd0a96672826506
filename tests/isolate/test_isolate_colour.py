"""HSV conversion, ranges, masks and the automatic backdrop ranges (nerftwin.isolate.colour)."""

import colorsys

import numpy as np
import pytest

from nerftwin.errors import InputError
from nerftwin.io.images import parse_hsv
from nerftwin.isolate.colour import (
    HSVRange,
    auto_hsv_range,
    closer_to_backdrop,
    hsv_background_mask,
    hsv_histograms,
    hsv_mask,
    hue_is_concentrated,
    peak_extent,
    rgb_to_hsv,
)
from nerftwin.synthetic.clouds import KIND_BACKDROP, tabletop_cloud

PAPER = HSVRange(h=(66, 101), s=(24, 67), v=(141, 206))


def test_rgb_to_hsv_hand_values():
    rgb = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [128, 128, 128], [0, 0, 0], [255, 255, 0]], dtype=np.uint8)
    # OpenCV 8-bit: H = degrees / 2, S = 255 (max - min) / max, V = max
    expected = np.array([[0, 255, 255], [60, 255, 255], [120, 255, 255], [0, 0, 128], [0, 0, 0], [30, 255, 255]])
    np.testing.assert_array_equal(rgb_to_hsv(rgb), expected)


def test_rgb_to_hsv_agrees_with_colorsys():
    rgb = np.random.default_rng(0).integers(0, 256, size=(3000, 3)).astype(np.uint8)
    ours = rgb_to_hsv(rgb).astype(int)
    ref = np.array([colorsys.rgb_to_hsv(*(c / 255.0)) for c in rgb])
    h_ref = ref[:, 0] * 180.0
    dh = np.abs(ours[:, 0] - h_ref)
    assert np.all(np.minimum(dh, 180 - dh) <= 1.0)
    assert np.all(np.abs(ours[:, 1] - ref[:, 1] * 255) <= 1.0)
    assert np.all(np.abs(ours[:, 2] - ref[:, 2] * 255) <= 0.5)


def test_rgb_to_hsv_takes_float_colours_and_empty():
    np.testing.assert_array_equal(rgb_to_hsv(np.array([[0.0, 1.0, 0.0]])), [[60, 255, 255]])
    assert rgb_to_hsv(np.zeros((0, 3), dtype=np.uint8)).shape == (0, 3)


def test_paper_thresholds_are_accepted_exactly_as_written():
    lower, upper = parse_hsv("66,24,141"), parse_hsv(" 101, 67, 206 ")
    assert HSVRange.from_bounds(lower, upper) == PAPER
    assert PAPER.to_json() == {"h": [66, 101], "s": [24, 67], "v": [141, 206], "auto": False}


def test_mask_bounds_are_inclusive():
    hsv = np.array(
        [
            [66, 24, 141],
            [101, 67, 206],
            [65, 40, 180],
            [102, 40, 180],
            [80, 23, 180],
            [80, 68, 180],
            [80, 40, 140],
            [80, 40, 207],
        ],
        dtype=np.uint8,
    )
    np.testing.assert_array_equal(hsv_mask(hsv, PAPER), [True, True, False, False, False, False, False, False])


def test_background_mask_on_rgb():
    # a pale green inside the paper's ranges and a red outside, made from HSV by OpenCV itself
    import cv2

    hsv = np.array([[[83, 45, 170]], [[0, 200, 200]]], dtype=np.uint8)
    rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB).reshape(-1, 3)
    np.testing.assert_array_equal(hsv_background_mask(rgb, PAPER), [True, False])


def test_hue_range_wraps_around():
    red = HSVRange(h=(170, 8), s=(100, 255), v=(50, 255))
    hsv = np.array(
        [[175, 200, 200], [3, 200, 200], [0, 200, 200], [179, 200, 200], [90, 200, 200], [9, 200, 200]], dtype=np.uint8
    )
    np.testing.assert_array_equal(hsv_mask(hsv, red), [True, True, True, True, False, False])


@pytest.mark.parametrize("text", ["180,0,0", "0,256,0", "0,0,300", "-1,0,0", "1,2", "1,2,3,4", "a,b,c", ""])
def test_bad_triplets_are_clear_errors(text):
    with pytest.raises(InputError, match="H,S,V|outside"):
        parse_hsv(text)


def test_bad_ranges_are_clear_errors():
    with pytest.raises(InputError, match="outside 0–179"):
        HSVRange(h=(0, 180), s=(0, 10), v=(0, 10))
    with pytest.raises(InputError, match="outside 0–255"):
        HSVRange(h=(0, 10), s=(0, 256), v=(0, 10))
    with pytest.raises(InputError, match="swap"):
        HSVRange(h=(0, 10), s=(60, 20), v=(0, 10))


def test_histograms_count_every_point():
    hsv = rgb_to_hsv(np.random.default_rng(1).integers(0, 256, size=(500, 3)).astype(np.uint8))
    hists = hsv_histograms(hsv)
    assert hists["h"].shape == (180,) and hists["s"].shape == (256,) and hists["v"].shape == (256,)
    assert all(h.sum() == 500 for h in hists.values())
    assert hists["v"][hsv[0, 2]] == (hsv[:, 2] == hsv[0, 2]).sum()


def test_peak_extent_covers_the_peak_and_stops_at_a_valley():
    hist = np.zeros(100)
    hist[20:31] = [5, 20, 60, 120, 200, 250, 200, 120, 60, 20, 5]  # the dominant peak, bins 20–30
    hist[31:34] = [2, 1, 2]  # a valley …
    hist[34:45] = 90  # … then another colour's peak, which must not be included
    lo, hi = peak_extent(hist, tail=0.002, valley=0.1)
    assert 17 <= lo <= 20 and 30 <= hi <= 33
    # with no valley, the walk ends where the counts fall under tail × peak
    hist[31:] = 0
    # Gaussian (σ = 1) smoothing: bin 25 → 210.0, bin 21 → 31.1, bin 20 → 10.6, bin 19 → 2.6
    assert peak_extent(hist, tail=0.1) == (21, 29)  # 10.6 < 0.1 × 210 ≤ 31.1
    assert peak_extent(hist, tail=0.05) == (20, 30)  # 2.6 < 0.05 × 210 ≤ 10.6


def test_peak_extent_wraps_on_a_circle():
    hist = np.zeros(180)
    hist[[176, 177, 178, 179, 0, 1, 2, 3]] = [10, 50, 100, 150, 150, 100, 50, 10]
    lo, hi = peak_extent(hist, circular=True, tail=0.01)
    assert lo > 170 and hi < 10


def test_hue_concentration():
    rng = np.random.default_rng(2)
    assert hue_is_concentrated(np.clip(rng.normal(73, 3, 1000), 0, 179).astype(np.uint8))
    assert not hue_is_concentrated(rng.integers(0, 180, 1000).astype(np.uint8))
    assert hue_is_concentrated(np.concatenate([rng.integers(175, 180, 500), rng.integers(0, 5, 500)]).astype(np.uint8))


@pytest.fixture(scope="module")
def green():
    return tabletop_cloud(n_points=60_000, seed=0)


def test_auto_finds_the_green_screen(green):
    thresholds = auto_hsv_range(green.cloud.rgb)
    assert thresholds.auto
    lo, hi = thresholds.h
    assert lo <= 73 <= hi and hi - lo < 40  # the backdrop green is at H ≈ 73
    mask = hsv_background_mask(green.cloud.rgb, thresholds)
    assert mask[green.kind == KIND_BACKDROP].mean() > 0.999
    for label in green.object_labels:
        sel = green.label == label
        share = mask[sel].mean()
        if green.name(label) == "blue_cylinder":
            assert 0.03 < share < 0.2  # its backdrop-green stripe, and only that
        else:
            assert share < 0.005, green.name(label)


@pytest.mark.parametrize(
    "colour, check",
    [
        ((0.15, 0.30, 0.80), lambda r: r.h[0] <= 112 <= r.h[1]),  # blue screen
        ((0.80, 0.12, 0.15), lambda r: r.h[0] > r.h[1]),  # red screen: the hue range wraps
        ((0.80, 0.80, 0.80), lambda r: r.h == (0, 179) and r.s[0] == 0),  # grey screen: no hue
        ((0.55, 0.75, 0.60), lambda r: r.s[0] < 40),  # pale green like the paper's (S ∈ [24, 67])
    ],
)
def test_auto_works_on_other_screens(colour, check):
    cloud = tabletop_cloud(n_points=40_000, seed=1, backdrop_colour=colour)
    thresholds = auto_hsv_range(cloud.cloud.rgb)
    assert check(thresholds), thresholds
    mask = hsv_background_mask(cloud.cloud.rgb, thresholds)
    assert mask[cloud.kind == KIND_BACKDROP].mean() > 0.995
    sphere = cloud.label == next(k for k in cloud.object_labels if cloud.name(k) == "yellow_sphere")
    assert mask[sphere].mean() < 0.01


def test_auto_rejects_an_empty_cloud():
    with pytest.raises(InputError, match="empty"):
        auto_hsv_range(np.zeros((0, 3), dtype=np.uint8))


def test_closer_to_backdrop_by_hand():
    """A floor point beside a part is backdrop when its colour is nearer the backdrop's than the part's there,
    and only then: beside a part painted in the backdrop's colour, a point of the part's own colour is not."""
    rng = np.random.default_rng(0)
    # 200 white backdrop points with colour noise (chromaticity spread: 0.024 at the 99th percentile), far away
    backdrop_rgb = np.clip(rng.normal(235, 6, size=(200, 3)), 0, 255)
    backdrop_xyz = np.c_[1.0 + rng.uniform(0, 0.5, 200), rng.uniform(0, 0.5, 200), np.zeros(200)]
    # two parts of 8 points each: red at x = 0, and a white stripe (the backdrop's colour) at x = 0.3
    red_xyz = np.c_[np.zeros(8), np.linspace(0, 0.01, 8), np.full(8, 0.02)]
    stripe_xyz = red_xyz + [0.3, 0.0, 0.0]
    red_rgb, stripe_rgb = np.tile([200, 30, 30], (8, 1)), np.tile([230, 236, 232], (8, 1))  # stripe: 0.006 off white
    probes_xyz = np.array(
        [
            [0.0, 0.005, 0.0],  # a grey shadow beside the red part: the backdrop's colour darker
            [0.0, 0.006, 0.0],  # a pink floor point beside the red part: nearer red than white
            [0.3, 0.005, 0.0],  # magenta beside the stripe: 0.240 from white, 0.246 from the stripe; neither's
            [0.3, 0.006, 0.0],  # a shadow beside the stripe, 0.012 from white (within its spread), 0.018 from it
            [0.6, 0.005, 0.0],  # a shadow with no part within the radius: left alone
        ]
    )
    probes_rgb = np.array([[120, 120, 121], [210, 50, 50], [110, 30, 100], [122, 116, 118], [100, 100, 100]])
    xyz = np.concatenate([backdrop_xyz, red_xyz, stripe_xyz, probes_xyz])
    rgb = np.concatenate([backdrop_rgb, red_rgb, stripe_rgb, probes_rgb]).astype(np.uint8)
    n = len(xyz)
    backdrop = np.zeros(n, bool)
    backdrop[:200] = True
    parts = np.zeros(n, bool)
    parts[200:216] = True  # the stripe's points stand for its part too: the colour ranges missed them
    candidates = np.zeros(n, bool)
    candidates[216:] = True
    out = closer_to_backdrop(xyz, rgb, candidates, backdrop, parts, radius=0.05)
    assert out[216:].tolist() == [True, False, False, True, False]
    assert not out[:216].any()  # only candidates are judged
