"""Killing `nerftwin run` during training and running it again resumes the training, not restarts it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from robust_helpers import run_cli

from nerftwin.synthetic import write_synthetic

STEPS = 40
EVERY = 10


def _run_args(capture: Path, out: Path) -> list[str]:
    """``nerftwin run``'s arguments, training only."""
    return [
        "run",
        str(capture),
        "-o",
        str(out),
        "--until",
        "train",
        "--train-steps",
        str(STEPS),
        "--checkpoint-every",
        str(EVERY),
        "--device",
        "cpu",
        "--no-report",
    ]


def _logged_steps(out: Path) -> list[int]:
    return [
        json.loads(line)["step"] for line in (out / "run" / "train_log.jsonl").read_text().splitlines() if line.strip()
    ]


@pytest.mark.slow(20)
def test_killed_run_resumes_training(tmp_path: Path) -> None:
    """SIGKILL: nothing of the run's own runs after it (SIGINT's checkpoint and exit 130: test_robust_interrupt)."""
    capture = tmp_path / "capture"
    write_synthetic("tabletop", capture, size=32, views=12, texture=True)
    out = tmp_path / "out"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    process = subprocess.Popen(
        [sys.executable, "-m", "nerftwin.cli", *_run_args(capture, out)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    checkpoint = out / "run" / "checkpoint.pt"
    deadline = time.monotonic() + 600
    while not checkpoint.is_file() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert process.poll() is None, (
        f"the run ended before its first checkpoint: {process.stderr.read() if process.stderr else ''}"
    )
    process.send_signal(signal.SIGKILL)
    process.communicate(timeout=300)
    assert process.returncode == -signal.SIGKILL
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["stages"]["train"]["status"] == "running"  # not marked done
    steps_before = max(_logged_steps(out))
    assert 0 < steps_before < STEPS

    again = run_cli(*_run_args(capture, out))  # in-process: the same entry point, without a child's imports
    assert again.returncode == 0, again.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    train = manifest["stages"]["train"]
    assert train["status"] == "done" and train["summary"]["resumed"] is True and train["summary"]["steps"] == STEPS
    steps = _logged_steps(out)
    assert steps == sorted(steps) and len(steps) == len(set(steps)), "the log restarted instead of continuing"
    assert steps[-1] == STEPS
