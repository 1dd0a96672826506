import numpy as np
import pytest

from nerftwin.cameras import Cameras
from nerftwin.errors import DatasetError, InputError
from nerftwin.io.images import write_image
from nerftwin.io.transforms import write_transforms
from nerftwin.scene.dataset import background_colour, holdout_splits, load_dataset


def test_holdout_every_eighth():
    s = holdout_splits(20)
    assert s["test"].tolist() == [0, 8, 16] and s["val"].tolist() == [0, 8, 16]
    assert len(s["train"]) == 17 and not set(s["train"]) & set(s["test"])


def _data(tmp_path, n=3, rgba=False, masks=False, size=(6, 8)):
    names, mask_names = [], []
    for i in range(n):
        names.append(f"images/{i}.png")
        image = np.zeros(size + ((4,) if rgba else (3,)), dtype=np.float32)
        image[..., 0] = 1.0
        if rgba:
            image[..., 3] = 0.25
        write_image(tmp_path / names[-1], image)
        if masks:
            mask_names.append(f"masks/{i}.png")
            mask = np.zeros(size, dtype=np.uint8)
            mask[:, :4] = 255
            write_image(tmp_path / mask_names[-1], mask)
    cams = Cameras(np.stack([np.eye(4)] * n), 5.0, 5.0, 4.0, 3.0, size[1], size[0])
    write_transforms(tmp_path / "transforms.json", cams, names, mask_names if masks else None)
    return tmp_path


def test_rgba_composited_on_background(tmp_path):
    root = _data(tmp_path, rgba=True)
    white = load_dataset(root, background="white").image(0)
    black = load_dataset(root, background="black").image(0)
    # straight alpha 0.25 of pure red over white: r = 1, g = b = 0.75; over black: r = 0.25, g = b = 0
    np.testing.assert_allclose(white[0, 0], [1.0, 0.75, 0.75], atol=1 / 255)
    np.testing.assert_allclose(black[0, 0], [0.25, 0.0, 0.0], atol=1 / 255)
    assert load_dataset(root).alpha(0).shape == (6, 8)


@pytest.mark.parametrize("rgba", [False, True])
def test_alpha_after_image_decodes_an_opaque_file_once(tmp_path, monkeypatch, rgba):
    from nerftwin.scene import dataset as dataset_module

    dataset = load_dataset(_data(tmp_path, rgba=rgba))
    reads = []
    real = dataset_module.read_image
    monkeypatch.setattr(dataset_module, "read_image", lambda path: reads.append(path) or real(path))
    dataset.image(1, cache=False)
    first, second = dataset.alpha(1), dataset.alpha(1)
    if rgba:  # the alpha channel is read from the file each time
        assert len(reads) == 3 and np.allclose(first, 0.25, atol=1 / 255) and np.array_equal(first, second)
    else:  # the first decode found no alpha channel: no second one
        assert len(reads) == 1 and first is None and second is None
    if not rgba:  # a frame not decoded yet: alpha reads it once, then knows
        assert dataset.alpha(2) is None and dataset.alpha(2) is None and len(reads) == 2


def test_masks_and_splits(tmp_path):
    data = load_dataset(_data(tmp_path, n=9, masks=True))
    mask = data.mask(0)
    assert mask.dtype == bool and mask[:, :4].all() and not mask[:, 4:].any()
    assert data.split("test").tolist() == [0, 8]
    with pytest.raises(InputError):
        data.split("bogus")


def test_empty_split_is_an_error(tmp_path):
    data = load_dataset(_data(tmp_path, n=1))
    with pytest.raises(DatasetError, match="empty"):
        data.split("test")


def test_missing_and_mismatched_images(tmp_path):
    root = _data(tmp_path, n=4)
    (root / "images" / "2.png").unlink()
    with pytest.raises(DatasetError, match="1 of 4 images are missing"):
        load_dataset(root)
    dropped = load_dataset(root, missing_images="drop")
    assert len(dropped) == 3 and dropped.metadata["dropped_missing"] == [2]
    assert dropped.image_paths[2].name == "3.png"
    write_image(root / "images" / "3.png", np.zeros((5, 5, 3)))
    with pytest.raises(DatasetError, match="5×5"):
        dropped.image(2)


def test_background_colour_parsing():
    np.testing.assert_allclose(background_colour("black"), 0)
    np.testing.assert_allclose(background_colour((0.5, 0.5, 0.5)), 0.5)
    with pytest.raises(InputError):
        background_colour("purple")
    with pytest.raises(InputError):
        background_colour((2.0, 0.0, 0.0))


def test_not_a_dataset(tmp_path):
    with pytest.raises(InputError, match="nerftwin poses"):
        load_dataset(tmp_path)
    with pytest.raises(InputError, match="not found"):
        load_dataset(tmp_path / "nope")
