"""The benchmark table: ``benchmarks/results.json`` holds the current figure of each script and configuration (one
row each, no history), and the table in ``benchmarks/README.md`` is written from it, never by hand.

A script run with ``--record`` replaces its own row (by ``id``) with the figure it measured, the commit checked out
and the machine it ran on, then rewrites the table (``record``); a script that measures several configurations picks
the row of the one it ran (``row_id``). For a figure measured another way:

    python benchmarks/table.py record ID --script S --goal G --figure F --command C [--machine M]
    python benchmarks/table.py            # rewrite README's table from results.json
    python benchmarks/table.py --check    # exit 1 when README's table is not the one results.json gives
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results.json"
README = HERE / "README.md"
COLUMNS = ("script", "goal", "figure", "commit", "machine", "command")
"""The table's columns, each a key of every row (besides ``id``)."""
START = "<!-- benchmark table: written by benchmarks/table.py from benchmarks/results.json; do not edit by hand -->"
END = "<!-- end of benchmark table -->"


def load_rows(path: Path = RESULTS) -> list[dict[str, str]]:
    """The rows of ``results.json``, in table order.

    Raises:
        ValueError: a row lacks a column or an ``id``, or two rows share an ``id``.
    """
    rows = json.loads(path.read_text(encoding="utf-8"))
    seen = set()
    for row in rows:
        missing = [key for key in ("id", *COLUMNS) if not isinstance(row.get(key), str) or not row[key].strip()]
        if missing:
            raise ValueError(f"{path}: row {row.get('id', '?')!r} has no {', '.join(missing)}")
        if row["id"] in seen:
            raise ValueError(f"{path}: two rows have the id {row['id']!r}")
        seen.add(row["id"])
    return rows


def _cell(text: str) -> str:
    """Table-safe cell text (a ``|`` would split the cell; newlines would end the row)."""
    return " ".join(text.replace("|", "/").split())


def render_table(rows: list[dict[str, str]]) -> str:
    """The Markdown table of ``rows`` between its markers."""
    lines = [START, "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_cell(row[key]) for key in COLUMNS) + " |" for row in rows]
    return "\n".join([*lines, END])


def write_readme(rows: list[dict[str, str]], readme: Path = README) -> bool:
    """Put the table of ``rows`` in ``readme`` between the markers; returns whether the file changed.

    Raises:
        ValueError: the README has no markers.
    """
    text = readme.read_text(encoding="utf-8")
    if START not in text or END not in text:
        raise ValueError(f"{readme} has no benchmark-table markers")
    head, rest = text.split(START, 1)
    tail = rest.split(END, 1)[1]
    new = head + render_table(rows) + tail
    if new == text:
        return False
    tmp = readme.with_suffix(".md.tmp")
    tmp.write_text(new, encoding="utf-8")
    os.replace(tmp, readme)
    return True


def current_commit() -> str:
    """The short hash of the commit checked out here, with ``+`` when the tree has uncommitted changes."""

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=HERE, capture_output=True, text=True, check=True).stdout.strip()

    try:
        commit = git("rev-parse", "--short", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ":/src")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return commit + ("+" if dirty else "")


def machine_name() -> str:
    """``N-core CPU``, and the CUDA GPU's name when torch sees one."""
    name = f"{os.cpu_count()}-core CPU"
    try:
        import torch

        if torch.cuda.is_available():
            name += f", {torch.cuda.get_device_name(0)}"
    except ImportError:
        pass
    return name


