"""The trainer: outputs, reproducibility, exact resume after an interruption, masks, clear errors."""

import gc
import json
import shutil

import numpy as np
import pytest
import torch
from engine_fixtures import TINY_MODEL, one_thread, tiny_object  # noqa: F401 (autouse fixture)

from nerftwin.cameras import Cameras
from nerftwin.device import torch_device
from nerftwin.errors import CheckpointError, DatasetError, FormatError, InputError, PoseError
from nerftwin.render.frame import make_frame
from nerftwin.scene.dataset import load_dataset
from nerftwin.train.checkpoint import load_checkpoint
from nerftwin.train.rays import RayPool, build_ray_pool
from nerftwin.train.trainer import TrainConfig, learning_rate, train


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return tiny_object(tmp_path_factory.mktemp("object"))


def _config(**kw):
    base = dict(max_steps=12, batch_size=64, lr=5e-3, checkpoint_every=6, log_every=2, device="cpu")
    base.update(kw)
    return TrainConfig(**base)


def _weights(run):
    return load_checkpoint(run).model.state_dict()


def test_train_writes_the_run_folder(data, tmp_path):
    steps = []
    result = train(load_dataset(data), tmp_path / "run", _config(), TINY_MODEL, on_step=lambda s, n, m: steps.append(m))
    run = tmp_path / "run"
    assert result.step == 12 and result.stopped == "max_steps" and len(steps) == 12
    for name in ("checkpoint.pt", "config.json", "train_log.jsonl", "curves.png"):
        assert (run / name).is_file()
    log = [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == [2, 4, 6, 8, 10, 12] and set(log[0]) == {"step", "time", "loss", "psnr", "lr"}
    config = json.loads((run / "config.json").read_text())
    assert config["version"] == 1 and config["model"] == "vanilla" and config["step"] == 12
    assert np.allclose(config["scene_box"], [[-0.3, -0.3, -0.3], [0.3, 0.3, 0.3]])
    ckpt = load_checkpoint(run)
    assert ckpt.step == 12 and ckpt.model_config.width == 32 and len(ckpt.cameras) == 16


def test_training_is_reproducible_and_learns(data, tmp_path):
    a = train(load_dataset(data), tmp_path / "a", _config(max_steps=30), TINY_MODEL)
    train(load_dataset(data), tmp_path / "b", _config(max_steps=30), TINY_MODEL)
    wa, wb = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    log = [json.loads(line) for line in (tmp_path / "a" / "train_log.jsonl").read_text().splitlines()]
    assert np.mean([r["loss"] for r in log[-3:]]) < np.mean([r["loss"] for r in log[:3]])
    c = train(load_dataset(data), tmp_path / "c", _config(max_steps=30, seed=1), TINY_MODEL)
    assert (
        not torch.equal(_weights(tmp_path / "c")["coarse.trunk.0.weight"], wa["coarse.trunk.0.weight"])
        and c.step == a.step
    )


def test_resume_after_interruption_equals_uninterrupted(data, tmp_path):
    train(load_dataset(data), tmp_path / "full", _config(), TINY_MODEL)

    def interrupt(step, total, metrics):
        if step == 7:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(load_dataset(data), tmp_path / "cut", _config(), TINY_MODEL, on_step=interrupt)
    assert load_checkpoint(tmp_path / "cut").step == 7
    result = train(load_dataset(data), tmp_path / "cut", _config(), resume=True)
    assert result.step == 12
    full, cut = _weights(tmp_path / "full"), _weights(tmp_path / "cut")
    assert all(torch.equal(full[k], cut[k]) for k in full)
    steps = [json.loads(line)["step"] for line in (tmp_path / "cut" / "train_log.jsonl").read_text().splitlines()]
    assert steps == [2, 4, 6, 8, 10, 12]


def test_resume_from_periodic_checkpoint_after_a_kill(data, tmp_path):
    """A killed run leaves the last periodic checkpoint and log lines beyond it; resume drops those."""
    train(load_dataset(data), tmp_path / "full", _config(), TINY_MODEL)
    train(load_dataset(data), tmp_path / "killed", _config(max_steps=6), TINY_MODEL)
    with open(tmp_path / "killed" / "train_log.jsonl", "a") as f:
        f.write(
            '{"step": 8, "loss": 1.0, "psnr": 1.0, "lr": 0.1, "time": 1.0}\n{"step": 10, "lo'
        )  # written after the checkpoint, torn
    train(load_dataset(data), tmp_path / "killed", _config(), resume=True)
    full, killed = _weights(tmp_path / "full"), _weights(tmp_path / "killed")
    assert all(torch.equal(full[k], killed[k]) for k in full)
    log = [json.loads(line) for line in (tmp_path / "killed" / "train_log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == [2, 4, 6, 8, 10, 12] and log[3]["loss"] != 1.0


def test_max_seconds_budget(data, tmp_path):
    result = train(load_dataset(data), tmp_path / "run", _config(max_steps=100_000, max_seconds=0.5), TINY_MODEL)
    assert result.stopped == "max_seconds" and 0 < result.step < 100_000


def test_run_folder_guards(data, tmp_path):
    train(load_dataset(data), tmp_path / "run", _config(max_steps=2), TINY_MODEL)
    with pytest.raises(InputError, match="--resume"):
        train(load_dataset(data), tmp_path / "run", _config(max_steps=2), TINY_MODEL)
    train(load_dataset(data), tmp_path / "run", _config(max_steps=2), TINY_MODEL, overwrite=True)
    with pytest.raises(CheckpointError, match="nothing to resume"):
        train(load_dataset(data), tmp_path / "other", _config(), resume=True)


def test_bad_data_gives_clear_errors(data, tmp_path):
    missing = shutil.copytree(data, tmp_path / "missing")
    (missing / "images" / "frame_00003.png").unlink()
    with pytest.raises(DatasetError, match="missing"):
        load_dataset(missing)
    with pytest.raises(DatasetError, match="missing"):
        train(_load_unchecked(missing), tmp_path / "r1", _config(), TINY_MODEL)
    resized = shutil.copytree(data, tmp_path / "resized")
    import cv2

    cv2.imwrite(str(resized / "images" / "frame_00001.png"), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(DatasetError, match="camera says"):
        train(load_dataset(resized), tmp_path / "r2", _config(), TINY_MODEL)
    nan = shutil.copytree(data, tmp_path / "nan")
    meta = json.loads((nan / "transforms.json").read_text())
    meta["frames"][2]["transform_matrix"][0][3] = float("nan")
    (nan / "transforms.json").write_text(json.dumps(meta))
    with pytest.raises(FormatError, match="NaN"):
        load_dataset(nan)
    good = load_dataset(data)
    c2w = good.cameras.c2w.copy()
    c2w[2, 0, 3] = np.nan
    with pytest.raises(PoseError, match="non-finite"):
        Cameras(
            c2w,
            good.cameras.fx,
            good.cameras.fy,
            good.cameras.cx,
            good.cameras.cy,
            good.cameras.width,
            good.cameras.height,
        )
    empty = load_dataset(data)
    empty.splits["train"] = np.zeros(0, dtype=np.int64)
    with pytest.raises(DatasetError, match="empty"):
        train(empty, tmp_path / "r4", _config(), TINY_MODEL)
    with pytest.raises(InputError, match="random"):
        train(load_dataset(data), tmp_path / "r5", _config(background="random"), TINY_MODEL)


def _load_unchecked(root):
    from nerftwin.scene.dataset import _load, background_colour

    return _load(root, background_colour("white"))


def test_masks_restrict_the_loss_or_become_alpha(data, tmp_path):
    dataset = load_dataset(data)
    dataset.mask_paths = [data / "gt" / "masks" / p.name for p in dataset.image_paths]
    frame = make_frame(dataset.cameras.c2w, dataset.scene_box)
    index = dataset.split("train")
    pool = build_ray_pool(dataset, index, frame, mask_mode="loss")
    n_mask = sum(int(dataset.mask(int(i)).sum()) for i in index)
    assert len(pool) == n_mask and 0 < n_mask < len(index) * 16 * 16
    alpha = build_ray_pool(dataset, index, frame, mask_mode="alpha")
    assert len(alpha) == len(index) * 16 * 16 and set(np.unique(alpha.alpha.numpy())) == {0.0, 1.0}
    black = alpha.target(torch.arange(len(alpha)), torch.zeros(len(alpha), 3))
    assert float(black[alpha.alpha == 0].abs().max()) == 0.0  # outside the mask: the background colour
    result = train(dataset, tmp_path / "run", _config(max_steps=3, background="random", mask_mode="alpha"), TINY_MODEL)
    assert result.step == 3


def test_learning_rate_and_device():
    c = TrainConfig(lr=5e-4, lr_decay_steps=1000, lr_decay_factor=0.1)
    assert (
        learning_rate(c, 0) == 5e-4
        and np.isclose(learning_rate(c, 1000), 5e-5)
        and np.isclose(learning_rate(c, 500), 5e-4 * 0.1**0.5)
    )
    assert torch_device("cpu").type == "cpu"
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="CUDA"):
            torch_device("cuda")
    with pytest.raises(InputError):
        TrainConfig(background="grey")
    with pytest.raises(InputError):
        TrainConfig(max_seconds=-1)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_trains_on_cuda_with_the_same_code(data, tmp_path):
    result = train(load_dataset(data), tmp_path / "gpu", _config(device="cuda", max_steps=4), TINY_MODEL)
    assert result.step == 4 and load_checkpoint(tmp_path / "gpu", "cuda").device.type == "cuda"


def test_unbounded_capture_is_contracted_and_renders(data, tmp_path):
    from nerftwin.render.renderer import render_camera

    dataset = load_dataset(data)
    dataset.scene_box = None  # no box: one is found (train.bounds), and the rest is contracted when asked,
    train(
        dataset, tmp_path / "run", _config(max_steps=3, contraction="linf"), TINY_MODEL
    )  # sampled linearly then in disparity
    ckpt = load_checkpoint(tmp_path / "run")
    assert ckpt.frame.contraction == "linf" and ckpt.frame.spacing == "piecewise"
    out = render_camera(ckpt.model, ckpt.frame, ckpt.cameras, 0, ckpt.render_background())
    assert np.isfinite(out["rgb"]).all() and np.isfinite(out["depth"]).all()


def test_learned_background_is_trained_and_used_for_rendering(data, tmp_path):
    train(load_dataset(data), tmp_path / "run", _config(max_steps=4, background="learned"), TINY_MODEL)
    ckpt = load_checkpoint(tmp_path / "run")
    learned = torch.sigmoid(ckpt.model.background_logit.detach())
    assert not torch.allclose(learned, torch.full((3,), 0.5))  # it moved from its initial grey
    assert torch.equal(ckpt.render_background(), learned)


def test_training_leaves_no_pool_behind(data, tmp_path):
    """The pool, model and optimiser sit in reference cycles: ``train`` frees them before it returns, so an
    evaluation that follows in the same process does not carry them (fox: 0.8 GB)."""
    dataset = load_dataset(data)
    gc.collect()
    gc.disable()  # only train's own collection may free them
    try:
        train(dataset, tmp_path / "run", _config(max_steps=2, model="fast"))
        left = [o for o in gc.get_objects() if isinstance(o, RayPool)]
    finally:
        gc.enable()
    assert left == []


def test_a_growth_the_budget_cannot_follow_is_skipped(data, tmp_path):
    """With a time budget, a grid growth is skipped when fewer than ``growth_min_steps`` steps are expected after
    it (here: always, or never); without one, the schedule is kept whatever the setting."""
    from nerftwin.train.trainer import steps_after_growth

    fast = {"resolution_start": 12, "resolution": 24, "upsample_steps": (4,)}
    shapes = {}
    for name, seconds, least in (("skip", 1e6, 10**9), ("grow", 1e6, 0), ("no_budget", 0.0, 10**9)):
        config = _config(model="fast", max_steps=6, batch_size=256, max_seconds=seconds, growth_min_steps=least)
        train(load_dataset(data), tmp_path / name, config, dict(fast))
        shapes[name] = int(load_checkpoint(tmp_path / name).model.grid.shape.max())
    assert shapes == {"skip": 12, "grow": 24, "no_budget": 24}
    assert steps_after_growth(10.0, 0.2, 4.0) == pytest.approx(25.0)  # 10 s at 0.4 s a step once grown ×4 (√4 = 2)
    assert steps_after_growth(-1.0, 0.2, 4.0) == 0.0
    with pytest.raises(InputError):
        TrainConfig(growth_min_steps=-1)
