"""The report's interactive 3D view: cameras, the scene cloud and mesh, and each object's cloud and mesh, drawn by
three.js (vendored, inlined) from data embedded in the page; it turns and zooms with no server and no network."""

from __future__ import annotations

import base64
import hashlib
import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from nerftwin.errors import NerftwinError
from nerftwin.report.html import Section, note
from nerftwin.report.previews import (
    decimated_mesh,
    frustum_depth,
    frustum_segments,
    mesh_face_colours,
    subsample_indices,
)
from nerftwin.report.run_folder import RunFolder

THREE_SHA256 = "95b4f0d7d42d26b54704fa8f6c1af3cd04fb18922d12fd50ffebcf289ff33705"
"""sha256 of ``vendor/three.min.js`` (see ``vendor/README.md``): the page inlines exactly this file."""
MAX_SCENE_POINTS = 40_000
"""Most points of cloud.ply drawn (a seeded random subset past that)."""
MAX_OBJECT_POINTS = 60_000
"""Most points of all objects' clouds together, shared out evenly."""
MAX_SCENE_FACES = 20_000
"""Most faces of mesh.glb drawn (decimated past that)."""
MAX_OBJECT_FACES = 40_000
"""Most faces of all objects' meshes together, shared out evenly."""
CAMERA_COLOURS = {"training": (31, 119, 180), "held out": (255, 127, 14), "flagged": (214, 39, 40)}
"""Frustum colours, as in the camera picture (matplotlib's tab: blue, orange, red)."""
_HERE = Path(__file__).parent


@dataclass
class Layer:
    """One thing drawn, with its own checkbox.

    Attributes:
        name: checkbox label (``cameras``, ``scene cloud``, ``object_000 mesh``, ...).
        kind: ``points``, ``lines`` (consecutive vertex pairs are segments) or ``triangles`` (consecutive triples).
        positions: (V, 3) float32 world positions.
        colours: (V, 3) uint8 sRGB per vertex, or None for ``colour`` everywhere.
        colour: (3,) uint8 sRGB of the whole layer (its swatch); used when ``colours`` is None.
        label: what the checkbox says after the name (``12,000 of 80,000 points``).
        visible: drawn when the page opens.
        size: point size in pixels (points only).
    """

    name: str
    kind: str
    positions: np.ndarray
    colours: np.ndarray | None
    colour: tuple[int, int, int]
    label: str
    visible: bool = True
    size: float = 2.0

    def as_json(self) -> dict[str, Any]:
        """The layer as the page's script reads it (arrays as base64 of their little-endian bytes)."""
        doc: dict[str, Any] = {
            "name": self.name,
            "kind": self.kind,
            "positions": _b64(np.asarray(self.positions, dtype="<f4")),
            "colour": [int(c) for c in self.colour],
            "swatch": "rgb({}, {}, {})".format(*(int(c) for c in self.colour)),
            "label": self.label,
            "visible": bool(self.visible),
            "size": float(self.size),
        }
        if self.colours is not None:
            doc["colours"] = _b64(np.asarray(self.colours, dtype=np.uint8))
        return doc


