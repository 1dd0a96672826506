"""HSV image masks: OpenCV-scale thresholds, inversion, dilation, background fill, auto range, the masks stage."""

from __future__ import annotations

import colorsys
import json

import numpy as np
import pytest
from capture_testdata import render_tabletop_with_masks

from nerftwin.capture.hsv_masks import (
    MasksConfig,
    auto_hsv_range,
    dilate_mask,
    fill_background,
    hsv_in_range,
    image_mask,
    rgb_to_hsv,
    sample_pixels,
)
from nerftwin.capture.mask_folder import write_masks
from nerftwin.errors import InputError
from nerftwin.io.images import parse_hsv, read_image, read_mask, write_image
from nerftwin.synthetic.scenes import BACKDROP_GREEN


def test_rgb_to_hsv_opencv_scale_by_hand():
    pixels = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [128, 128, 128], [255, 255, 0]], np.uint8)
    np.testing.assert_array_equal(
        rgb_to_hsv(pixels), [[0, 255, 255], [60, 255, 255], [120, 255, 255], [0, 0, 128], [30, 255, 255]]
    )


def test_rgb_to_hsv_agrees_with_colorsys():
    rng = np.random.default_rng(0)
    pixels = rng.integers(0, 256, (500, 3)).astype(np.uint8)
    ours = rgb_to_hsv(pixels).astype(int)
    for p, (h, s, v) in zip(pixels, ours):
        rh, rs, rv = colorsys.rgb_to_hsv(*(p / 255.0))
        assert min(abs(h - rh * 180), 180 - abs(h - rh * 180)) <= 1.0 or rs < 0.02
        assert abs(s - rs * 255) <= 1.0 and abs(v - rv * 255) <= 0.5


def test_hsv_in_range_inclusive_and_wrapping():
    hsv = np.array(
        [[0, 100, 100], [5, 100, 100], [90, 100, 100], [175, 100, 100], [179, 100, 100], [5, 10, 100]], np.uint8
    )
    np.testing.assert_array_equal(
        hsv_in_range(hsv, (5, 50, 50), (90, 255, 255)), [False, True, True, False, False, False]
    )
    np.testing.assert_array_equal(
        hsv_in_range(hsv, (175, 50, 50), (5, 255, 255)), [True, True, False, True, True, False]
    )


def test_dilate_by_hand():
    mask = np.zeros((7, 7), bool)
    mask[3, 3] = True
    assert dilate_mask(mask, 0).sum() == 1
    grown = dilate_mask(mask, 1)
    assert grown.sum() == 9 and grown[2:5, 2:5].all()
    assert dilate_mask(mask, 2).sum() == 25
    corner = np.zeros((5, 5), bool)
    corner[0, 0] = True
    assert dilate_mask(corner, 1).sum() == 4  # the border is not kept
    with pytest.raises(InputError):
        dilate_mask(mask, -1)


def test_image_mask_invert_and_fill():
    image = np.zeros((4, 4, 3), np.uint8)
    image[:] = (60, 170, 110)  # backdrop green
    image[1, 1] = (200, 30, 30)  # a red target pixel
    lower, upper = (60, 100, 100), (90, 255, 255)
    mask = image_mask(image, lower, upper, invert=True)
    assert mask.sum() == 1 and mask[1, 1]
    assert image_mask(image, lower, upper, invert=False).sum() == 15
    black = fill_background(image, mask, "black")
    assert black[0, 0].tolist() == [0, 0, 0] and black[1, 1].tolist() == [200, 30, 30]
    assert fill_background(image, mask, "white")[0, 0].tolist() == [255, 255, 255]
    assert fill_background(image.astype(np.float32) / 255, mask, "white")[0, 0].tolist() == [1.0, 1.0, 1.0]
    assert fill_background(image, mask, "keep") is image
    with pytest.raises(InputError):
        fill_background(image, mask, "grey")


def test_parse_hsv():
    assert parse_hsv("66,24,141") == (66, 24, 141)
    assert parse_hsv(" auto ") is None
    for bad in ("66,24", "a,b,c", "180,0,0", "0,256,0"):
        with pytest.raises(InputError):
            parse_hsv(bad)


def test_config_errors():
    with pytest.raises(InputError, match="both"):
        MasksConfig(hsv_lower=(1, 2, 3)).validate()
    with pytest.raises(InputError, match="only the hue range may wrap"):
        MasksConfig(hsv_lower=(10, 200, 0), hsv_upper=(20, 100, 255)).validate()
    with pytest.raises(InputError):
        MasksConfig(background="grey").validate()


