"""Report sections of the radiance field: training curves, held-out views, image metrics."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from nerftwin.report.embed import image_file_uri
from nerftwin.report.html import Section, caption, esc, figure, fmt, is_number, note, table
from nerftwin.report.run_folder import RunFolder
from nerftwin.report.tables import json_tables, records_table

MAX_VIEWS = 8
"""Most truth | render | error panels shown."""
VIEW_WIDTH = 960
MIN_VIEW_WIDTH = 600
"""Panels narrower than this (tiny test renders) are shown enlarged."""


def training_section(run: RunFolder) -> Section:
    """run/curves.png with the final step of train_log.jsonl and the training settings."""
    config = run.json("run/config.json")
    log = run.json_lines("run/train_log.jsonl")
    if not isinstance(config, dict) and not log and not run.exists("run/curves.png"):
        return Section("training", "Training", note("no run/ folder: the field was not trained"), False)
    parts = []
    if run.exists("run/curves.png"):
        parts.append(
            figure(
                image_file_uri(run.path("run/curves.png"), 1100),
                "loss and PSNR of the training batches (run/curves.png)",
            )
        )
    else:
        parts.append(note("no run/curves.png"))
    rows: list[list[Any]] = []
    if isinstance(config, dict):
        rows += [
            ["model", config.get("model", "?")],
            ["steps", config.get("step")],
            ["training time (s)", config.get("elapsed_s")],
            ["images", config.get("n_images")],
        ]
    if log:
        last = log[-1]
        rows += [
            [f"last logged {key}", last[key]] for key in ("step", "loss", "psnr", "lr") if is_number(last.get(key))
        ]
    tables = [f"<div><h3>Run</h3>{table(['property', 'value'], rows)}</div>"] if rows else []
    for key, title in (("train_config", "Training settings"), ("model_config", "Model settings")):
        if isinstance(config, dict) and isinstance(config.get(key), dict):
            tables.append(f"<div><h3>{title}</h3>{json_tables(config[key])}</div>")
    parts.append(f'<div class="grid">{"".join(tables)}</div>')
    return Section("training", "Training", "".join(parts))


def views_section(run: RunFolder) -> Section:
    """The held-out views as truth | render | error panels from run/eval/, with their PSNR and SSIM."""
    panels = run.glob("run/eval/*.png")
    if not panels:
        return Section("views", "Test views", note("no run/eval/*.png: run `nerftwin eval RUN` (with images)"), False)
    doc = run.json("run/eval.json")
    per_image: dict[str, dict] = {}
    if isinstance(doc, dict) and isinstance(doc.get("per_image"), list):
        split = str(doc.get("split", "test"))
        for entry in doc["per_image"]:
            if isinstance(entry, dict) and isinstance(entry.get("index"), int):
                per_image[f"{split}_{entry['index']:05d}.png"] = entry
    parts = []
    for path in panels[:MAX_VIEWS]:
        entry = per_image.get(path.name, {})
        scores = ", ".join(
            f"{key.upper()} {entry[key]:.{2 if key == 'psnr' else 3}f}"
            for key in ("psnr", "ssim", "lpips")
            if is_number(entry.get(key))
        )
        label = (
            f"{path.name}"
            + (f" ({entry.get('file')})" if entry.get("file") else "")
            + (f": {scores}" if scores else "")
        )
        parts.append(_panel(path, label))
    if len(panels) > MAX_VIEWS:
        parts.append(note(f"{len(panels) - MAX_VIEWS} more views in run/eval/ not shown"))
    parts.append(caption("Each panel: ground truth | render | absolute error."))
    return Section("views", "Test views", "".join(parts))


def _panel(path: Path, label: str) -> str:
    """A truth | render | error panel, at most ``VIEW_WIDTH`` px wide; small renders are shown enlarged, pixelated."""
    from nerftwin.io.images import read_image_size

    width, _ = read_image_size(path)
    uri = image_file_uri(path, VIEW_WIDTH)
    if width >= MIN_VIEW_WIDTH:
        return figure(uri, label)
    return figure(uri, label, cls="wide pixel", width=MIN_VIEW_WIDTH)


def metrics_section(run: RunFolder) -> Section:
    """eval.json: PSNR, SSIM and LPIPS as mean ± std over the split, and per image."""
    doc = run.json("run/eval.json")
    if not isinstance(doc, dict):
        return Section("metrics", "Image metrics", note("no run/eval.json: run `nerftwin eval RUN`"), False)
    rows = []
    for key, unit in (("psnr", "dB"), ("ssim", ""), ("lpips", "")):
        value = doc.get(key)
        if isinstance(value, dict) and is_number(value.get("mean")):
            rows.append([key.upper(), value["mean"], value.get("std"), unit])
        else:
            rows.append([key.upper(), "—", "—", doc.get(f"{key}_reason", "not measured")])
    parts = [
        f"<p>split <b>{_text(doc.get('split'))}</b>, {_text(doc.get('n_images'))} images, "
        f"model {_text(doc.get('model'))} at step {_text(doc.get('step'))}.</p>",
        table(["metric", "mean", "std", "unit / note"], rows),
    ]
    if isinstance(doc.get("per_image"), list) and doc["per_image"]:
        parts.append("<h3>Per image</h3>" + records_table([e for e in doc["per_image"] if isinstance(e, dict)]))
    return Section("metrics", "Image metrics", "".join(parts))


def _text(value: Any) -> str:
    return esc(fmt(value))
