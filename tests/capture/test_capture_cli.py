"""`nerftwin frames` and `nerftwin masks` from the command line: outputs, one-line errors, exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from capture_testdata import render_tabletop
from robust_helpers import CliResult, run_cli

from nerftwin.io.video import write_video


def _nerftwin(*args: str) -> CliResult:
    return run_cli(*args, columns=200)


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return write_video(tmp_path_factory.mktemp("cli") / "tabletop.mp4", render_tabletop(12, 64), fps=12.0)


def test_frames_then_masks(video, tmp_path):
    data = tmp_path / "data"
    run = _nerftwin("frames", str(video), "-o", str(data), "--num-frames", "6")
    assert run.returncode == 0, run.stderr
    document = json.loads((data / "frames.json").read_text())
    assert len(document["frames"]) == 6
    assert len(list((data / "images").glob("frame_*.png"))) == sum(f["kept"] for f in document["frames"])
    run = _nerftwin("masks", str(data), "--dilate", "1", "--background", "white")
    assert run.returncode == 0, run.stderr
    assert "HSV range (auto)" in run.stdout
    assert len(list((data / "masks").glob("*.png"))) == len(list((data / "masked").glob("*.png"))) > 0
    assert (data / "masks.json").is_file()


@pytest.mark.parametrize("content", [b"", b"definitely not a video\n" * 40])
def test_frames_bad_input_one_line_error(tmp_path, content):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(content)
    run = _nerftwin("frames", str(bad), "-o", str(tmp_path / "data"))
    assert run.returncode == 1
    errors = [line for line in run.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in run.stderr
    assert not (tmp_path / "data" / "frames.json").exists()


def test_frames_missing_path_and_nothing_usable(tmp_path):
    run = _nerftwin("frames", str(tmp_path / "nope.mp4"), "-o", str(tmp_path / "data"))
    assert run.returncode == 1 and "not found" in run.stderr
    dark = write_video(tmp_path / "dark.mp4", [np.zeros((32, 32, 3), np.uint8)] * 4, fps=8.0)
    run = _nerftwin("frames", str(dark), "-o", str(tmp_path / "data"))
    assert run.returncode == 1 and "no usable frame" in run.stderr
    assert not (tmp_path / "data" / "frames.json").exists()


def test_masks_usage_errors(tmp_path):
    run = _nerftwin("masks", str(tmp_path), "--hsv-lower", "66,24,141")
    assert run.returncode == 2
    run = _nerftwin("masks", str(tmp_path), "--hsv-lower", "200,0,0", "--hsv-upper", "10,10,10")
    assert run.returncode == 1 and "0–179" in run.stderr
