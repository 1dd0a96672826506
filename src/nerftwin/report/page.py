"""``OUT/report.html``: one self-contained page (inline CSS, data-URI images, nothing fetched) about a run folder,
with an interactive 3D view (three.js inlined) and a section per stage; a section whose inputs are missing says so in
one line."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from nerftwin import __version__
from nerftwin.errors import InputError, NerftwinError
from nerftwin.io.atomic import write_text_atomic
from nerftwin.report.capture_sections import cameras_section, frames_section
from nerftwin.report.field_sections import metrics_section, training_section, views_section
from nerftwin.report.geometry_sections import exports_section, isolation_section, objects_section, removal_section
from nerftwin.report.html import Page, Section, is_number, note
from nerftwin.report.run_folder import JSON_FILES, RunFolder
from nerftwin.report.scene3d import scene3d_section
from nerftwin.report.tables import json_tables, merit_table

_SECTION_ERRORS = (NerftwinError, KeyError, TypeError, ValueError, IndexError, OSError)
"""What a malformed input file can raise while its section is built: that section shows the error, the rest of the
page stands."""


@dataclass
class ReportConfig:
    """Settings of the report."""

    video_thumbnails: bool = True
    """Decode the dropped frames from the source video (when it is still there) to show them."""


def demo_section(run: RunFolder) -> Section:
    """demo.json (objects found, F-score and PSNR per object, ...) shown as tables."""
    doc = run.json("demo.json")
    if doc is None:
        return Section("demo", "Demo: against ground truth", note("no demo.json (written by `nerftwin demo`)"), False)
    return Section("demo", "Demo: against ground truth", json_tables(doc))


def _merit_documents(run: RunFolder) -> list[tuple[str, Any]]:
    names = list(JSON_FILES)
    names += [p.name for p in run.glob("*.json") if p.name not in names and not p.name.startswith("transforms_")]
    docs = []
    for name in names:
        doc = run.json(name)
        if doc is None:
            continue
        if name == "transforms.json" and isinstance(doc, dict):
            doc = {k: v for k, v in doc.items() if k != "frames"}
        docs.append((name, doc))
    return docs


def merit_section(run: RunFolder) -> Section:
    """Every number of every JSON output, one row each (long lists summarised)."""
    docs = _merit_documents(run)
    if not docs:
        return Section("merit", "All figures of merit", note("no JSON outputs in the run folder"), False)
    return Section("merit", "All figures of merit", merit_table(docs))


SECTIONS: tuple[tuple[str, str, Callable[..., Section]], ...] = (
    ("scene3d", "3D view", scene3d_section),
    ("frames", "Frames", frames_section),
    ("cameras", "Camera poses", cameras_section),
    ("training", "Training", training_section),
    ("views", "Test views", views_section),
    ("metrics", "Image metrics", metrics_section),
    ("exports", "Scene cloud and mesh", exports_section),
    ("isolation", "Isolation: colour and clusters", isolation_section),
    ("objects", "Objects", objects_section),
    ("removal", "Removal by words", removal_section),
    ("demo", "Demo: against ground truth", demo_section),
    ("merit", "All figures of merit", merit_section),
)


def _headline(run: RunFolder) -> list[tuple[str, Any]]:
    cards: list[tuple[str, Any]] = []
    frames = run.json("frames.json")
    if isinstance(frames, dict) and isinstance(frames.get("frames"), list):
        kept = sum(1 for r in frames["frames"] if isinstance(r, dict) and r.get("kept"))
        cards.append(("frames kept", f"{kept} / {len(frames['frames'])}"))
    transforms = run.json("transforms.json")
    if isinstance(transforms, dict) and isinstance(transforms.get("frames"), list):
        cards.append(("posed cameras", len(transforms["frames"])))
        poses = transforms.get("nerftwin_poses")
        if isinstance(poses, dict) and isinstance(poses.get("verdict"), str):
            cards.append(("pose verdict", poses["verdict"]))
    config = run.json("run/config.json")
    if isinstance(config, dict) and is_number(config.get("step")):
        cards.append(("training steps", config["step"]))
    evaluation = run.json("run/eval.json")
    if isinstance(evaluation, dict):
        for key, label in (("psnr", "PSNR (dB)"), ("ssim", "SSIM"), ("lpips", "LPIPS")):
            value = evaluation.get(key)
            if isinstance(value, dict) and is_number(value.get("mean")):
                cards.append((f"test {label}", f"{value['mean']:.{2 if key == 'psnr' else 3}f}"))
    summary = run.json("objects/summary.json")
    if isinstance(summary, dict) and isinstance(summary.get("objects"), list):
        cards.append(("objects isolated", len(summary["objects"])))
    return cards


def build_page(out_dir: str | os.PathLike[str], config: ReportConfig | None = None) -> Page:
    """The report of the run folder ``out_dir`` (not yet written).

    Raises:
        InputError: ``out_dir`` is not a folder, or it holds none of the stages' outputs.
    """
    config = config or ReportConfig()
    run = RunFolder.open(out_dir)
    sections = []
    for key, title, build in SECTIONS:
        try:
            section = build(run, config.video_thumbnails) if build is frames_section else build(run)
        except _SECTION_ERRORS as exc:
            section = Section(key, title, note(f"could not build this section: {type(exc).__name__}: {exc}"), False)
        sections.append(section)
    if not any(s.present for s in sections):
        raise InputError(
            f"nothing to report in {run.root}: "
            "it holds none of frames.json, transforms.json, run/, cloud.ply, objects/ "
            "(give the -o folder of `nerftwin run`)"
        )
    if run.problems:
        sections.append(
            Section(
                "problems", "Unreadable files", "<ul>" + "".join(f"<li>{note(p)}</li>" for p in run.problems) + "</ul>"
            )
        )
    root = run.root.resolve()
    return Page(
        title=f"nerftwin report: {root.name}",
        subtitle=str(root),
        sections=sections,
        headline=_headline(run),
        footer=(
            f"nerftwin {__version__} · written {time.strftime('%Y-%m-%d %H:%M:%S')} · sections without inputs say so"
        ),
    )


def write_report(out_dir: Path, output: Path | None = None, config: ReportConfig | None = None) -> Path:
    """Write the report of run folder ``out_dir`` to ``output`` (default ``out_dir/report.html``), atomically.

    Returns:
        The path written.
    """
    page = build_page(out_dir, config)
    target = Path(output) if output is not None else Path(out_dir) / "report.html"
    return write_text_atomic(target, page.render())
