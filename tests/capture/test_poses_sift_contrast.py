"""SIFT on low-contrast images: extraction runs again at a lower peak threshold (``capture.sfm.extract_features``)."""

import re

import numpy as np
import pytest

from nerftwin.capture.sfm import (
    LOW_CONTRAST_FEATURES,
    LOW_CONTRAST_PEAK_THRESHOLD,
    SIFT_PEAK_THRESHOLD,
    SfmConfig,
    _extract,
    extract_features,
)
from nerftwin.io.images import write_image


def _texture(seed: int, contrast: float, size: int = 160, cells: int = 20) -> np.ndarray:
    """A smooth random texture of ``cells``² blobs around mid-grey, ``contrast`` its amplitude."""
    import cv2

    coarse = np.random.default_rng(seed).random((cells, cells)).astype(np.float32)
    grey = cv2.resize(coarse, (size, size), interpolation=cv2.INTER_CUBIC)
    return np.repeat((0.5 + contrast * (grey - 0.5)).clip(0, 1)[..., None], 3, axis=2)


def _images(tmp_path, contrast: float, size: int = 160, cells: int = 20) -> tuple:
    names = [f"{k}.png" for k in range(3)]
    for k, name in enumerate(names):
        write_image(tmp_path / "images" / name, _texture(k, contrast, size, cells))
    return tmp_path / "images", names


def test_low_contrast_images_are_searched_again_at_a_lower_threshold(tmp_path):
    image_dir, names = _images(tmp_path, contrast=0.12)
    config = SfmConfig(max_features=2048, num_threads=1)
    # COLMAP's threshold alone: few features (the reference, one extraction)
    plain = _extract(image_dir, names, tmp_path / "plain.db", config, False, SIFT_PEAK_THRESHOLD, None)
    assert plain < LOW_CONTRAST_FEATURES
    median, threshold = extract_features(image_dir, names, tmp_path / "database.db", config)
    assert threshold == LOW_CONTRAST_PEAK_THRESHOLD
    assert median > 1.5 * plain
    assert not (tmp_path / "database_low_contrast.db").exists()  # the second database replaced the first


def test_contrasted_images_keep_colmaps_threshold(tmp_path):
    image_dir, names = _images(tmp_path, contrast=1.0, size=320, cells=60)
    median, threshold = extract_features(image_dir, names, tmp_path / "database.db", SfmConfig(num_threads=1))
    assert threshold == SIFT_PEAK_THRESHOLD
    assert median >= LOW_CONTRAST_FEATURES


def test_poses_prints_the_lowered_threshold(tmp_path, monkeypatch, capsys):
    import sys

    from nerftwin import cli
    from nerftwin.capture import pose_folder
    from nerftwin.capture.pose_folder import PoseReport

    for k in range(3):
        write_image(tmp_path / "images" / f"{k}.png", _texture(k, 1.0))
    printed = {}
    for threshold in (LOW_CONTRAST_PEAK_THRESHOLD, SIFT_PEAK_THRESHOLD):
        details = {"median_features": 161.0, "sift_peak_threshold": threshold}

        def made(*args, details=details, **kwargs):  # noqa: ANN002, ANN003, ANN202
            return PoseReport(tmp_path / "transforms.json", 3, 3, [], "colmap", details=details)

        monkeypatch.setattr(pose_folder, "pose_with_sfm", made)
        monkeypatch.setattr(sys, "argv", ["nerftwin", "poses", str(tmp_path)])
        with pytest.raises(SystemExit) as exited:
            cli.main()
        assert exited.value.code in (0, None)
        printed[threshold] = re.sub(r"[\s│]", "", capsys.readouterr().out)  # the table's text, however it wraps
    low, plain = printed[LOW_CONTRAST_PEAK_THRESHOLD], printed[SIFT_PEAK_THRESHOLD]
    assert "median_features161animage(lowcontrast:SIFTpeakthresholdloweredto0.001)" in low
    assert "median_features161animagemetric" in plain  # the next row follows: nothing said of a threshold