def record(
    row_id: str,
    script: str,
    goal: str,
    figure: str,
    command: str,
    machine: str | None = None,
    commit: str | None = None,
    results: Path = RESULTS,
    readme: Path = README,
) -> dict[str, str]:
    """Replace the row ``row_id`` of ``results`` (or add it at the end), then rewrite ``readme``'s table."""
    row = {
        "id": row_id,
        "script": script,
        "goal": goal,
        "figure": figure,
        "commit": commit or current_commit(),
        "machine": machine or machine_name(),
        "command": command,
    }
    rows = load_rows(results)
    at = next((k for k, old in enumerate(rows) if old["id"] == row_id), None)
    if at is None:
        rows.append(row)
    else:
        rows[at] = row
    tmp = results.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(rows, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    os.replace(tmp, results)
    write_readme(rows, readme)
    return row


UNRECORDED_OPTIONS = ("--record", "--output", "--keep")
"""Options left out of a row's command: they say where this run's results went, not what was measured."""


def command_text(argv: list[str]) -> str:
    """The command line ``argv`` (the script's path first) as a row records it: the script's name and the options
    that make the measurement (``UNRECORDED_OPTIONS`` left out, with the values ``--output`` and ``--keep`` take)."""
    words, rest = [Path(argv[0]).name], iter(argv[1:])
    for word in rest:
        name = word.split("=", 1)[0]
        if name in UNRECORDED_OPTIONS:
            if name != "--record" and "=" not in word:
                next(rest, None)
            continue
        words.append(word)
    return " ".join(words)


def recorded(args: Any, row_id: str, script: str, goal: str, figure: str) -> None:
    """What a script does with ``--record``: record its row with the command line it was run with."""
    if getattr(args, "record", False):
        row = record(row_id, script, goal, figure, f"`{command_text(sys.argv)}`")
        print(f"recorded {row['id']} in {RESULTS.name} and {README.name}", file=sys.stderr)


def add_record_option(parser: argparse.ArgumentParser) -> None:
    """A benchmark script's ``--record`` flag (what ``recorded`` looks for)."""
    parser.add_argument(
        "--record", action="store_true", help="replace this configuration's row of benchmarks/results.json and README"
    )


def _canonical(value: Any) -> Any:
    """``value`` comparable across JSON and argparse: lists as tuples, dicts as sorted item tuples, 300 == 300.0."""
    if isinstance(value, dict):
        return tuple(sorted((str(k), _canonical(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(_canonical(v) for v in value)
    return value


def _option_text(value: Any) -> str:
    """An option's value in a row id: ``300``, ``0.005``, ``a,b``, ``k:v``, ``none``."""
    if value is None:
        return "none"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):
        return ",".join(":".join(map(_option_text, v)) if isinstance(v, tuple) else _option_text(v) for v in value)
    return str(value)


def row_id(prefix: str, config: dict[str, Any], known: dict[str, dict[str, Any]]) -> str:
    """The id of the row that measures ``config`` (the options that make a configuration, by name).

    Args:
        prefix: the start of a new row's id, e.g. the script's name.
        config: option → value of this run (lists, tuples and dicts compare by content).
        known: row id → the configuration its command measured (the same keys), the script's main row first.

    Returns:
        The id in ``known`` whose configuration ``config`` is; else ``PREFIX-K=V;K=V`` with the options in which it
        differs from the first configuration of ``known``: a new row, never another configuration's.
    """
    mine = {key: _canonical(value) for key, value in config.items()}
    for rid, options in known.items():
        if {key: _canonical(value) for key, value in options.items()} == mine:
            return rid
    base = {key: _canonical(value) for key, value in next(iter(known.values()), {}).items()}
    changed = [f"{key}={_option_text(value)}" for key, value in mine.items() if key not in base or base[key] != value]
    return f"{prefix}-{';'.join(changed) or 'defaults'}"


def source_options(args: Any, source: str, made_with: tuple[str, ...] = ()) -> dict[str, Any]:
    """A configuration's input, for ``row_id``: the option ``source`` (a data set, video or run given by path) as its
    file or folder name, else None and the options ``made_with`` that make one here (None when one is given)."""
    given = getattr(args, source)
    made = {key: None if given else getattr(args, key) for key in made_with}
    return {source: Path(given).name if given else None, **made}


def tick(passed: bool | None) -> str:
    """A figure's closing mark: `` ✓`` when the goal is met, `` ✗`` when not, nothing when it has no bar."""
    return "" if passed is None else (" ✓" if passed else " ✗")


def signed(value: float, decimals: int = 1) -> str:
    """``+1.2`` / ``−3.4`` (a true minus sign, as the table writes them)."""
    return f"{value:+.{decimals}f}".replace("-", "−")


def span(values: list[float], fmt: Any = "{:.2f}".format, sep: str = "…") -> str:
    """``low…high`` of ``values`` as ``fmt`` writes them (one value when both read the same; ``–`` if none)."""
    if not values:
        return "–"
    low, high = fmt(min(values)), fmt(max(values))
    return low if low == high else f"{low}{sep}{high}"


def seeds_text(seeds: list[int]) -> str:
    """``seeds 500–503`` (first to last), or ``seed 500``."""
    return f"seeds {min(seeds)}–{max(seeds)}" if len(set(seeds)) > 1 else f"seed {seeds[0]}"


def gigabytes(megabytes: float, decimals: int = 1) -> str:
    """``1.9 GB`` from MiB (``ru_maxrss`` / 1024, as the scripts report peaks)."""
    return f"{megabytes / 1024:.{decimals}f} GB"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="only check that README's table is up to date")
    sub = parser.add_subparsers(dest="action")
    rec = sub.add_parser("record", help="replace (or add) one row")
    rec.add_argument("id")
    for key in ("script", "goal", "figure", "command"):
        rec.add_argument(f"--{key}", required=True)
    rec.add_argument("--machine", default=None)
    rec.add_argument("--commit", default=None)
    args = parser.parse_args(argv)
    if args.action == "record":
        record(args.id, args.script, args.goal, args.figure, args.command, args.machine, args.commit)
        return 0
    rows = load_rows()
    if args.check:
        text = README.read_text(encoding="utf-8")
        if render_table(rows) not in text:
            print(f"{README} is not the table of {RESULTS}: run python benchmarks/table.py", file=sys.stderr)
            return 1
        return 0
    print("rewrote" if write_readme(rows) else "unchanged", README)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
