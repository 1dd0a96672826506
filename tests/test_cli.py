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
