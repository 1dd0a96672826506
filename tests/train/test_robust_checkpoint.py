"""Untrusted and damaged checkpoints, absurd export options, and a full disk while saving: each is
refused with one line, nothing runs that a file told it to, and the previous good checkpoint is kept."""

import errno
import shutil

import pytest
import torch
from robust_helpers import TINY_MODEL, assert_clean_error, assert_no_result, flip_tensor_byte, run_cli

from nerftwin.errors import CheckpointError
from nerftwin.io.runfile import CHECKSUM_KEY, PREVIOUS_NAME, payload_digest
from nerftwin.scene.dataset import load_dataset
from nerftwin.synthetic import write_synthetic
from nerftwin.train.checkpoint import CheckpointFallbackWarning, load_checkpoint
from nerftwin.train.trainer import TrainConfig, train


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A run folder with checkpoints at steps 2 (checkpoint.prev.pt) and 4 (checkpoint.pt)."""
    torch.set_num_threads(1)
    data = write_synthetic("object", tmp_path_factory.mktemp("object"), size=12, views=6, supersample=1).root
    run = tmp_path_factory.mktemp("run")
    train(
        load_dataset(data), run, TrainConfig(max_steps=4, batch_size=32, device="cpu", checkpoint_every=2), TINY_MODEL
    )
    return run


@pytest.fixture
def run(trained, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(trained, copy)
    return copy


def test_checksum_is_stored_and_previous_kept(run):
    payload = torch.load(run / "checkpoint.pt", weights_only=True)
    assert payload[CHECKSUM_KEY] == payload_digest(payload) and len(payload[CHECKSUM_KEY]) == 64
    assert load_checkpoint(run / "checkpoint.pt").step == 4 and load_checkpoint(run / PREVIOUS_NAME).step == 2


def test_pickle_that_would_run_code_is_refused(run, tmp_path):
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))  # unpickling this creates the marker file

    (run / PREVIOUS_NAME).unlink()
    torch.save({"format": "nerftwin-checkpoint", "version": 1, "model_state": Payload()}, run / "checkpoint.pt")
    result = run_cli("export", "grid", run, "--resolution", "8", "-o", tmp_path / "density.npz")
    assert_clean_error(result, run / "checkpoint.pt", hint="refused")
    assert not marker.exists()
    assert_no_result(tmp_path, "density.npz")


def test_corrupt_checkpoint_without_a_previous_one(run, tmp_path):
    (run / PREVIOUS_NAME).unlink()
    flip_tensor_byte(run / "checkpoint.pt")  # one flipped byte inside the tensor data
    result = run_cli("export", "grid", run, "--resolution", "8", "-o", tmp_path / "density.npz")
    assert_clean_error(result, run / "checkpoint.pt", "SHA-256", hint="restore it")
    assert_no_result(tmp_path, "density.npz")


def test_corrupt_checkpoint_falls_back_to_the_previous_one(run, tmp_path):
    (run / "checkpoint.pt").write_bytes((run / "checkpoint.pt").read_bytes()[:5000])  # truncated copy
    with pytest.warns(CheckpointFallbackWarning, match="step 2"):
        assert load_checkpoint(run).step == 2
    result = run_cli("export", "grid", run, "--resolution", "8", "-o", tmp_path / "density.npz")
    assert result.code == 0, result.stderr
    assert (
        "warning:" in result.stderr and "previous checkpoint" in result.stderr and (tmp_path / "density.npz").is_file()
    )


def test_checkpoint_with_the_wrong_layout(run):
    payload = torch.load(run / "checkpoint.pt", weights_only=True)
    payload["step"] = "four"
    payload[CHECKSUM_KEY] = payload_digest(payload)  # a consistent file whose contents are of the wrong kind
    torch.save(payload, run / "x.pt")
    with pytest.raises(CheckpointError, match="'step' is a str"):
        load_checkpoint(run / "x.pt")
    result = run_cli("eval", run / "x.pt", "--no-images")
    assert_clean_error(result, run / "x.pt", hint="retrain")


@pytest.mark.parametrize(
    "option, value", [("--resolution", "0"), ("--resolution", "100000"), ("--bbox", "0.1,0,0,-0.1,0.1,0.1")]
)
def test_absurd_export_grid_options(run, tmp_path, option, value):
    result = run_cli("export", "grid", run, option, value, "-o", tmp_path / "density.npz")
    assert_clean_error(result, option)
    assert_no_result(tmp_path, "density.npz")


def test_absurd_export_cloud_memory_limit(run, tmp_path):
    result = run_cli("export", "cloud", run, "--max-memory", "0.1", "-o", tmp_path / "cloud.ply")
    assert_clean_error(result, "--max-memory", hint="give more")
    assert_no_result(tmp_path, "cloud.ply")


def test_disk_full_while_saving_a_checkpoint_keeps_the_last_one(run, monkeypatch):
    import nerftwin.io.runfile as runfile

    before = (run / "checkpoint.pt").read_bytes()
    real_save = torch.save

    def full_disk(obj, f, *args, **kwargs):
        real_save(obj, f, *args, **kwargs)
        with open(f, "r+b") as handle:
            handle.truncate(1000)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(runfile.torch, "save", full_disk)
    tiny = [f"--model-option={k}={v}" for k, v in TINY_MODEL.items()]
    ckpt = load_checkpoint(run)
    result = run_cli("train", ckpt.data_root, "-o", run, "--resume", "--max-steps", "6", "--device", "cpu", *tiny)
    assert_clean_error(result, run / "checkpoint.pt", hint="free disk space")
    assert (run / "checkpoint.pt").read_bytes() == before  # the good checkpoint is untouched
    assert not [p.name for p in run.iterdir() if ".tmp" in p.name]
    monkeypatch.undo()
    assert load_checkpoint(run).step == 4
