"""JSON documents as report tables: any document rendered generically, and every number in it
listed as a figure of merit (long lists summarised, so a table stays readable)."""

from __future__ import annotations

from typing import Any

from nerftwin.report.html import esc, fmt, is_number, note, table

MAX_LISTED_ITEMS = 12
"""Lists of objects longer than this are summarised (mean, min, max per key) in the figures of merit."""
MAX_ROWS = 200
"""Rows shown per table; the rest are counted in a note."""


def _short_list(value: list) -> bool:
    """A small list of numbers (a vector, a range, a small matrix): shown as one value."""
    flat = _flat_numbers(value)
    return flat is not None and len(flat) <= 16


def _flat_numbers(value: Any) -> list[float] | None:
    """All entries of a (nested) list of numbers, or None when it holds anything else."""
    if is_number(value):
        return [value]
    if isinstance(value, list):
        out: list[float] = []
        for item in value:
            sub = _flat_numbers(item)
            if sub is None:
                return None
            out.extend(sub)
        return out
    return None


def _summary(values: list[float]) -> str:
    return (
        f"mean {fmt(sum(values) / len(values))}, min {fmt(min(values))}, max {fmt(max(values))} ({len(values)} values)"
    )


def figures_of_merit(doc: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(key path, value) for every number in a JSON document.

    Small numeric lists (≤ 16 numbers) are one row; longer ones a summary; lists of up to
    ``MAX_LISTED_ITEMS`` objects are listed item by item (``objects[0].n_points``), longer ones
    summarised per key (``frames[*].sharpness``). Strings and booleans are left out.
    """
    rows: list[tuple[str, Any]] = []
    if is_number(doc):
        rows.append((prefix or "value", doc))
    elif isinstance(doc, dict):
        for key, value in doc.items():
            rows.extend(figures_of_merit(value, f"{prefix}.{key}" if prefix else str(key)))
    elif isinstance(doc, list) and doc:
        flat = _flat_numbers(doc)
        if flat is not None:
            rows.append((prefix, doc if len(flat) <= 16 else _summary(flat)))
        elif len(doc) <= MAX_LISTED_ITEMS:
            for i, item in enumerate(doc):
                rows.extend(figures_of_merit(item, f"{prefix}[{i}]"))
        else:
            per_key: dict[str, list[float]] = {}
            for item in doc:
                for key, value in figures_of_merit(item, f"{prefix}[*]"):
                    if is_number(value):
                        per_key.setdefault(key, []).append(value)
            rows.extend((key, _summary(values)) for key, values in per_key.items())
    return rows


def _scalars(doc: dict, prefix: str = "") -> list[tuple[str, Any]]:
    """(key path, value) of a document's scalar and short-list values, not descending into lists of objects."""
    rows: list[tuple[str, Any]] = []
    for key, value in doc.items():
        path = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict):
            rows.extend(_scalars(value, path))
        elif (
            not isinstance(value, list)
            or not value
            or _short_list(value)
            or all(not isinstance(v, (dict, list)) for v in value)
        ):
            rows.append((path, value))
    return rows


def _record_lists(doc: Any, prefix: str = "") -> list[tuple[str, list[dict]]]:
    """(key path, list) of every list of objects in a document (the tables it holds)."""
    found: list[tuple[str, list[dict]]] = []
    if isinstance(doc, dict):
        for key, value in doc.items():
            found.extend(_record_lists(value, f"{prefix}.{key}" if prefix else str(key)))
    elif isinstance(doc, list) and doc and all(isinstance(v, dict) for v in doc):
        found.append((prefix, doc))
    return found


def _record_row(item: dict) -> dict[str, Any]:
    return {key: value for key, value in _scalars(item)}


def records_table(items: list[dict], scroll: bool = True) -> str:
    """A list of JSON objects as one table (columns: the union of their scalar keys, first seen first)."""
    rows = [_record_row(item) for item in items[:MAX_ROWS]]
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    markup = table(columns, ([row.get(c, "") for c in columns] for row in rows), scroll=scroll)
    if len(items) > MAX_ROWS:
        markup += note(f"{len(items) - MAX_ROWS} more rows not shown")
    return markup


def json_tables(doc: Any, skip: tuple[str, ...] = ()) -> str:
    """Markup showing any JSON document: a key/value table of its scalars and one table per list of objects."""
    if not isinstance(doc, dict):
        return table(["value"], [[fmt(doc)]])
    doc = {k: v for k, v in doc.items() if k not in skip}
    parts = []
    scalars = _scalars(doc)
    if scalars:
        parts.append(table(["key", "value"], scalars[:MAX_ROWS], scroll=len(scalars) > 20))
    for path, items in _record_lists(doc):
        parts.append(f"<h3>{esc(path)}</h3>" + records_table(items))
    return "".join(parts) or note("the file holds no values")


def merit_table(docs: list[tuple[str, Any]]) -> str:
    """Every number in the given (file name, document) pairs: one table per file, side by side."""
    parts = []
    for name, doc in docs:
        rows = figures_of_merit(doc)
        if not rows:
            continue
        markup = table(["figure", "value"], rows[:MAX_ROWS], scroll=len(rows) > 16)
        if len(rows) > MAX_ROWS:
            markup += note(f"{len(rows) - MAX_ROWS} more figures not shown")
        parts.append(f"<div><h3>{esc(name)}</h3>{markup}</div>")
    return f'<div class="grid">{"".join(parts)}</div>' if parts else note("the JSON outputs hold no numbers")
