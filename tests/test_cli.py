"""The command line as a user meets it: help, version, exit codes, one-line errors."""

import json
import subprocess
import sys

from nerftwin import __version__

STAGES = [
    "frames",
    "masks",
    "poses",
    "scale",
    "train",
    "eval",
    "render",
    "export",
    "isolate",
    "remove",
    "compare",
    "plan",
    "run",
    "demo",
    "report",
    "view",
    "synth",
    "info",
]


def nerftwin(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "nerftwin.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={"COLUMNS": "200", "PATH": ""},
    )


def test_help_lists_every_stage_and_version():
    result = nerftwin("--help")
    assert result.returncode == 0
    listed = {line.split()[1] for line in result.stdout.splitlines() if line.startswith("│ ") and len(line.split()) > 1}
    assert set(STAGES) <= listed, set(STAGES) - listed
    version = nerftwin("--version")
    assert version.returncode == 0 and version.stdout.strip() == f"nerftwin {__version__}"


def test_errors_are_one_line_and_verbose_shows_the_traceback(tmp_path):
    result = nerftwin("info", str(tmp_path / "missing"))
    assert result.returncode == 1
    assert result.stderr.strip().count("\n") == 0 and result.stderr.startswith("error:")
    assert "Traceback" not in result.stderr
    verbose = nerftwin("--verbose", "info", str(tmp_path / "missing"))
    assert verbose.returncode == 1 and "Traceback" in verbose.stderr


def test_synth_then_info(tmp_path):
    result = nerftwin("synth", "object", "-o", str(tmp_path / "obj"), "--size", "24", "--views", "5")
    assert result.returncode == 0, result.stderr
    assert "wrote 5 views" in result.stdout
    info = nerftwin("info", str(tmp_path / "obj"), "--json")
    assert info.returncode == 0
    summary = json.loads(info.stdout)
    assert summary["n_images"] == 5 and summary["metric"] is True and summary["splits"]["test"] == 1
    bad = nerftwin("synth", "castle", "-o", str(tmp_path / "c"))
    assert bad.returncode == 1 and "unknown synthetic scene" in bad.stderr
    assert not (tmp_path / "c" / "transforms.json").exists()


def test_run_shows_the_running_stage_time_left_not_the_stage_count():
    from rich.progress import Progress, ProgressSample

    from nerftwin.cli import _StageTimeLeft

    column = _StageTimeLeft()
    with Progress(column, disable=True) as progress:
        overall = progress.add_task("stages", total=8, completed=2, time_left=False)
        current = progress.add_task("training", total=100, completed=10)
        tasks = {t.id: t for t in progress.tasks}
        # Progress samples (time, steps done since the last one): 10 steps in 10 s, 90 to go → 1:30 left.
        tasks[current]._progress.extend([ProgressSample(0.0, 0), ProgressSample(10.0, 10)])
        tasks[overall]._progress.extend([ProgressSample(0.0, 0), ProgressSample(10.0, 2)])
        assert str(column.render(tasks[current])) == "0:01:30"
        assert str(column.render(tasks[overall])) == ""
