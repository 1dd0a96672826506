"""Frame quality measures: sharpness (variance of the Laplacian), clipped fraction (a backdrop left out),
colour misalignment."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from capture_testdata import object_on_backdrop

from nerftwin.capture.quality import (
    MIN_RESPONSE,
    MIN_SUBJECT_FRACTION,
    backdrop_mask,
    channel_shifts,
    clipped_fractions,
    misalignment,
    sharpness,
    sharpness_reference,
    subject_clipped_fractions,
    to_gray,
    weighted_phase_correlation,
)
from nerftwin.errors import InputError
from nerftwin.synthetic.degrade import gaussian_blur, shift_channels


def _texture(h: int = 96, w: int = 128, seed: int = 0) -> np.ndarray:
    """A smooth colourful texture whose channels share their structure (as real images do)."""
    rng = np.random.default_rng(seed)
    coarse = cv2.resize(rng.random((h // 8, w // 8)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    grey = 0.75 * coarse + 0.25 * rng.random((h, w)).astype(np.float32)
    tint = cv2.resize(rng.uniform(0.5, 1.0, (3, 4, 3)).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    return (np.clip(grey[:, :, None] * tint, 0, 1) * 255).astype(np.uint8)


def test_sharpness_single_bright_pixel_by_hand():
    # 5×5 zeros with one 10 in the middle: the 4-neighbour Laplacian is -40 there and +10 at its
    # four neighbours, 0 elsewhere. mean = (-40 + 40) / 25 = 0; variance = (1600 + 4·100) / 25 = 80.
    image = np.zeros((5, 5), np.uint8)
    image[2, 2] = 10
    assert sharpness(image) == pytest.approx(80.0)
    assert sharpness_reference(image) == pytest.approx(80.0)


def test_sharpness_flat_is_zero_and_blur_lowers_it():
    assert sharpness(np.full((20, 30, 3), 128, np.uint8)) == 0.0
    image = _texture()
    assert sharpness(gaussian_blur(image, 2.0)) < 0.2 * sharpness(image)


@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_sharpness_matches_reference(dtype):
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (37, 53, 3)).astype(np.uint8)
    if dtype is np.float32:
        image = image.astype(np.float32) / 255.0
    assert sharpness(image) == pytest.approx(sharpness_reference(image), rel=1e-5)


def test_float_and_uint8_images_measure_on_the_same_scale():
    image = _texture()
    assert sharpness(image.astype(np.float32) / 255.0) == pytest.approx(sharpness(image), rel=0.02)


def test_gray_errors():
    with pytest.raises(InputError):
        to_gray(np.zeros((4, 4, 2)))
    with pytest.raises(InputError):
        sharpness(np.zeros((2, 10)))


def test_clipped_fractions_by_hand():
    image = np.full((10, 10, 3), 128, np.uint8)
    image[:2] = 255  # 20 over-exposed pixels
    image[2:5] = 0  # 30 under-exposed pixels
    image[5, :] = 5  # 10 more at exactly the low level
    under, over = clipped_fractions(image, low=5, high=250)
    assert (under, over) == (pytest.approx(0.4), pytest.approx(0.2))
    with pytest.raises(InputError):
        clipped_fractions(image, low=200, high=100)


def test_backdrop_mask_by_hand():
    image = np.full((9, 9), 128, np.uint8)
    image[:, 0] = 0  # a black strip on the left border: backdrop
    image[4, 4] = 0  # a black pixel enclosed by the subject: not backdrop
    image[8, 3:] = 255  # a white strip on the bottom border: backdrop
    image[2, 6] = 255  # an enclosed highlight: not backdrop
    expected = np.zeros((9, 9), bool)
    expected[:, 0] = True
    expected[8, 3:] = True
    np.testing.assert_array_equal(backdrop_mask(image), expected)
    valid = np.ones((9, 9), bool)
    valid[:, :2] = False
    expected[:, 0] = False  # invalid pixels are never backdrop
    np.testing.assert_array_equal(backdrop_mask(image, valid=valid), expected)
    # 81 pixels, 15 backdrop; of the other 66, one under- and one over-exposed
    under, over, left_out = subject_clipped_fractions(image)
    assert (under, over, left_out) == (pytest.approx(1 / 66), pytest.approx(1 / 66), pytest.approx(15 / 81))


def test_backdrop_mask_bridges_noise_specks():
    rng = np.random.default_rng(0)
    image = np.full((40, 40), 128, np.uint8)
    image[:, :20] = rng.integers(0, 4, (40, 20))  # a noisy black backdrop
    specks = rng.random((40, 20)) < 0.03
    image[:, :20][specks] = 12  # single pixels above the clip level
    mask = backdrop_mask(image)
    assert mask[:, :20].mean() > 0.99 and not mask[:, 20:].any()


@pytest.mark.parametrize("backdrop", [0, 255])
def test_a_flat_backdrop_is_not_the_subject(backdrop):
    image, inside = object_on_backdrop(backdrop)
    under, over = clipped_fractions(image)
    assert (under if backdrop == 0 else over) > 0.6  # the whole frame is mostly clipped
    under, over, left_out = subject_clipped_fractions(image)
    assert under + over < 0.02  # the object itself is well exposed
    assert left_out == pytest.approx(1.0 - inside.mean(), abs=0.01)
    as_float = subject_clipped_fractions(image.astype(np.float32) / 255.0)  # float images measure on the same scale
    assert as_float == pytest.approx((under, over, left_out))


@pytest.mark.parametrize("backdrop", [0, 255])
def test_a_crushed_or_blown_subject_is_still_clipped(backdrop):
    crushed, _ = object_on_backdrop(backdrop, gain=0.02)  # every object pixel ≤ 5
    under, over, _ = subject_clipped_fractions(crushed)
    assert under > 0.99
    blown, _ = object_on_backdrop(backdrop, gain=10.0)  # every object pixel ≥ 250
    under, over, _ = subject_clipped_fractions(blown)
    assert over > 0.99
    # on its own backdrop the crushed (blown) frame is one flat field: nothing is left out
    flat = crushed if backdrop == 0 else blown
    assert subject_clipped_fractions(flat)[2] == 0.0


def test_clipping_inside_the_subject_counts():
    image, inside = object_on_backdrop(0)
    yy, xx = np.mgrid[: image.shape[0], : image.shape[1]]
    cx, cy = xx[inside].mean(), yy[inside].mean()
    hole = (xx - cx) ** 2 + (yy - cy) ** 2 <= 28**2  # a black hole inside the object, 61 % of it
    image[hole] = 0
    under, _, _ = subject_clipped_fractions(image)
    assert under == pytest.approx(hole.sum() / inside.sum(), abs=0.02) and under > 0.5


def test_too_small_a_subject_judges_the_whole_frame():
    image = np.zeros((100, 100, 3), np.uint8)
    image[45:55, 45:55] = 128  # 1 % of the frame: less than MIN_SUBJECT_FRACTION
    assert MIN_SUBJECT_FRACTION > 0.01
    under, over, left_out = subject_clipped_fractions(image)
    assert (under, over, left_out) == (pytest.approx(0.99), 0.0, 0.0)


def test_subject_clipped_fractions_errors():
    image = np.zeros((8, 8), np.uint8)
    with pytest.raises(InputError, match="clip levels"):
        subject_clipped_fractions(image, low=200, high=100)
    with pytest.raises(InputError, match="does not match"):
        backdrop_mask(image, valid=np.ones((4, 4), bool))
    with pytest.raises(InputError, match="no valid pixel"):
        subject_clipped_fractions(image, valid=np.zeros((8, 8), bool))


@pytest.mark.parametrize("shift", [(5, -3), (-7, 2), (0, 4)])
def test_weighted_phase_correlation_integer_shift(shift):
    a = _texture(80, 96)[:, :, 1].astype(np.float32)
    b = np.roll(a, (shift[1], shift[0]), axis=(0, 1))
    (dx, dy), peak = weighted_phase_correlation(a, b)
    assert (dx, dy) == (pytest.approx(shift[0], abs=0.25), pytest.approx(shift[1], abs=0.25))
    # without the weighting it is plain phase correlation: the same peak as OpenCV's (whose
    # 5×5 centroid refinement is coarser than the parabola, hence the tolerance)
    (dx0, dy0), _ = weighted_phase_correlation(a, b, cutoff=None)
    (cx, cy), _ = cv2.phaseCorrelate(a, b, cv2.createHanningWindow((96, 80), cv2.CV_32F))
    assert (dx0, dy0) == (pytest.approx(shift[0], abs=0.1), pytest.approx(shift[1], abs=0.1))
    assert (dx0, dy0) == (pytest.approx(cx, abs=0.6), pytest.approx(cy, abs=0.6))
    assert peak > 0.3


def test_weighted_phase_correlation_identical_peak_is_one():
    a = _texture(64, 64)[:, :, 0].astype(np.float32)
    (dx, dy), peak = weighted_phase_correlation(a, a)
    assert abs(dx) < 1e-6 and abs(dy) < 1e-6
    assert peak == pytest.approx(1.0, abs=1e-3)
    with pytest.raises(InputError):
        weighted_phase_correlation(a, a[:10])


def test_channel_shifts_recover_known_subpixel_shifts():
    image = _texture(120, 160)
    shifted = shift_channels(image, [(3.5, -1.0), (0, 0), (-2.0, 2.5)])
    shifts, response = channel_shifts(shifted)
    np.testing.assert_allclose(shifts, [(3.5, -1.0), (-2.0, 2.5)], atol=0.35)
    assert (response > MIN_RESPONSE).all()
    assert misalignment(shifted) == pytest.approx(np.hypot(3.5, 1.0), abs=0.35)
    assert misalignment(image) < 0.2


def test_channel_shifts_scale_back_from_the_analysis_size():
    image = cv2.resize(_texture(120, 160), (640, 480), interpolation=cv2.INTER_CUBIC)
    shifted = shift_channels(image, [(8.0, 0.0), (0, 0), (0, 0)])
    shifts, _ = channel_shifts(shifted, analysis_size=320)  # measured at half size
    assert shifts[0] == pytest.approx([8.0, 0.0], abs=0.6)


def test_misalignment_of_unrelated_channels_is_not_measurable():
    rng = np.random.default_rng(0)
    noise = (rng.random((96, 128, 3)) * 255).astype(np.uint8)  # three independent channels
    assert np.isnan(misalignment(noise))


def test_misalignment_errors():
    with pytest.raises(InputError):
        misalignment(np.zeros((32, 32)))
    with pytest.raises(InputError):
        misalignment(np.zeros((4, 4, 3)))