@pytest.fixture(scope="module")
def tabletop():
    return render_tabletop_with_masks(views=6, size=96)


def test_auto_range_finds_the_green_screen(tabletop):
    images, foreground, backdrop = tabletop
    lower, upper, details = auto_hsv_range(sample_pixels([rgb_to_hsv(im) for im in images], 10**6))
    green = rgb_to_hsv(np.array([BACKDROP_GREEN]))[0]
    assert hsv_in_range(green[None], lower, upper)[0]
    assert lower[0] <= details["peak"] <= upper[0]
    # 000's backdrop hue range is 66–101 on the same scale: the green screen's hue lies in it
    assert 66 <= green[0] <= 101
    ious, recalls = [], []
    for image, fg, bd in zip(images, foreground, backdrop):
        mask = image_mask(image, lower, upper, invert=True, dilate=0)
        scored = fg | bd  # the grey void beyond the set is neither target nor green
        ious.append((mask & fg & scored).sum() / ((mask | fg) & scored).sum())
        recalls.append((mask & fg).sum() / fg.sum())
    assert np.mean(ious) >= 0.9 and min(ious) >= 0.85
    assert np.mean(recalls) >= 0.95


def test_auto_range_refuses_a_grey_backdrop():
    grey = np.full((50, 50, 3), 128, np.uint8)
    with pytest.raises(InputError, match="by hand"):
        auto_hsv_range(rgb_to_hsv(grey).reshape(-1, 3))


def _data_folder(root, images):
    for i, image in enumerate(images):
        write_image(root / "images" / f"frame_{i:05d}.png", image)
    return root


def test_write_masks_into_transforms_json_keeping_its_keys(tabletop, tmp_path):
    images, foreground, _ = tabletop
    data = _data_folder(tmp_path / "data", images)
    transforms = {
        "camera_model": "OPENCV",
        "fl_x": 80.0,
        "aabb_scale": 4,
        "custom": {"keep": [1, 2]},
        "frames": [
            {"file_path": f"images/frame_{i:05d}.png", "transform_matrix": np.eye(4).tolist(), "colmap_im_id": i}
            for i in range(len(images))
        ],
    }
    (data / "transforms.json").write_text(json.dumps(transforms))
    result = write_masks(data, MasksConfig(dilate=1))
    written = json.loads((data / "transforms.json").read_text())
    assert {k: v for k, v in written.items() if k != "frames"} == {k: v for k, v in transforms.items() if k != "frames"}
    for i, frame in enumerate(written["frames"]):
        assert frame["mask_path"] == f"masks/frame_{i:05d}.png"
        assert frame["colmap_im_id"] == i
        mask = read_mask(data / frame["mask_path"])
        assert mask.shape == foreground[i].shape
        assert (mask & foreground[i]).sum() >= 0.95 * foreground[i].sum()
        masked = read_image(data / "masked" / f"frame_{i:05d}.png")
        assert np.all(masked[~mask] == 0)
    assert result.transforms == data / "transforms.json" and result.auto
    index = json.loads((data / "masks.json").read_text())
    assert index["hsv"]["auto"] and index["hsv"]["lower"] == list(result.lower) and len(index["frames"]) == len(images)
    assert (data / "masks_hsv.png").is_file()


def test_write_masks_without_transforms_writes_an_index(tabletop, tmp_path):
    images, _, _ = tabletop
    data = _data_folder(tmp_path / "data", images[:2])
    result = write_masks(
        data, MasksConfig(hsv_lower=(60, 80, 60), hsv_upper=(90, 255, 255), background="keep", plot=False)
    )
    assert not (data / "transforms.json").exists() and result.transforms is None
    assert not (data / "masked").exists()
    index = json.loads((data / "masks.json").read_text())
    assert [f["mask_path"] for f in index["frames"]] == ["masks/frame_00000.png", "masks/frame_00001.png"]
    assert index["hsv"] == {
        "lower": [60, 80, 60],
        "upper": [90, 255, 255],
        "auto": False,
        "scale": "opencv (H 0-179, S 0-255, V 0-255)",
    }
    assert 0.05 < result.kept_fraction < 0.9


def test_write_masks_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        write_masks(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="nerftwin frames"):
        write_masks(tmp_path / "empty")
