"""The fast model through the real trainer: quality on a small synthetic scene, exact resume, export."""

import json

import numpy as np
import pytest
import torch

from nerftwin.evaluate.heldout import EvalConfig, evaluate_run
from nerftwin.scene.dataset import load_dataset
from nerftwin.synthetic import write_synthetic
from nerftwin.train.checkpoint import load_checkpoint
from nerftwin.train.trainer import TrainConfig, train

SMALL = {"resolution_start": 24, "resolution": 48, "upsample_steps": "60,120"}


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("object")
    write_synthetic("object", root, size=40, views=33, supersample=1)
    return root


def _config(**kw) -> TrainConfig:
    base = dict(
        model="fast",
        max_steps=240,
        batch_size=2048,
        lr_decay_steps=10_000,
        precrop_steps=0,
        checkpoint_every=80,
        log_every=20,
    )
    base.update(kw)
    return TrainConfig(**base)


@pytest.mark.slow(45)
def test_fast_model_learns_the_object(data, tmp_path):
    dataset = load_dataset(data)
    result = train(dataset, tmp_path / "run", _config(), SMALL)
    metrics = evaluate_run(load_checkpoint(tmp_path / "run"), dataset, tmp_path / "run", EvalConfig(write_images=False))
    assert result.step == 240
    assert metrics["psnr"]["mean"] > 25.0, metrics["psnr"]  # measured 26.8 dB; vanilla needs minutes for 25
    ckpt = load_checkpoint(tmp_path / "run")
    assert ckpt.model.field.shape.max() == 48  # grew coarse-to-fine
    # the density is where the part is: inside the bar's centre, empty at the box corner (world units)
    sigma = ckpt.density_world(np.array([[0.0, 0.0, 0.0], [0.28, -0.28, 0.28]]))
    assert sigma[0] > 50 * max(sigma[1], 1e-3)


def test_fast_resume_equals_uninterrupted(data, tmp_path):
    # the occupancy is refreshed at steps 16 and 32 and the grid grows at 20 (pruned by it): cut at 25, between
    options = {**SMALL, "upsample_steps": "20", "occupancy_start": 12}
    cfg = _config(max_steps=35, checkpoint_every=1000, log_every=5)
    train(load_dataset(data), tmp_path / "full", cfg, options)

    def interrupt(step, total, metrics):
        if step == 25:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(load_dataset(data), tmp_path / "cut", cfg, options, on_step=interrupt)
    train(load_dataset(data), tmp_path / "cut", cfg, resume=True)
    full = load_checkpoint(tmp_path / "full").model.state_dict()
    cut = load_checkpoint(tmp_path / "cut").model.state_dict()
    assert full.keys() == cut.keys()
    assert all(torch.equal(full[k], cut[k]) for k in full)
    steps = [json.loads(line)["step"] for line in (tmp_path / "cut" / "train_log.jsonl").read_text().splitlines()]
    assert steps == [5, 10, 15, 20, 25, 30, 35]
