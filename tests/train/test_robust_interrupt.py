"""Killing `nerftwin train` mid-way (SIGINT and SIGKILL) and resuming it: the checkpoint left behind
is whole (its SHA-256 checks), `--resume` continues from its step instead of starting again, and the
resumed run ends bit for bit where an uninterrupted run ends (CPU, one thread)."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch
from robust_helpers import TINY_MODEL, CliResult, flip_tensor_byte, run_cli

from nerftwin.io.runfile import CHECKSUM_KEY, payload_digest
from nerftwin.scene.dataset import load_dataset
from nerftwin.synthetic import write_synthetic
from nerftwin.train.checkpoint import load_checkpoint
from nerftwin.train.trainer import TrainConfig, train

ARGS = [
    "--model",
    "vanilla",
    "--batch-size",
    "32",
    "--device",
    "cpu",
    "--log-every",
    "1",
    "--seed",
    "3",
    "--background",
    "white",
    *[f"--model-option={k}={v}" for k, v in TINY_MODEL.items()],
]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "COLUMNS": "100"}


TARGET = 200
"""Every run here ends at this step; the killed runs are stopped well before it."""


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_synthetic("object", tmp_path_factory.mktemp("object"), size=12, views=6, supersample=1).root


@pytest.fixture(scope="module")
def reference(data, tmp_path_factory):
    """Weights of an uninterrupted run of TARGET steps (in-process, one thread)."""
    torch.set_num_threads(1)
    run = tmp_path_factory.mktemp("reference")
    config = TrainConfig(model="vanilla", max_steps=TARGET, batch_size=32, device="cpu", seed=3, checkpoint_every=10**6)
    train(load_dataset(data), run, config, TINY_MODEL)
    return load_checkpoint(run).model.state_dict()


def start_training(data, run, max_steps, every, *extra):
    cmd = [
        sys.executable,
        "-m",
        "nerftwin.cli",
        "train",
        str(data),
        "-o",
        str(run),
        "--max-steps",
        str(max_steps),
        "--checkpoint-every",
        str(every),
        *ARGS,
        *extra,
    ]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)


def wait_for_checkpoint(proc, run, at_least, timeout=120.0):
    """Poll config.json (written after each checkpoint) until its step reaches ``at_least``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        try:
            if json.loads((run / "config.json").read_text())["step"] >= at_least:
                return
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.05)
    proc.kill()
    pytest.fail("no checkpoint appeared in time")


def log_lines(run):
    return (run / "train_log.jsonl").read_text().splitlines()


def resume(data, run, max_steps) -> CliResult:
    """``nerftwin train --resume`` in-process (the same entry point, on one thread, without a child's imports)."""
    return run_cli("train", data, "-o", run, "--resume", "--max-steps", max_steps, *ARGS, columns=100)


def check_resumed(data, run, start, reference):
    assert 0 < start < TARGET
    before = log_lines(run)[:start]
    done = resume(data, run, TARGET)
    assert done.returncode == 0, done.stderr
    lines = log_lines(run)
    steps = [json.loads(line)["step"] for line in lines]
    assert steps == list(range(1, TARGET + 1))  # each step once: continued, not restarted
    assert lines[:start] == before  # the earlier steps' log is kept as it was
    assert json.loads(lines[start])["time"] >= json.loads(lines[start - 1])["time"]  # the clock carried on
    final = load_checkpoint(run)
    assert final.step == TARGET
    assert all(torch.equal(final.model.state_dict()[k], v) for k, v in reference.items())  # = the uninterrupted run
    return done


@pytest.mark.slow(45)  # a child process (torch import, training), then the resume
def test_sigint_checkpoints_the_step_reached_and_resume_continues(data, reference, tmp_path):
    run = tmp_path / "run"
    proc = start_training(data, run, TARGET, every=5)
    wait_for_checkpoint(proc, run, 10)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    ckpt = load_checkpoint(run)
    payload = torch.load(run / "checkpoint.pt", weights_only=True)
    assert payload[CHECKSUM_KEY] == payload_digest(payload)
    last_logged = json.loads(log_lines(run)[-1])["step"]
    assert ckpt.step == last_logged >= 10  # checkpointed where it stopped, between two steps
    check_resumed(data, run, ckpt.step, reference)


@pytest.mark.slow  # a child process (torch import, training), then the resume
def test_sigkill_leaves_a_whole_checkpoint_and_resume_continues(data, reference, tmp_path):
    run = tmp_path / "run"
    proc = start_training(data, run, TARGET, every=5)
    wait_for_checkpoint(proc, run, 15)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    ckpt = load_checkpoint(run)  # verifies the stored SHA-256 and the layout
    assert ckpt.step >= 15 and ckpt.step % 5 == 0
    assert load_checkpoint(run / "checkpoint.prev.pt").step == ckpt.step - 5
    check_resumed(data, run, ckpt.step, reference)


@pytest.mark.slow  # a child process (torch import, training), then the resume
def test_checkpoints_by_time_bound_what_a_kill_loses_and_resume_says_from_where(data, reference, tmp_path):
    run = tmp_path / "run"
    # steps alone would never checkpoint before TARGET; time does, every 0.3 s of training
    proc = start_training(data, run, TARGET, 10**6, "--checkpoint-minutes", "0.005")
    wait_for_checkpoint(proc, run, 15)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    ckpt = load_checkpoint(run)
    last_logged = json.loads(log_lines(run)[-1])["step"]
    assert 15 <= ckpt.step <= last_logged
    lost = json.loads(log_lines(run)[last_logged - 1])["time"] - json.loads(log_lines(run)[ckpt.step - 1])["time"]
    assert lost < 0.3 + 1.0  # at most one interval of training (plus the steps of the last write) lost
    done = check_resumed(data, run, ckpt.step, reference)
    assert f"resumed from checkpoint.pt at step {ckpt.step}" in " ".join((done.stdout + done.stderr).split())


@pytest.mark.slow
def test_resume_from_a_corrupt_checkpoint_uses_the_previous_one(data, reference, tmp_path):
    run = tmp_path / "run"
    torch.set_num_threads(1)
    config = TrainConfig(
        model="vanilla", max_steps=10, batch_size=32, device="cpu", seed=3, checkpoint_every=5, log_every=1
    )
    train(load_dataset(data), run, config, TINY_MODEL)
    flip_tensor_byte(run / "checkpoint.pt", 0xFF)
    done = resume(data, run, TARGET)
    assert done.returncode == 0, done.stderr
    assert "previous checkpoint" in done.stderr and "(step 5)" in done.stderr
    assert [json.loads(line)["step"] for line in log_lines(run)] == list(range(1, TARGET + 1))
    final = load_checkpoint(run)
    assert final.step == TARGET and all(torch.equal(final.model.state_dict()[k], v) for k, v in reference.items())
