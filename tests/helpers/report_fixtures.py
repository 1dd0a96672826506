"""Run folders for the report tests: a real small pipeline run (built once per session) and a
quick composed one (synthetic capture + ground-truth points standing in for the exports)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from typer.testing import CliRunner

from nerftwin.cli import app
from nerftwin.io.images import read_image, to_uint8
from nerftwin.io.ply import PointCloud, read_ply, write_ply
from nerftwin.io.video import write_video
from nerftwin.synthetic import write_synthetic
from nerftwin.synthetic.degrade import degrade_frames

FAST_MODEL = [
    "--model-option",
    "resolution=64",
    "--model-option",
    "resolution_start=32",
    "--model-option",
    "upsample_steps=50",
]
BLURRED, OVEREXPOSED = (3, 9), 12
"""Frames of the test video that the frames stage must drop (blurry, overexposed)."""

_CACHE: dict[str, Path] = {}


def _invoke(*args: str) -> None:
    result = CliRunner().invoke(app, list(args))
    assert result.exit_code == 0, f"nerftwin {' '.join(args)} failed:\n{result.output}"


def _degraded_frames_json(out: Path, work: Path) -> None:
    """frames.json of a video made from the capture's views with known bad frames (the frames stage, for real)."""
    views = [to_uint8(read_image(p)[:, :, :3]) for p in sorted((out / "images").glob("*.png"))]
    bad = degrade_frames(views, blur={i: 3.0 for i in BLURRED}, gain={OVEREXPOSED: 6.0})
    write_video(work / "degraded.mp4", bad, fps=8)
    _invoke(
        "frames", str(work / "degraded.mp4"), "-o", str(work / "frames"), "--num-frames", str(len(views)), "--no-plot"
    )
    (out / "frames.json").write_text((work / "frames" / "frames.json").read_text())


def object_meshes(out: Path) -> None:
    """objects/object_NNN.glb as the convex hull of each isolated object's cloud (trimesh)."""
    import trimesh

    for ply in sorted((out / "objects").glob("object_*.ply")):
        cloud = read_ply(ply)
        hull = trimesh.PointCloud(cloud.xyz.astype(np.float64)).convex_hull
        hull.visual.vertex_colors = np.tile(
            np.append(cloud.rgb.mean(axis=0).astype(np.uint8), 255), (len(hull.vertices), 1)
        )
        hull.export(ply.with_suffix(".glb"))


def pipeline_run(root: Path) -> Path:
    """A run folder made by the real stages on a tiny tabletop (~30 s on one thread): synth → frames →
    train → eval → export cloud and mesh → isolate; sparse_pc.ply, object meshes and demo.json composed."""
    key = "pipeline"
    if key in _CACHE:
        return _CACHE[key]
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        out = root / "out"
        write_synthetic("tabletop", out, size=48, views=16, supersample=1)
        _degraded_frames_json(out, root)
        _invoke(
            "train",
            str(out),
            "-o",
            str(out / "run"),
            "--max-steps",
            "120",
            "--batch-size",
            "512",
            "--device",
            "cpu",
            *FAST_MODEL,
        )
        _invoke("eval", str(out / "run"), "--device", "cpu")
        _invoke("export", "cloud", str(out / "run"), "-o", str(out / "cloud.ply"), "--num-points", "20000")
        _invoke("export", "mesh", str(out / "run"), "-o", str(out / "mesh.glb"), "--resolution", "32")
        _invoke("isolate", str(out / "cloud.ply"), "-o", str(out / "objects"))
    finally:
        torch.set_num_threads(previous)
    object_meshes(out)
    gt = read_ply(out / "gt" / "points.ply")
    write_ply(out / "sparse_pc.ply", gt.subset(np.arange(0, len(gt), max(1, len(gt) // 3000))))
    demo = {
        "objects_found": 4,
        "objects": [
            {"label": "red box", "fscore": 0.91, "psnr": 27.5},
            {"label": "blue <cylinder>", "fscore": 0.84, "psnr": 26.1},
        ],
    }
    (out / "demo.json").write_text(json.dumps(demo))
    _CACHE[key] = out
    return out


def composed_run(root: Path) -> Path:
    """A run folder composed in a second (a fresh copy per call): a synthetic capture (transforms.json,
    images) with the ground-truth surface points as cloud.ply and one object cloud per label."""
    import shutil

    if "composed" not in _CACHE:
        _CACHE["composed"] = _compose(root / "composed-base")
    out = root / "out"
    shutil.copytree(_CACHE["composed"], out)
    return out


def _compose(out: Path) -> Path:
    write_synthetic("tabletop", out, size=24, views=8, supersample=1)
    gt = read_ply(out / "gt" / "points.ply")
    pick = np.arange(0, len(gt), max(1, len(gt) // 4000))
    cloud = gt.subset(pick)
    write_ply(out / "cloud.ply", PointCloud(cloud.xyz, cloud.rgb))
    (out / "objects").mkdir()
    objects = []
    for k, label in enumerate(sorted(set(cloud.extra["label"].tolist()) - {0})):
        part = cloud.subset(cloud.extra["label"] == label)
        name = f"object_{k:03d}.ply"
        write_ply(out / "objects" / name, PointCloud(part.xyz, part.rgb))
        xyz = part.xyz.astype(float)
        objects.append(
            {
                "file": name,
                "n_points": len(part),
                "centroid": xyz.mean(0).tolist(),
                "bbox_min": xyz.min(0).tolist(),
                "bbox_max": xyz.max(0).tolist(),
            }
        )
    summary = {
        "input": "cloud.ply",
        "hsv": {"h": [60, 80], "s": [100, 200], "v": [90, 200], "auto": True, "n_background": 123},
        "dbscan": {"eps": 0.02, "min_points": 10},
        "recover": {"tau": 0.02},
        "objects": objects,
        "removed": {"background": 123, "noise": 4},
    }
    (out / "objects" / "summary.json").write_text(json.dumps(summary))
    return out
