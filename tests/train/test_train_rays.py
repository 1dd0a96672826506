"""The training pool: 16 bytes a pixel, and rays made per batch equal to the cameras' own rays."""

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
    for i in index.tolist():
        image, number = int(pool.image_index[i]), int(pool.pixel[i])
        o, d = camera_rays(pool.cameras, image)
        o, d = pool.frame.rays_to_model(o[number : number + 1], d[number : number + 1])
        origins.append(o[0])
        directions.append(d[0])
    return np.array(origins), np.array(directions)


def test_pool_keeps_sixteen_bytes_a_pixel(dataset):
    frame = make_frame(dataset.cameras.c2w, dataset.scene_box)
    index = dataset.split("train")
    pool = build_ray_pool(dataset, index, frame)
    stored = [pool.premultiplied, pool.alpha, pool.image_index, pool.pixel]
    assert len(pool) == sum(int(dataset.cameras.width[i] * dataset.cameras.height[i]) for i in index)
    assert sum(t.element_size() * t.numel() for t in stored) == 16 * len(pool)
    # every pixel once, in frame order, its colour the image's own (float16: within half an 8-bit step)
    first = int(index[0])
    width, height = int(dataset.cameras.width[first]), int(dataset.cameras.height[first])
    assert torch.equal(pool.pixel[: width * height], torch.arange(width * height, dtype=torch.int32))
    image = dataset.image(first).reshape(-1, 3)
    target = pool.target(torch.arange(width * height), pool.dataset_background.expand(width * height, 3))
    assert float((target - torch.from_numpy(image)).abs().max()) < 0.5 / 255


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
    image, number = pool.image_index.numpy(), pool.pixel.numpy()
    u, v = number % cams.width[image] + 0.5, number // cams.width[image] + 0.5
    want = np.maximum(
        np.abs(u - cams.cx[image]) / (cams.width[image] / 2), np.abs(v - cams.cy[image]) / (cams.height[image] / 2)
    )
    assert np.allclose(pool.centrality(index).numpy(), want, atol=1e-6)
    monkeypatch.setattr(pool_module, "POOL_CHUNK", 37)  # chunks that cut frames anywhere
    central = pool.where_centrality(0.0, 0.5).numpy()
    assert np.array_equal(central, np.flatnonzero(want <= 0.5)) and 0 < len(central) < len(pool)
