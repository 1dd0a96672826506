"""nerftwin.synthetic.degrade: known blur, channel shifts and over-exposure."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from nerftwin.errors import InputError
from nerftwin.synthetic.degrade import degrade_frames, gaussian_blur, overexpose, shift_channels


def test_gaussian_blur_matches_scipy_in_the_interior():
    rng = np.random.default_rng(0)
    image = rng.random((60, 70)).astype(np.float64)
    ours = gaussian_blur(image, 2.0)
    reference = gaussian_filter(image, 2.0, truncate=4.0, mode="mirror")
    np.testing.assert_allclose(ours[10:-10, 10:-10], reference[10:-10, 10:-10], atol=2e-3)
    with pytest.raises(InputError):
        gaussian_blur(image, 0.0)


def test_shift_channels_integer_shift_is_a_translation():
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (40, 50, 3)).astype(np.uint8)
    out = shift_channels(image, [(3, -2), (0, 0), (0, 0)])
    # output(x, y) = input(x - dx, y - dy): red moved 3 right and 2 up
    np.testing.assert_array_equal(out[5:-5, 5:-5, 0], image[7:-3, 2:-8, 0])
    np.testing.assert_array_equal(out[:, :, 1:], image[:, :, 1:])
    with pytest.raises(InputError):
        shift_channels(image, [(1, 2)])


def test_overexpose_by_hand():
    image = np.array([[[100, 200, 10]]], np.uint8)
    np.testing.assert_array_equal(overexpose(image, 2.0), [[[200, 255, 20]]])
    np.testing.assert_allclose(overexpose(np.array([[[0.3, 0.6, 0.1]]]), 2.0), [[[0.6, 1.0, 0.2]]])


def test_degrade_frames_touches_only_the_named_frames():
    frames = [np.full((16, 16, 3), 100 + i, np.uint8) for i in range(4)]
    frames[1][4:8, 4:8] = 255
    out = degrade_frames(frames, blur={1: 1.5}, gain={3: 3.0})
    assert out[0] is frames[0] and out[2] is frames[2]
    assert not np.array_equal(out[1], frames[1])
    assert out[3].min() == 255
    with pytest.raises(InputError, match="only 4 frames"):
        degrade_frames(frames, shift={9: np.zeros((3, 2))})
