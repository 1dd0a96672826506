"""Loading the real public captures in ../shared/data (skipped when absent)."""

import numpy as np

from conftest import shared_capture
from nerftwin.scene.dataset import load_dataset


def test_lego_blender_format():
    data = load_dataset(shared_capture("lego_100"))
    assert data.format == "blender"
    assert {k: len(v) for k, v in data.splits.items()} == {"train": 100, "val": 100, "test": 200}
    np.testing.assert_allclose(data.cameras.fx[0], 0.5 * 100 / np.tan(0.5 * 0.6911112070083618))
    white = data.image(int(data.split("test")[0]))
    black = load_dataset(shared_capture("lego_100"), background="black").image(int(data.split("test")[0]))
    assert white.shape == (100, 100, 3)
    corner_white, corner_black = white[0, 0], black[0, 0]  # empty corner: pure background
    np.testing.assert_allclose(corner_white, 1.0, atol=1e-6)
    np.testing.assert_allclose(corner_black, 0.0, atol=1e-6)


def test_fox_instant_ngp_with_distortion():
    data = load_dataset(shared_capture("fox"), missing_images="drop")
    assert data.cameras.camera_model == "OPENCV"
    assert len(data) == 50 and len(data.metadata["dropped_missing"]) == 17
    np.testing.assert_allclose(
        data.cameras.distortion[0, [0, 1, 4, 5]], [0.0578421, -0.0805099, -0.000980296, 0.00015575]
    )
    assert data.image(0).shape == (1920, 1080, 3)
    np.testing.assert_allclose(data.scene_box, [[-2 / 0.33] * 3, [2 / 0.33] * 3])


def test_fern_llff():
    data = load_dataset(shared_capture("fern"))
    assert data.format == "llff" and len(data) == 20
    assert (data.cameras.width == 504).all() and (data.cameras.height == 378).all()
    raw = np.load(shared_capture("fern") / "poses_bounds.npy")
    np.testing.assert_allclose(data.cameras.fx, raw[:, 14] * 504 / raw[0, 9])  # focal scaled by 504 / 4032
    assert data.near_far.shape == (20, 2) and (data.near_far[:, 0] < data.near_far[:, 1]).all()
    assert data.image(0).shape == (378, 504, 3)
