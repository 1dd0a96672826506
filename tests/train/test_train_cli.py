"""`nerftwin train / eval / render` end to end on a tiny capture, and their one-line errors."""

import json

import pytest
from engine_fixtures import TINY_MODEL, one_thread, tiny_object  # noqa: F401 (autouse fixture)
from robust_helpers import run_cli
from typer.testing import CliRunner

from nerftwin.cli import app

OPTIONS = ["--model", "vanilla"] + [
    arg for key, value in TINY_MODEL.items() for arg in ("--model-option", f"{key}={value}")
]


def test_train_eval_render(tmp_path):
    data = tiny_object(tmp_path / "data")
    runner = CliRunner()
    run = tmp_path / "run"
    result = runner.invoke(
        app, ["train", str(data), "-o", str(run), "--max-steps", "4", "--batch-size", "32", "--device", "cpu", *OPTIONS]
    )
    assert result.exit_code == 0, result.output
    assert (run / "checkpoint.pt").is_file() and json.loads((run / "config.json").read_text())["model_config"][
        "width"
    ] == 32
    result = runner.invoke(app, ["train", str(data), "-o", str(run), "--max-steps", "6", "--resume", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    assert json.loads((run / "config.json").read_text())["step"] == 6
    result = runner.invoke(app, ["eval", str(run), "--split", "val", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    assert json.loads((run / "eval.json").read_text())["split"] == "val"
    result = runner.invoke(
        app, ["render", str(run), "--orbit", "2", "-o", str(tmp_path / "o.mp4"), "--depth", "--device", "cpu"]
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "o.mp4").is_file() and (tmp_path / "o_depth.mp4").is_file()
    result = runner.invoke(
        app,
        ["render", str(run), "--cameras", "test", "-o", str(tmp_path / "views"), "--scale", "0.5", "--device", "cpu"],
    )
    assert result.exit_code == 0, result.output
    assert len(list((tmp_path / "views").glob("rgb_*.png"))) == 2


@pytest.mark.parametrize(
    "args, message",
    [
        (["eval", "{tmp}/nowhere"], "train first"),
        (["render", "{tmp}/bad", "-o", "{tmp}/x.mp4"], "corrupt"),
        (["train", "{tmp}/nodata", "-o", "{tmp}/r"], "not found"),
        (["train", "{tmp}/bad", "-o", "{tmp}/r", "--model", "instant"], "unknown model"),
    ],
)
def test_errors_are_one_line_and_exit_1(tmp_path, args, message):
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "checkpoint.pt").write_bytes(b"\x00" * 100)
    (tmp_path / "bad" / "transforms.json").write_text(
        json.dumps({"fl_x": 10, "fl_y": 10, "cx": 4, "cy": 4, "w": 8, "h": 8, "frames": []})
    )
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args]
    proc = run_cli(*argv)
    assert proc.returncode == 1, proc.stderr
    text = proc.stderr.replace("\n", "")  # rich wraps the one message at the terminal width
    assert proc.stderr.startswith("error:") and message in text and "Traceback" not in proc.stderr
