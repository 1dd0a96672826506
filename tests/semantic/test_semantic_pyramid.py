"""The crop pyramid: layout, per-pixel interpolation (against hand values), the on-disk cache."""

import numpy as np
import pytest

from nerftwin.errors import InputError
from nerftwin.semantic.pyramid import PyramidConfig, build_pyramid, crop_layout, dataset_pyramid


class MeanColour:
    """Embeds a crop as (mean r, mean g, mean b, 1) — not unit, so interpolation is checkable by hand."""

    dim = 4

    def __init__(self):
        self.calls = 0

    def identity(self):
        return "mean-colour"

    def encode_images(self, crops):
        self.calls += 1
        m = crops.reshape(len(crops), -1, 3).mean(axis=1)
        return np.concatenate([m, np.ones((len(crops), 1))], axis=1).astype(np.float32)

    def encode_text(self, phrases):
        raise AssertionError("not used")


def test_defaults_are_lerf():
    config = PyramidConfig()
    np.testing.assert_allclose(config.fractions, [0.05, 0.125, 0.2, 0.275, 0.35, 0.425, 0.5])
    assert config.overlap == 0.5
    with pytest.raises(InputError):
        PyramidConfig(min_fraction=0.6, max_fraction=0.5)
    with pytest.raises(InputError):
        PyramidConfig(overlap=1.0)


def test_crop_layout_half_overlap_inside_the_image():
    size, stride, y0, x0 = crop_layout(40, 60, 0.5, PyramidConfig())
    assert size == 20 and stride == 10.0
    # centres 0, 10, ..., 40 (rows) and 0 ... 60 (columns), corners shifted inside
    np.testing.assert_array_equal(y0, [0, 0, 10, 20, 20])
    np.testing.assert_array_equal(x0, [0, 0, 10, 20, 30, 40, 40])
    size, stride, y0, _ = crop_layout(40, 60, 0.01, PyramidConfig())
    assert size == 2 and stride == 1.0 and len(y0) == 41  # never below min_pixels


def test_targets_interpolate_between_centres_and_scales():
    # image whose red channel is the column index: a crop's mean red is its centre column - 0.5
    h, w = 20, 40
    image = np.zeros((h, w, 3), np.float32)
    image[..., 0] = np.arange(w)[None, :]
    image[..., 1] = 1.0
    config = PyramidConfig(min_fraction=0.2, max_fraction=0.4, n_scales=2)  # crops of 4 and 8 px, strides 2 and 4
    pyr = build_pyramid([image], [7], MeanColour(), config)
    assert pyr.levels[0].shape == (1, 11, 21, 4) and pyr.levels[1].shape == (1, 6, 11, 4)
    # pixel u = 10.5 (column 10's centre) at level 0: centres 10 and 12 around it, crops [8, 12) and [10, 14)
    # mean red 9.5 and 11.5, weight (10.5 − 10) / 2 = 0.25 → 10.0; the target is (10, 1, 0, 1) made unit
    raw = pyr.level_targets(0, np.array([0]), np.array([10.5]), np.array([5.5]))
    np.testing.assert_allclose(raw[0], [10.0, 1.0, 0.0, 1.0], atol=1e-2)
    # level 1 at u = 10.5: centres 8 and 12, crops [4, 12) and [8, 16): 7.5 and 11.5, weight 0.625 → 10.0
    raw1 = pyr.level_targets(1, np.array([0]), np.array([10.5]), np.array([5.5]))
    np.testing.assert_allclose(raw1[0], [10.0, 1.0, 0.0, 1.0], atol=1e-2)
    # at u = 0.5 (border): level 0 centres 0 (crop [0,4) shifted) and 2 ([0,4)): 1.5; level 1 ([0,8)): 3.5
    mid = pyr.targets(np.array([7]), np.array([0.5]), np.array([5.5]), np.array([0.3]))  # halfway between the scales
    expected = np.array([2.5, 1.0, 0.0, 1.0])
    np.testing.assert_allclose(mid[0], expected / np.linalg.norm(expected), atol=2e-3)
    with pytest.raises(InputError):
        pyr.targets(np.array([3]), np.array([0.5]), np.array([0.5]), np.array([0.3]))


def test_dataset_pyramid_is_cached_and_keyed_by_images(tmp_path):
    from nerftwin.io.images import read_image, write_image
    from nerftwin.scene.dataset import load_dataset
    from nerftwin.synthetic import write_synthetic

    write_synthetic("room", tmp_path / "room", size=16, views=4, supersample=1)
    dataset = load_dataset(tmp_path / "room")
    enc = MeanColour()
    seen = []
    first = dataset_pyramid(dataset, [0, 1], enc, PyramidConfig(n_scales=3), on_image=lambda d, t: seen.append((d, t)))
    assert seen == [(1, 2), (2, 2)] and enc.calls == 6
    files = list((tmp_path / "room" / "language").glob("pyramid_*.npz"))
    assert len(files) == 1
    again = dataset_pyramid(dataset, [0, 1], enc, PyramidConfig(n_scales=3))
    assert enc.calls == 6  # from the cache
    for a, b in zip(first.levels, again.levels):
        np.testing.assert_array_equal(a, b)
    dataset_pyramid(dataset, [0, 1], enc, PyramidConfig(n_scales=2))  # other settings: recomputed
    assert enc.calls == 10
    path = dataset.image_paths[1]
    write_image(path, 1.0 - read_image(path)[..., :3])  # an edited image: recomputed
    dataset_pyramid(dataset, [0, 1], enc, PyramidConfig(n_scales=3))
    assert enc.calls == 16
