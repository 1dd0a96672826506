"""benchmarks/README.md's table is written from benchmarks/results.json: it is current, a recorded row replaces its
own id (commit and machine filled in) or is added, and malformed results are refused; every benchmark script can
record its row, and a configuration no row has gets a new id."""

from __future__ import annotations

import ast
import importlib.util
import json
import shutil
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _table():
    spec = importlib.util.spec_from_file_location("benchmark_table", BENCHMARKS / "table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_readme_table_is_the_one_results_json_gives():
    table = _table()
    rows = table.load_rows()
    text = (BENCHMARKS / "README.md").read_text(encoding="utf-8")
    assert text.count(table.START) == 1 and table.render_table(rows) in text
    lines = table.render_table(rows).splitlines()
    assert len(lines) == len(rows) + 4  # markers, header, rule
    assert all(line.count(" | ") == len(table.COLUMNS) - 1 for line in lines[1:-1] if not line.startswith("|---"))


def test_a_recorded_row_replaces_its_own_id(tmp_path):
    table = _table()
    results, readme = tmp_path / "results.json", tmp_path / "README.md"
    shutil.copy(BENCHMARKS / "results.json", results)
    shutil.copy(BENCHMARKS / "README.md", readme)
    before = table.load_rows(results)
    row = table.record(
        "kill_resume", "`kill_resume.py`", "goal", "12 s | fine", "`kill_resume.py`", results=results, readme=readme
    )
    assert row["commit"] != "unknown" and "-core CPU" in row["machine"]
    after = table.load_rows(results)
    assert [r["id"] for r in after] == [r["id"] for r in before]
    assert next(r for r in after if r["id"] == "kill_resume")["figure"] == "12 s | fine"
    text = readme.read_text(encoding="utf-8")
    assert "| 12 s / fine |" in text and table.render_table(after) in text  # a | inside a cell cannot split it
    table.record(
        "new_bench", "`new.py`", "g", "f", "`new.py`", machine="m", commit="abc1234", results=results, readme=readme
    )
    rows = table.load_rows(results)
    assert rows[-1] == {
        "id": "new_bench",
        "script": "`new.py`",
        "goal": "g",
        "figure": "f",
        "commit": "abc1234",
        "machine": "m",
        "command": "`new.py`",
    }
    assert len(rows) == len(before) + 1


def test_malformed_results_are_refused(tmp_path):
    table = _table()
    row = {"id": "a", "script": "s", "goal": "g", "figure": "f", "commit": "c", "machine": "m", "command": "x"}
    path = tmp_path / "results.json"
    path.write_text(json.dumps([row, row]))
    with pytest.raises(ValueError, match="two rows"):
        table.load_rows(path)
    path.write_text(json.dumps([{**row, "figure": " "}]))
    with pytest.raises(ValueError, match="has no figure"):
        table.load_rows(path)


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    """The calls of ``name`` (a function or a method) in ``tree``."""
    return [
        node
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        and (getattr(node.func, "id", None) == name or getattr(node.func, "attr", None) == name)
    ]


@pytest.mark.parametrize("script", sorted(p.name for p in BENCHMARKS.glob("*.py") if p.name != "table.py"))
def test_every_benchmark_script_can_record_its_row(script):
    tree = ast.parse((BENCHMARKS / script).read_text(encoding="utf-8"))
    flag = _calls(tree, "add_record_option") or [
        call
        for call in _calls(tree, "add_argument")
        if call.args and isinstance(call.args[0], ast.Constant) and call.args[0].value == "--record"
    ]
    assert flag, f"{script} has no --record option"
    recorded = _calls(tree, "recorded")
    assert recorded, f"{script} never calls table.recorded"
    assert all(isinstance(call.args[2], ast.Constant) and call.args[2].value == f"`{script}`" for call in recorded), (
        f"{script} records its rows under another script's name"
    )


def test_a_configuration_no_row_has_gets_a_new_id():
    table = _table()
    known = {
        "s-1": {"size": 100, "budgets": (120.0, 300.0), "data": None},
        "s-2": {"size": 200, "budgets": (300,), "data": None},
    }
    assert table.row_id("s", {"size": 100, "budgets": [120, 300], "data": None}, known) == "s-1"
    assert table.row_id("s", {"size": 200.0, "budgets": [300.0], "data": None}, known) == "s-2"
    new = table.row_id("s", {"size": 200, "budgets": (120.0,), "data": "lego"}, known)
    assert new == "s-size=200;budgets=120;data=lego" and new not in known
    assert table.row_id("s", {"size": 100, "budgets": (120.0,), "data": None}, known) != new


def test_a_recorded_command_leaves_out_where_the_results_went():
    table = _table()
    argv = ["/w/benchmarks/poses_quality.py", "--synthetic", "20", "--output", "/tmp/r.json", "--record", "--path-fov"]
    assert table.command_text(argv) == "poses_quality.py --synthetic 20 --path-fov"
    assert table.command_text(["b.py", "--output=/tmp/r.json", "--real", "none"]) == "b.py --real none"
    assert table.command_text(["b.py", "--keep", "/tmp/k", "--seconds", "300"]) == "b.py --seconds 300"
