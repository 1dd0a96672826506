"""``nerftwin batch`` on a local Ray session: a bad capture fails alone, a killed job reruns and resumes."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest
from robust_helpers import run_cli
from typer.testing import CliRunner

from nerftwin.batch.jobs import JOB_FILE, SUMMARY_FILE, capture_name, error_text, job_names, read_figures
from nerftwin.cli import app, split_batch_args
from nerftwin.errors import InputError
from nerftwin.synthetic import write_synthetic

# tiny runs: 12 training steps of the fast model (1-2 s a step on a busy 2-core machine), no meshes; a
# wide DBSCAN radius so the barely trained part still makes one object
RUN_ARGS = [
    "--preset",
    "object",
    "--background",
    "white",
    "--train-steps",
    "30",
    "--until",
    "isolate",
    "--num-points",
    "4000",
    "--eps",
    "0.05",
    "--min-points",
    "3",
    "--device",
    "cpu",
    "--seed",
    "0",
]


# -------------------------------------------------------------------------------- no Ray needed
def test_split_batch_args_separates_captures_from_run_options():
    captures, run_args = split_batch_args(
        ["a.mp4", "--train-steps", "200", "b", "--masks", "--preset=object", "--eps", "-0.5", "c/transforms.json"]
    )
    assert captures == ["a.mp4", "b", "c/transforms.json"]
    assert run_args == ["--train-steps", "200", "--masks", "--preset=object", "--eps", "-0.5"]
    for bad in (["a", "-o", "x"], ["a", "--no-such-option", "1"], ["a", "--train-steps"]):
        with pytest.raises(Exception):
            split_batch_args(bad)


def test_capture_names_and_errors(tmp_path):
    (tmp_path / "scan").mkdir()
    (tmp_path / "scan" / "transforms.json").write_text("{}")
    (tmp_path / "v.mp4").write_bytes(b"")
    assert capture_name(tmp_path / "scan") == "scan"
    assert capture_name(tmp_path / "scan" / "transforms.json") == "scan"
    assert capture_name(tmp_path / "v.mp4") == "v"
    with pytest.raises(InputError, match="both write"):
        job_names([str(tmp_path / "scan"), str(tmp_path / "scan" / "transforms.json")])
    with pytest.raises(InputError):
        job_names([])
    assert error_text("stage 1\nerror: it broke; do X\n") == "it broke; do X"
    assert error_text("Traceback\nSegfault\n") == "Segfault"


# ------------------------------------------------------------------------------- with local Ray
@pytest.fixture(scope="module")
def ray_session():
    ray = pytest.importorskip("ray", reason="Ray is an optional extra (pip install 'nerftwin[scale]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    root = tmp_path_factory.mktemp("captures")
    write_synthetic("object", root / "part", size=32, views=12, supersample=1)
    write_synthetic("object", root / "part2", size=28, views=10, supersample=1)
    write_synthetic("object", root / "corrupt", size=32, views=12, supersample=1)
    for image in (root / "corrupt" / "images").iterdir():
        image.write_bytes(b"\x89PNG\r\n\x1a\n truncated")  # a capture whose images are damaged
    return root


def _run_alone(captures: list[Path], outs: list[Path]) -> list[dict]:
    """`nerftwin run` on each capture without Ray: in-process, on one thread, as a Ray task with one CPU runs it."""
    for capture, out in zip(captures, outs):
        done = run_cli("run", capture, "-o", out, *RUN_ARGS)
        assert done.returncode == 0, done.stderr[-2000:]
    return [read_figures(o) for o in outs]


def _kill_after_training(run_dir: Path, record: dict) -> None:
    """SIGKILL the job's `nerftwin run` process once its training is done (its eval / cloud / isolate are left)."""
    deadline = time.time() + 600  # a slow or loaded machine: the job itself trains for seconds
    while time.time() < deadline:
        try:
            manifest = json.loads((run_dir / "manifest.json").read_text())
            attempts = json.loads((run_dir / JOB_FILE).read_text())["attempts"]
        except (OSError, ValueError, KeyError):
            time.sleep(0.05)
            continue
        if manifest["stages"].get("train", {}).get("status") == "done":
            pid = attempts[-1]["pid"]
            record["checkpoint_mtime"] = (run_dir / "run" / "checkpoint.pt").stat().st_mtime_ns
            os.kill(pid, signal.SIGKILL)  # the subprocess this batch started for the job (its pid from batch_job.json)
            record["pid"] = pid
            return
        time.sleep(0.05)


@pytest.mark.slow(60)
def test_batch_finishes_good_captures_reports_the_bad_one_and_resumes_a_killed_job(ray_session, captures, tmp_path):
    out = tmp_path / "batch"
    killed: dict = {}
    killer = threading.Thread(target=_kill_after_training, args=(out / "part", killed), daemon=True)
    killer.start()
    result = CliRunner().invoke(
        app,
        [
            "batch",
            str(captures / "part"),
            str(captures / "corrupt"),
            str(captures / "part2"),
            "-o",
            str(out),
            *RUN_ARGS,
            "--max-retries",
            "2",
        ],
    )
    killer.join(timeout=5)
    assert result.exit_code == 1, result.output
    assert "corrupt" in result.output and "1 failed" in result.output

    summary = json.loads((out / SUMMARY_FILE).read_text())
    jobs = {job["name"]: job for job in summary["jobs"]}
    assert [job["name"] for job in summary["jobs"]] == ["part", "corrupt", "part2"]
    assert summary["n_done"] == 2 and summary["failed"] == ["corrupt"]
    bad = jobs["corrupt"]
    assert (
        bad["status"] == "failed" and bad["attempts"] == 1 and bad["returncode"] == 1
    )  # a nerftwin error: not retried
    assert bad["error"] and "Traceback" not in bad["error"]

    # the killed job was rerun and resumed: its checkpoint from the first attempt was not trained again
    assert killed.get("pid"), "the job finished before it could be killed"
    part = jobs["part"]
    assert part["status"] == "done" and part["attempts"] == 2, part
    assert (out / "part" / "run" / "checkpoint.pt").stat().st_mtime_ns == killed["checkpoint_mtime"]
    attempts = json.loads((out / "part" / JOB_FILE).read_text())["attempts"]
    assert attempts[0]["returncode"] == -signal.SIGKILL and attempts[1]["returncode"] == 0
    assert jobs["part2"]["status"] == "done" and jobs["part2"]["attempts"] == 1, jobs["part2"]

    # the same figures as running each capture alone
    names = ["part", "part2"]
    for name, alone in zip(names, _run_alone([captures / n for n in names], [tmp_path / "alone" / n for n in names])):
        figures = jobs[name]["figures"]
        assert figures["psnr"] == pytest.approx(alone["psnr"], abs=1e-9), name
        assert figures["n_objects"] == alone["n_objects"] >= 1, name
        assert figures["stages"] == alone["stages"]
