"""Report sections of the geometry: scene exports, isolation (HSV, clusters), objects, language removal."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from nerftwin.errors import NerftwinError
from nerftwin.report.embed import figure_uri, image_file_uri
from nerftwin.report.html import Section, caption, esc, figure, fmt, img, note, table
from nerftwin.report.previews import mesh_face_colours, plot_cloud, plot_mesh
from nerftwin.report.run_folder import RunFolder
from nerftwin.report.tables import json_tables

MAX_OBJECTS = 24
"""Most objects given preview pictures."""
PREVIEW_DPI = 80


def cloud_preview(path: Path, title: str) -> tuple[str, dict[str, Any]]:
    """A preview picture (data URI) of a PLY point cloud, and its point count and extent."""
    from nerftwin.io.ply import read_ply

    cloud = read_ply(path)
    if len(cloud) == 0:
        raise NerftwinError(f"{path.name} holds no points")
    xyz = cloud.xyz.astype(np.float64)
    info = {"points": len(cloud), "size": (xyz.max(axis=0) - xyz.min(axis=0)).tolist()}
    return figure_uri(plot_cloud(xyz, cloud.rgb, f"{title}: {len(cloud):,} points"), PREVIEW_DPI), info


def mesh_preview(path: Path, title: str) -> tuple[str, dict[str, Any]]:
    """A shaded preview picture (data URI) of a mesh file (GLB, OBJ, PLY, ...), and its counts."""
    from nerftwin.evaluate.geometry import load_mesh

    mesh = load_mesh(path)
    if len(mesh.faces) == 0:
        raise NerftwinError(f"{path.name} holds no faces")
    info = {"faces": len(mesh.faces), "vertices": len(mesh.vertices), "watertight": bool(mesh.is_watertight)}
    fig = plot_mesh(
        np.asarray(mesh.vertices),
        np.asarray(mesh.faces),
        mesh_face_colours(mesh),
        f"{title}: {len(mesh.faces):,} faces",
    )
    return figure_uri(fig, PREVIEW_DPI), info


def _preview(kind: str, path: Path, title: str) -> tuple[str, dict[str, Any] | None]:
    """Markup of one preview (or a note saying why there is none) and its info."""
    try:
        uri, info = (cloud_preview if kind == "cloud" else mesh_preview)(path, title)
    except NerftwinError as exc:
        return note(f"{path.name}: {exc}"), None
    return f"<figure>{img(uri, title)}<figcaption>{esc(path.name)}</figcaption></figure>", info


def exports_section(run: RunFolder) -> Section:
    """Previews of the whole-scene point cloud (cloud.ply) and mesh (mesh.glb)."""
    items = [("cloud", "cloud.ply", "scene cloud"), ("mesh", "mesh.glb", "scene mesh")]
    present = [(k, f, t) for k, f, t in items if run.exists(f)]
    if not present:
        return Section(
            "exports",
            "Scene cloud and mesh",
            note("no cloud.ply or mesh.glb: run `nerftwin export cloud|mesh RUN`"),
            False,
        )
    figures, rows = [], []
    for kind, name, title in present:
        markup, info = _preview(kind, run.path(name), title)
        figures.append(markup)
        if info:
            rows.extend([name, key, value] for key, value in info.items())
    body = f'<div class="grid">{"".join(figures)}</div>' + table(["file", "property", "value"], rows)
    if run.exists("density.npz"):
        body += "<p>The density grid is in <code>density.npz</code>.</p>"
    return Section("exports", "Scene cloud and mesh", body)


def isolation_section(run: RunFolder) -> Section:
    """The HSV histograms with the backdrop thresholds, the clusters picture and the isolation settings."""
    summary = run.json("objects/summary.json")
    pictures = [
        (name, text)
        for name, text in (
            ("objects/hsv.png", "H, S, V histograms with the backdrop range removed (objects/hsv.png)"),
            ("objects/clusters.png", "DBSCAN clusters: the objects found (objects/clusters.png)"),
        )
        if run.exists(name)
    ]
    if not isinstance(summary, dict) and not pictures:
        return Section(
            "isolation",
            "Isolation: colour and clusters",
            note("no objects/ folder: run `nerftwin isolate CLOUD -o OUT/objects`"),
            False,
        )
    parts = [figure(image_file_uri(run.path(name), 1200), text) for name, text in pictures]
    if isinstance(summary, dict):
        hsv = summary.get("hsv") if isinstance(summary.get("hsv"), dict) else {}
        rows = [[channel.upper(), *(list(hsv.get(channel) or []) + ["—", "—"])[:2]] for channel in ("h", "s", "v")]
        colour = (
            "<div><h3>Backdrop colour</h3>"
            + table(["channel", "lower", "upper"], rows)
            + caption(
                f"OpenCV scale: H 0–179, S and V 0–255; {'found automatically' if hsv.get('auto') else 'given'}; "
                f"{fmt(hsv.get('n_background', '?'))} backdrop-coloured points removed."
            )
            + "</div>"
        )
        parts.append(
            f'<div class="grid">{colour}<div><h3>Summary</h3>'
            f"{json_tables(summary, skip=('objects', 'config'))}</div></div>"
        )
    return Section("isolation", "Isolation: colour and clusters", "".join(parts))


def objects_section(run: RunFolder) -> Section:
    """Each isolated object: a preview of its cloud (object_NNN.ply) and of its mesh (object_NNN.glb)."""
    summary = run.json("objects/summary.json")
    entries = [o for o in summary.get("objects", []) if isinstance(o, dict)] if isinstance(summary, dict) else []
    clouds = {p.name: p for p in run.glob("objects/object_*.ply")}
    names = [str(o.get("file")) for o in entries] or sorted(clouds)
    if not names:
        return Section("objects", "Objects", note("no isolated objects (objects/object_NNN.ply)"), False)
    by_file = {str(o.get("file")): o for o in entries}
    parts = []
    for name in names[:MAX_OBJECTS]:
        stem = Path(name).stem
        figures, rows = [], []
        cloud_path = run.path(f"objects/{Path(name).name}")
        if cloud_path.is_file():
            markup, info = _preview("cloud", cloud_path, f"{stem} cloud")
            figures.append(markup)
        else:
            figures.append(note(f"{name} is listed but missing"))
        mesh_path = run.path(f"objects/{stem}.glb")
        if mesh_path.is_file():
            markup, info = _preview("mesh", mesh_path, f"{stem} mesh")
            figures.append(markup)
            if info:
                rows += [["mesh faces", info["faces"]], ["watertight", str(info["watertight"]).lower()]]
        else:
            figures.append(note(f"no {stem}.glb (mesh per object)"))
        entry = by_file.get(name, {})
        rows = [[k, entry[k]] for k in ("n_points", "n_recovered", "centroid") if k in entry] + rows
        if isinstance(entry.get("bbox_min"), list) and isinstance(entry.get("bbox_max"), list):
            size = np.asarray(entry["bbox_max"], dtype=float) - np.asarray(entry["bbox_min"], dtype=float)
            rows.append(["bounding box size", size.tolist()])
        parts.append(
            f'<div class="object"><h3>{esc(stem)}</h3><div class="grid">{"".join(figures)}'
            f"<div>{table(['property', 'value'], rows)}</div></div></div>"
        )
    if len(names) > MAX_OBJECTS:
        parts.append(note(f"{len(names) - MAX_OBJECTS} more objects not shown"))
    return Section("objects", "Objects", "".join(parts))


def removal_section(run: RunFolder) -> Section:
    """Language removal: the cleaned cloud (cleaned.ply) and what removal.json says."""
    doc = run.json("removal.json")
    if doc is None and not run.exists("cleaned.ply"):
        return Section(
            "removal", "Removal by words", note("no removal.json or cleaned.ply: `nerftwin remove` did not run"), False
        )
    parts = []
    if run.exists("cleaned.ply"):
        markup, _ = _preview("cloud", run.path("cleaned.ply"), "cleaned cloud")
        parts.append(f'<div class="grid">{markup}</div>')
    parts.append(json_tables(doc) if doc is not None else note("no removal.json"))
    return Section("removal", "Removal by words", "".join(parts))