def _b64(array: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")


def _to_uint8(colours: np.ndarray) -> np.ndarray:
    """(N, 3) float colours in [0, 1] as uint8."""
    return np.clip(np.round(np.asarray(colours, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)


def _count(n: int, total: int, what: str) -> str:
    return f"{n:,} {what}" if n == total else f"{n:,} of {total:,} {what}"


def cloud_layer(path: Path, name: str, limit: int, colour: tuple[int, int, int] | None, visible: bool) -> Layer:
    """A point cloud file as a layer: at most ``limit`` points (seeded subset), its own colours unless ``colour``.

    Raises:
        NerftwinError: the file cannot be read or holds no points.
    """
    from nerftwin.io.ply import read_ply

    cloud = read_ply(path)
    if len(cloud) == 0:
        raise NerftwinError(f"{path.name} holds no points")
    pick = subsample_indices(len(cloud), limit)
    rgb = None if colour is not None or cloud.rgb is None else cloud.rgb[pick]
    if colour is None:
        colour = (128, 128, 128) if cloud.rgb is None else tuple(int(c) for c in np.median(cloud.rgb[pick], axis=0))
    return Layer(
        name,
        "points",
        cloud.xyz[pick],
        rgb,
        colour,
        _count(len(pick), len(cloud), "points"),
        visible,
        size=1.5 if rgb is not None else 2.5,
    )


def mesh_layer(path: Path, name: str, limit: int, colour: tuple[int, int, int] | None, visible: bool) -> Layer:
    """A mesh file (GLB, OBJ, PLY, ...) as a layer: decimated to about ``limit`` faces, each face in its own colour
    (texture sampled) unless ``colour``; vertices are not shared, so every face is drawn flat in its colour.

    Raises:
        NerftwinError: the file cannot be read or holds no faces.
    """
    from nerftwin.evaluate.geometry import load_mesh

    mesh = load_mesh(path)
    if len(mesh.faces) == 0:
        raise NerftwinError(f"{path.name} holds no faces")
    vertices, faces, face_colours = decimated_mesh(mesh.vertices, mesh.faces, mesh_face_colours(mesh), limit)
    triangles = np.asarray(vertices, dtype=np.float32)[faces].reshape(-1, 3)
    rgb = None if colour is not None else np.repeat(_to_uint8(face_colours), 3, axis=0)
    swatch = colour or tuple(int(c) for c in _to_uint8(np.median(face_colours, axis=0)[None])[0])
    return Layer(name, "triangles", triangles, rgb, swatch, _count(len(faces), len(mesh.faces), "faces"), visible)


def camera_layer(run: RunFolder) -> tuple[Layer, np.ndarray, np.ndarray]:
    """The camera frustums of transforms.json (training blue, held out orange, flagged red) as line segments.

    Returns:
        The layer, (N, 3) camera centres and (N, 3) their up directions (world frame).
    """
    from nerftwin.io.ply import read_ply
    from nerftwin.io.transforms import read_transforms
    from nerftwin.report.capture_sections import camera_roles

    data = read_transforms(run.path("transforms.json"))
    cameras = data.cameras
    test, flagged, _ = camera_roles(data)
    sparse = read_ply(run.path("sparse_pc.ply")).xyz if run.exists("sparse_pc.ply") else None
    segments = frustum_segments(cameras, frustum_depth(cameras, sparse))  # (N, 8, 2, 3)
    role = np.zeros(len(cameras), dtype=np.int64)
    if test is not None:
        role[test] = 1
    role[flagged] = 2
    palette = np.array(list(CAMERA_COLOURS.values()), dtype=np.uint8)
    colours = np.repeat(palette[role], 16, axis=0)
    counts = [f"{int((role == k).sum())} {what}" for k, what in enumerate(CAMERA_COLOURS) if (role == k).any()]
    layer = Layer("cameras", "lines", segments.reshape(-1, 3), colours, CAMERA_COLOURS["training"], ", ".join(counts))
    return layer, cameras.c2w[:, :3, 3], cameras.c2w[:, :3, 1]


def _object_names(run: RunFolder) -> list[str]:
    """The isolated objects' cloud file names (objects/summary.json's order, else the object_NNN.ply files)."""
    summary = run.json("objects/summary.json")
    entries = [o for o in summary.get("objects", []) if isinstance(o, dict)] if isinstance(summary, dict) else []
    names = [Path(str(o.get("file"))).name for o in entries if o.get("file")]
    return names or [p.name for p in run.glob("objects/object_*.ply")]


def scene_layers(run: RunFolder) -> tuple[list[Layer], list[str], np.ndarray | None, np.ndarray | None]:
    """Every layer the run folder has, the problems met on the way (one line each), and the cameras' centres and up
    directions ((N, 3) each, or None without transforms.json)."""
    from nerftwin.isolate.figures import object_colours

    layers: list[Layer] = []
    problems: list[str] = []
    centres = ups = None

    def add(build: Any, *args: Any) -> None:
        try:
            layers.append(build(*args))
        except (NerftwinError, OSError, ValueError, KeyError, IndexError) as exc:
            problems.append(f"{args[1]}: {exc}")

    if run.exists("transforms.json"):
        try:
            layer, centres, ups = camera_layer(run)
            layers.append(layer)
        except (NerftwinError, OSError, ValueError, KeyError, IndexError) as exc:
            problems.append(f"cameras: {exc}")
    names = _object_names(run)
    has_cloud = run.exists("cloud.ply")
    if has_cloud:
        add(cloud_layer, run.path("cloud.ply"), "scene cloud", MAX_SCENE_POINTS, None, True)
    if run.exists("mesh.glb"):
        add(mesh_layer, run.path("mesh.glb"), "scene mesh", MAX_SCENE_FACES, None, not has_cloud)
    palette = _to_uint8(object_colours(len(names)))
    for k, name in enumerate(names):
        stem, colour = Path(name).stem, tuple(int(c) for c in palette[k])
        cloud = run.path(f"objects/{name}")
        if cloud.is_file():
            add(cloud_layer, cloud, f"{stem} cloud", max(MAX_OBJECT_POINTS // len(names), 500), colour, True)
        mesh = run.path(f"objects/{stem}.glb")
        if mesh.is_file():
            add(mesh_layer, mesh, f"{stem} mesh", max(MAX_OBJECT_FACES // len(names), 200), colour, not cloud.is_file())
    return layers, problems, centres, ups


def view_of(layers: list[Layer], centres: np.ndarray | None, ups: np.ndarray | None) -> dict[str, Any]:
    """Where the view opens: ``centre`` (3,) the middle of what is drawn (robust to stray points), ``radius`` its
    size, ``up`` the cameras' mean up direction (+z without cameras), and ``eye`` (3,) the position of the first
    camera pulled back so that every camera is in view (a view from the side without cameras)."""
    geometry = [layer.positions for layer in layers if layer.kind != "lines"] or [layer.positions for layer in layers]
    points = np.concatenate(geometry).astype(np.float64)
    lo, hi = np.percentile(points, 2, axis=0), np.percentile(points, 98, axis=0)
    centre = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 1e-6)
    up = np.array([0.0, 0.0, 1.0])
    if ups is not None and len(ups) and np.linalg.norm(ups.mean(axis=0)) > 1e-6:
        up = ups.mean(axis=0) / np.linalg.norm(ups.mean(axis=0))
    if centres is not None and len(centres):
        offset = centres[0] - centre
        distance = max(float(np.linalg.norm(centres - centre, axis=1).max()) * 1.15, radius * 1.5)
    else:
        offset, distance = np.array([1.0, -1.2, 0.8]), radius * 2.8
    direction = offset / (np.linalg.norm(offset) + 1e-12)
    if abs(float(direction @ up)) > 0.95:  # straight above or below: the turning would start at a pole
        side = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
        direction = direction + 0.6 * side / np.linalg.norm(side)
        direction /= np.linalg.norm(direction)
    return {
        "centre": centre.tolist(),
        "radius": radius,
        "up": up.tolist(),
        "eye": (centre + direction * distance).tolist(),
    }


@lru_cache(maxsize=1)
def three_script() -> str:
    """The vendored three.js bundle, checked against ``THREE_SHA256``.

    Raises:
        NerftwinError: the file is missing or not the one the page was written for.
    """
    path = _HERE / "vendor" / "three.min.js"
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise NerftwinError(f"the report's 3D view needs {path}: {exc} (reinstall nerftwin)") from exc
    if hashlib.sha256(data).hexdigest() != THREE_SHA256:
        raise NerftwinError(f"{path} is not the three.js bundle nerftwin ships (sha256 differs; reinstall nerftwin)")
    return data.decode("utf-8")


@lru_cache(maxsize=1)
def view_script() -> str:
    """The page's own script that builds the view from the embedded data."""
    return (_HERE / "scene3d.js").read_text(encoding="utf-8")


def scene_json(layers: list[Layer], view: dict[str, Any]) -> str:
    """The data block of the page: JSON that cannot close its <script> element (``<`` is escaped)."""
    return json.dumps({**view, "layers": [layer.as_json() for layer in layers]}).replace("<", "\\u003c")


def scene3d_section(run: RunFolder) -> Section:
    """The interactive 3D view of everything the run folder has, with a checkbox per layer."""
    layers, problems, centres, ups = scene_layers(run)
    if not layers:
        text = "nothing to draw: no transforms.json, cloud.ply, mesh.glb or objects/"
        return Section("scene3d", "3D view", note(text + ("; " + "; ".join(problems) if problems else "")), False)
    body = (
        '<div class="scene3d"><div class="scene3d-canvas"></div><div class="scene3d-layers"></div></div>'
        '<p class="caption scene3d-status">The 3D view needs JavaScript.</p>'
        + "".join(note(p) for p in problems)
        + f'<script type="application/json" id="scene3d-data">{scene_json(layers, view_of(layers, centres, ups))}'
        "</script>"
    )
    return Section("scene3d", "3D view", body, scripts=(three_script(), view_script()))
