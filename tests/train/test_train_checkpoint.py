"""The checkpoint: a self-contained round trip, density in world units, clear errors for bad files."""

import numpy as np
import pytest
import torch
from engine_fixtures import TINY_MODEL, one_thread, tiny_object  # noqa: F401 (autouse fixture)

from nerftwin.errors import CheckpointError
from nerftwin.io.runfile import CHECKPOINT_VERSION
from nerftwin.render.renderer import render_camera
from nerftwin.scene.dataset import load_dataset
from nerftwin.train.checkpoint import load_checkpoint
from nerftwin.train.trainer import TrainConfig, train


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    data = tiny_object(tmp_path_factory.mktemp("object"))
    out = tmp_path_factory.mktemp("run")
    train(load_dataset(data), out, TrainConfig(max_steps=4, batch_size=64, device="cpu"), TINY_MODEL)
    return out


def test_round_trip_is_self_contained(run, tmp_path):
    ckpt = load_checkpoint(run)
    moved = tmp_path / "elsewhere.pt"
    moved.write_bytes((run / "checkpoint.pt").read_bytes())
    again = load_checkpoint(moved)  # no data set, no config.json needed
    assert again.step == 4 and again.model_name == "vanilla" and again.image_names == ckpt.image_names
    assert np.allclose(again.frame.world_to_model, ckpt.frame.world_to_model)
    assert np.allclose(again.cameras.c2w, ckpt.cameras.c2w) and set(again.splits) == {"train", "val", "test"}
    a = render_camera(ckpt.model, ckpt.frame, ckpt.cameras, 0, ckpt.render_background())
    b = render_camera(again.model, again.frame, again.cameras, 0, again.render_background())
    assert np.array_equal(a["rgb"], b["rgb"]) and np.array_equal(a["depth"], b["depth"])  # deterministic renders


def test_density_world_scales_by_the_frame(run):
    ckpt = load_checkpoint(run)
    points = np.array([[0.0, 0.0, 0.0], [0.1, -0.05, 0.02]])
    model_points = torch.as_tensor(ckpt.frame.points_to_model(points), dtype=torch.float32)
    with torch.no_grad():
        sigma_model = ckpt.model.field.density(model_points).numpy()
    assert ckpt.frame.scale == pytest.approx(1 / 0.3)
    assert np.allclose(ckpt.density_world(points), sigma_model * ckpt.frame.scale, rtol=1e-6)


def test_corrupt_truncated_foreign_and_other_version(run, tmp_path):
    good = (run / "checkpoint.pt").read_bytes()
    (tmp_path / "garbage.pt").write_bytes(b"not a checkpoint at all")
    (tmp_path / "truncated.pt").write_bytes(good[: len(good) // 2])
    torch.save({"weights": torch.zeros(3)}, tmp_path / "foreign.pt")
    payload = torch.load(run / "checkpoint.pt", weights_only=True)
    payload["version"] = CHECKPOINT_VERSION + 1
    torch.save(payload, tmp_path / "future.pt")
    payload["version"] = CHECKPOINT_VERSION
    payload["model_state"].pop("fine.rgb_head.weight")
    torch.save(payload, tmp_path / "incomplete.pt")
    for name, match in [
        ("garbage", "corrupt"),
        ("truncated", "corrupt"),
        ("foreign", "not a nerftwin"),
        ("future", "version"),
        ("incomplete", "incomplete"),
    ]:
        with pytest.raises(CheckpointError, match=match):
            load_checkpoint(tmp_path / f"{name}.pt")
    with pytest.raises(CheckpointError, match="train first"):
        load_checkpoint(tmp_path / "nothing")


def test_no_arbitrary_objects_are_unpickled(tmp_path):
    class Evil:
        def __reduce__(self):
            return (print, ("unpickled!",))

    torch.save({"format": "nerftwin-checkpoint", "version": 1, "x": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "evil.pt")
