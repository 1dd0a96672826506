"""capture.photos: natural order, EXIF orientation (against Pillow), sharpest photo per run."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image, ImageOps

from nerftwin.capture.photos import (
    apply_orientation,
    list_photos,
    natural_key,
    photo_windows,
    read_photo,
    select_sharpest_photos,
)
from nerftwin.errors import InputError
from nerftwin.io.images import write_image
from nerftwin.synthetic.degrade import gaussian_blur


def test_natural_order(tmp_path):
    for name in ("img10.png", "img2.png", "IMG1.png", ".hidden.png", "notes.txt"):
        (tmp_path / name).write_bytes(b"x")
    assert [p.name for p in list_photos(tmp_path)] == ["IMG1.png", "img2.png", "img10.png"]
    assert natural_key("a10b2") == ["a", 10, "b", 2, ""]
    with pytest.raises(InputError, match="holds no images"):
        list_photos(_empty(tmp_path))
    with pytest.raises(InputError, match="not found"):
        list_photos(tmp_path / "missing")


def _empty(tmp_path):
    folder = tmp_path / "empty"
    folder.mkdir()
    return folder


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_matches_pillow(tmp_path, orientation):
    rng = np.random.default_rng(orientation)
    stored = rng.integers(0, 256, (6, 9, 3)).astype(np.uint8)
    exif = Image.Exif()
    exif[0x0112] = orientation
    path = tmp_path / "photo.png"
    Image.fromarray(stored).save(path, exif=exif)
    expected = np.asarray(ImageOps.exif_transpose(Image.open(path)).convert("RGB"))
    np.testing.assert_array_equal(read_photo(path), expected)
    with pytest.raises(InputError):
        apply_orientation(stored, 9)


def test_photo_windows():
    np.testing.assert_array_equal(photo_windows(5, 0), [0, 1, 2, 3, 4])
    np.testing.assert_array_equal(photo_windows(5, 10), [0, 1, 2, 3, 4])
    np.testing.assert_array_equal(photo_windows(6, 3), [0, 0, 1, 1, 2, 2])
    np.testing.assert_array_equal(photo_windows(7, 3), [0, 0, 0, 1, 1, 2, 2])
    with pytest.raises(InputError):
        photo_windows(3, -1)


def test_sharpest_photo_of_each_run(tmp_path):
    rng = np.random.default_rng(0)
    sigmas = [2.0, 0.0, 3.0, 1.0, 0.0, 2.5]
    for i, s in enumerate(sigmas):
        image = (rng.random((40, 40, 3)) * 255).astype(np.uint8)
        write_image(tmp_path / f"p{i}.png", image if s == 0 else gaussian_blur(image, s))
    picked = list(select_sharpest_photos(list_photos(tmp_path), 3))
    assert [(c.window, c.index, c.n_compared) for c in picked] == [(0, 1, 2), (1, 3, 2), (2, 4, 2)]
