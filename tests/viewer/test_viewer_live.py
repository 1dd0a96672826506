"""`nerftwin train --view`: a viser server on 127.0.0.1 while training runs, showing the current
render of the chosen training camera (equal to an independent render of the model at that step),
refreshed every N steps and when another camera is chosen, and stopped when training ends or fails."""

from __future__ import annotations

import json
import re
import socket
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner
from viewer_helpers import listeners

from nerftwin.cli import app
from nerftwin.errors import InputError, NotAvailableError
from nerftwin.render.renderer import render_camera
from nerftwin.scene.dataset import load_dataset
from nerftwin.synthetic import write_synthetic
from nerftwin.train.checkpoint import load_checkpoint
from nerftwin.train.trainer import TrainConfig, train
from nerftwin.viewer.live import LiveViewConfig, preview_camera

TINY_MODEL = {
    "n_layers": 2,
    "width": 32,
    "skip_layer": 0,
    "view_width": 16,
    "n_coarse": 8,
    "n_fine": 8,
    "pos_freqs": 4,
    "dir_freqs": 2,
}
OPTIONS = ["--model", "vanilla", "--batch-size", "64", "--device", "cpu"] + [
    a for k, v in TINY_MODEL.items() for a in ("--model-option", f"{k}={v}")
]


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py: one torch thread


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    """The synthetic object scene: 16 views of 16×16 pixels (14 train, 2 held out)."""
    root = tmp_path_factory.mktemp("object")
    write_synthetic("object", root, size=16, views=16, supersample=1)
    return root


def _config(**kw) -> TrainConfig:
    return TrainConfig(
        **{
            "max_steps": 20,
            "batch_size": 64,
            "lr": 5e-3,
            "checkpoint_every": 1000,
            "log_every": 5,
            "device": "cpu",
            **kw,
        }
    )


def _assert_stopped(port: int) -> None:
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=2).close()


def _reference(model, frame, cameras, index: int, background, side: int) -> np.ndarray:
    """(side, side, 3) float render of camera ``index`` scaled to ``side`` pixels, computed here."""
    view = cameras[np.array([index])].scaled(side / int(cameras.width[index]))
    assert int(view.width[0]) == int(view.height[0]) == side
    return render_camera(model, frame, view, 0, background)["rgb"]


def test_live_view_shows_the_current_render_during_training(data, tmp_path):
    pytest.importorskip("viser", reason="viser is not installed (pip install 'nerftwin[viewer]')")
    from nerftwin.viewer.live import start_live_view

    dataset = load_dataset(data)
    train_index = dataset.split("train")
    live = start_live_view(dataset, LiveViewConfig(port=0, every=5, max_side=12, camera=2))
    seen: dict[str, object] = {"changed": [], "http": None}

    def on_state(step, metrics, state):
        before = live.image.image
        live.on_state(step, metrics, state)
        if live.image.image is not before:  # a new render was shown: it is the model's view right now
            seen["changed"].append(step)
            index = int(train_index[live.chosen])
            expected = _reference(state.model, state.frame, state.cameras, index, state.render_background(), 12)
            assert live.image.image.shape == (12, 12, 3) and live.image.image.dtype == np.uint8
            np.testing.assert_allclose(live.image.image / 255.0, expected, atol=0.5 / 255 + 1e-4)
            assert live.frustums[live.chosen].image is live.image.image
            assert live.truth.image.shape == (12, 12, 3)
        if step == 8:  # as if a browser chose camera 5 in the dropdown (viser calls on_update the same way)
            live.camera.value = live.labels[5]
        if step == 10:
            with urllib.request.urlopen(live.url, timeout=20) as response:
                seen["http"] = (response.status, b"<html" in response.read().lower())
            assert "**step** 10 / 20" in live.text.content and "PSNR" in live.text.content

    try:
        assert live.host == "127.0.0.1" and live.port > 0 and live.url == f"http://127.0.0.1:{live.port}"
        if Path("/proc/net/tcp").is_file():
            assert listeners(live.port) == ["0100007F"]  # 127.0.0.1 only
        assert len(live.frustums) == len(train_index) == 14
        train(dataset, tmp_path / "live", _config(), TINY_MODEL, on_state=on_state)
    finally:
        live.stop()
    _assert_stopped(live.port)
    assert seen["http"] == (200, True)
    # first step, every 5 steps, the step after the camera changed (9), the last step
    assert seen["changed"] == [1, 5, 9, 10, 15, 20]
    assert live.rendered == [
        (1, int(train_index[2])),
        (5, int(train_index[2])),
        (9, int(train_index[5])),
        (10, int(train_index[5])),
        (15, int(train_index[5])),
        (20, int(train_index[5])),
    ]
    # the last render equals a render of the saved checkpoint (loaded from disk, step 20)
    ckpt = load_checkpoint(tmp_path / "live")
    assert ckpt.step == 20
    final = _reference(ckpt.model, ckpt.frame, ckpt.cameras, int(train_index[5]), ckpt.render_background(), 12)
    np.testing.assert_allclose(live.image.image / 255.0, final, atol=0.5 / 255 + 1e-4)
    assert live.image.image.std() > 0  # an image of the scene, not a flat placeholder
    # rendering between steps leaves training untouched: same weights as a run without the view
    train(load_dataset(data), tmp_path / "plain", _config(), TINY_MODEL)
    plain = load_checkpoint(tmp_path / "plain").model.state_dict()
    assert all(torch.equal(value, plain[key]) for key, value in ckpt.model.state_dict().items())


