"""The training pool: 6 bytes an opaque pixel, and rays made per batch equal to the cameras' own rays."""

import dataclasses

import numpy as np
import pytest
import torch
from engine_fixtures import one_thread, tiny_object  # noqa: F401 (autouse fixture)

from nerftwin.render.frame import make_frame, ndc_frame
from nerftwin.scene.dataset import load_dataset
from nerftwin.scene.rays import camera_rays
from nerftwin.train import rays as pool_module
from nerftwin.train.rays import build_ray_pool


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return load_dataset(tiny_object(tmp_path_factory.mktemp("object")))


def _reference_rays(pool, index):
    """Each pixel's ray from its camera's full-image ray grid (one camera at a time), in the model frame."""
    origins, directions = [], []
    images, numbers = pool.locate(index)
    for image, number in zip(images.tolist(), numbers.tolist()):
        o, d = camera_rays(pool.cameras, image)
        o, d = pool.frame.rays_to_model(o[number : number + 1], d[number : number + 1])
        origins.append(o[0])
        directions.append(d[0])
    return np.array(origins), np.array(directions)


def _hand_locations(sizes, frames, masks):
    """Each pool pixel's frame and pixel number, frame after frame: all pixels, or a mask's in row-major order."""
    numbers = [np.arange(n) if m is None else np.flatnonzero(m.reshape(-1)) for n, m in zip(sizes, masks)]
    return np.repeat(frames, [len(k) for k in numbers]), np.concatenate(numbers)


@pytest.mark.parametrize("kind", ["rgba", "opaque", "masked"])
def test_pool_bytes_and_where_each_pixel_is(dataset, kind, monkeypatch):
    frame = make_frame(dataset.cameras.c2w, dataset.scene_box)
    index = dataset.split("train")
    sizes = [int(dataset.cameras.width[i] * dataset.cameras.height[i]) for i in index]
    masks = [None] * len(index)
    coverage = {}
    if kind == "rgba":  # an alpha below 1 in one corner of each frame
        for i in index.tolist():
            coverage[i] = np.ones((int(dataset.cameras.height[i]), int(dataset.cameras.width[i])), np.float32)
            coverage[i][:3, :3] = np.linspace(0.25, 0.75, 9).reshape(3, 3)
    monkeypatch.setattr(dataset, "alpha", lambda i: coverage.get(i))  # None: opaque (JPEG photos)
    if kind == "masked":  # the first frame unmasked, the second's mask empty, the rest a checkerboard
        shape = (int(dataset.cameras.height[index[0]]), int(dataset.cameras.width[index[0]]))
        board = (np.add.outer(np.arange(shape[0]), np.arange(shape[1])) % 2).astype(bool)
        masks = [None, np.zeros(shape, bool)] + [board] * (len(index) - 2)
        by_frame = dict(zip(index.tolist(), masks))
        monkeypatch.setattr(dataset, "mask", lambda i: by_frame[i])
    pool = build_ray_pool(dataset, index, frame)
    image_index, pixel = _hand_locations(sizes, index, masks)
    assert len(pool) == len(pixel)
    bytes_a_pixel = {"rgba": 8, "opaque": 6, "masked": 10}[kind]  # float16 colour, alpha; int32 pixel numbers
    assert pool.nbytes() == bytes_a_pixel * len(pool) and pool.opaque == (kind != "rgba")
    got_image, got_pixel = pool.locate(torch.arange(len(pool)))
    assert np.array_equal(got_image.numpy(), image_index) and np.array_equal(got_pixel.numpy(), pixel)
    if kind == "rgba":
        want = np.concatenate([coverage[i].reshape(-1) for i in index.tolist()])
        assert np.array_equal(pool.alpha.numpy(), want.astype(np.float16))
        return
    # each pixel's colour is the image's own there (float16: within half an 8-bit step)
    for i in index[:3].tolist():
        at = torch.from_numpy(np.flatnonzero(image_index == i))
        image = dataset.image(i).reshape(-1, 3)[pixel[at.numpy()]]
        target = pool.target(at, pool.dataset_background.expand(len(at), 3))
        assert len(at) == 0 or float((target - torch.from_numpy(image)).abs().max()) < 0.5 / 255


@pytest.mark.parametrize("layout", ["box", "distorted", "ndc"])
def test_batch_rays_are_the_cameras_rays(dataset, layout):
    frame = make_frame(dataset.cameras.c2w, dataset.scene_box)
    pool = build_ray_pool(dataset, dataset.split("train"), frame)
    if layout == "distorted":
        distortion = np.zeros((len(pool.cameras), 6))
        distortion[:, 0], distortion[:, 4] = np.linspace(-0.2, 0.1, len(pool.cameras)), 0.01
        pool.cameras = dataclasses.replace(pool.cameras, camera_model="OPENCV", distortion=distortion)
    if layout == "ndc":
        cams = dataset.cameras  # NDC set up on one camera (an orbit's mean viewing direction is vertical)
        reference = (cams.fx[0], cams.fy[0], int(cams.width[0]), int(cams.height[0]))
        pool.frame = ndc_frame(cams.c2w[:1], np.array([[0.5, 3.0]]), reference)
    index = torch.randperm(len(pool), generator=torch.Generator().manual_seed(3))[:300]
    origins, directions, near, far = pool.rays(index)
    want_o, want_d = _reference_rays(pool, index)
    assert origins.dtype == torch.float32 and origins.shape == (300, 3)
    assert np.allclose(origins.numpy(), want_o, atol=1e-5) and np.allclose(directions.numpy(), want_d, atol=1e-5)
    want_near, want_far = pool.frame.near_far(torch.from_numpy(want_o).float(), torch.from_numpy(want_d).float())
    assert torch.allclose(near, want_near, atol=1e-5) and torch.allclose(far, want_far, atol=1e-5)


def test_centrality_by_hand(dataset, monkeypatch):
    frame = make_frame(dataset.cameras.c2w, dataset.scene_box)
    pool = build_ray_pool(dataset, dataset.split("train"), frame)
    cams = pool.cameras
    index = torch.arange(len(pool))
    image, number = (t.numpy() for t in pool.locate(index))
    u, v = number % cams.width[image] + 0.5, number // cams.width[image] + 0.5
    want = np.maximum(
        np.abs(u - cams.cx[image]) / (cams.width[image] / 2), np.abs(v - cams.cy[image]) / (cams.height[image] / 2)
    )
    assert np.allclose(pool.centrality(index).numpy(), want, atol=1e-6)
    monkeypatch.setattr(pool_module, "POOL_CHUNK", 37)  # chunks that cut frames anywhere
    central = pool.where_centrality(0.0, 0.5).numpy()
    assert np.array_equal(central, np.flatnonzero(want <= 0.5)) and 0 < len(central) < len(pool)


def test_a_pool_of_more_frames_than_the_cache_holds_leaves_the_cache_alone(tmp_path, monkeypatch):
    dataset = load_dataset(tiny_object(tmp_path))
    frame = make_frame(dataset.cameras.c2w, dataset.scene_box)
    index = dataset.split("train")
    one_frame = 12 * int(dataset.cameras.width[0] * dataset.cameras.height[0])  # float32 RGB
    monkeypatch.setattr(pool_module, "IMAGE_CACHE_BYTES", one_frame * (len(index) - 1))
    build_ray_pool(dataset, index, frame)
    assert len(dataset._image_cache) == 0
    monkeypatch.setattr(pool_module, "IMAGE_CACHE_BYTES", one_frame * len(index))
    build_ray_pool(dataset, index, frame)
    assert sorted(dataset._image_cache) == sorted(index.tolist())