def test_preview_camera_scales_down_only(data):
    cameras = load_dataset(data).cameras
    small = preview_camera(cameras, 3, 8)
    assert len(small) == 1 and (int(small.width[0]), int(small.height[0])) == (8, 8)
    np.testing.assert_allclose(small.fx, cameras.fx[3] / 2)
    np.testing.assert_allclose(small.c2w[0], cameras.c2w[3])
    same = preview_camera(cameras, 3, 64)
    assert (int(same.width[0]), int(same.fx[0])) == (16, int(cameras.fx[3]))


def test_cli_train_view_serves_and_stops(data, tmp_path, monkeypatch):
    pytest.importorskip("viser", reason="viser is not installed (pip install 'nerftwin[viewer]')")
    import nerftwin.viewer.live as live_module

    started = []
    real_start = live_module.start_live_view

    def recording_start(*args, **kwargs):
        started.append(real_start(*args, **kwargs))
        return started[-1]

    monkeypatch.setattr(live_module, "start_live_view", recording_start)
    run = tmp_path / "run"
    result = CliRunner().invoke(
        app,
        [
            "train",
            str(data),
            "-o",
            str(run),
            "--max-steps",
            "6",
            "--view",
            "--view-port",
            "0",
            "--view-every",
            "4",
            "--view-side",
            "8",
            *OPTIONS,
        ],
    )
    assert result.exit_code == 0, result.output
    url = re.search(r"live view of training at (http://\S+)", result.output)
    (live,) = started
    assert url and url.group(1) == f"http://127.0.0.1:{live.port}"
    assert [step for step, _ in live.rendered] == [1, 4, 6] and live.image.image.shape == (8, 8, 3)
    assert json.loads((run / "config.json").read_text())["step"] == 6
    _assert_stopped(live.port)
    # a training error after the server started (the run exists; no --overwrite) still stops it
    result = CliRunner().invoke(
        app, ["train", str(data), "-o", str(run), "--max-steps", "6", "--view", "--view-port", "0", *OPTIONS]
    )
    assert (
        result.exit_code != 0
        and isinstance(result.exception, InputError)
        and "already holds a checkpoint" in str(result.exception)
    )
    assert len(started) == 2 and started[1].rendered == []
    _assert_stopped(started[1].port)


def test_view_errors_come_before_training(data, tmp_path, monkeypatch):
    with pytest.raises(InputError, match="every"):
        LiveViewConfig(every=0)
    with pytest.raises(InputError, match="port"):
        LiveViewConfig(port=70000)
    result = CliRunner().invoke(
        app, ["train", str(data), "-o", str(tmp_path / "r0"), "--view", "--view-every", "0", *OPTIONS]
    )
    assert isinstance(result.exception, InputError) and not (tmp_path / "r0").exists()
    monkeypatch.setitem(sys.modules, "viser", None)  # import viser now raises ImportError
    result = CliRunner().invoke(app, ["train", str(data), "-o", str(tmp_path / "r1"), "--view", *OPTIONS])
    assert isinstance(result.exception, NotAvailableError) and "pip install 'nerftwin[viewer]'" in str(result.exception)
    assert not (tmp_path / "r1").exists()


def test_start_live_view_refuses_a_camera_out_of_range(data):
    pytest.importorskip("viser", reason="viser is not installed (pip install 'nerftwin[viewer]')")
    from nerftwin.viewer.live import start_live_view

    with pytest.raises(InputError, match="out of range"):
        start_live_view(load_dataset(data), LiveViewConfig(port=0, camera=14))
