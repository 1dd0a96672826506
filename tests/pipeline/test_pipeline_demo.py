"""End to end, small: `nerftwin demo` films the tabletop, runs the whole pipeline on the video, scores it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nerftwin.cameras import Cameras
from nerftwin.evaluate.visibility import visible_mask
from nerftwin.scene.rays import project_points


def test_projection_matches_a_hand_computed_pixel() -> None:
    # camera at z = 2 looking down -z (OpenGL), f = 100, principal point (50, 40)
    c2w = np.eye(4)
    c2w[2, 3] = 2.0
    cameras = Cameras(c2w[None], np.array([100.0]), np.array([100.0]), np.array([50.0]), np.array([40.0]), 100, 80)
    pixels, depth = project_points(cameras, 0, np.array([[0.2, 0.1, 0.0]]))
    u, v = pixels[:, 0], pixels[:, 1]
    # depth 2; u = 100·0.2/2 + 50 = 60; v = 40 − 100·0.1/2 = 35 (image y points down)
    assert depth[0] == pytest.approx(2.0) and u[0] == pytest.approx(60.0) and v[0] == pytest.approx(35.0)


def test_visibility_keeps_points_the_depth_map_sees() -> None:
    c2w = np.eye(4)
    c2w[2, 3] = 2.0
    cameras = Cameras(c2w[None], np.array([100.0]), np.array([100.0]), np.array([50.0]), np.array([40.0]), 100, 80)
    depth = np.full((1, 80, 100), 2.0, dtype=np.float32)  # a wall at z = 0
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -0.5], [5.0, 0.0, 0.0], [0.0, 0.0, 3.0]])
    # on the wall; hidden behind it; outside the image; behind the camera
    assert visible_mask(points, cameras, depth).tolist() == [True, False, False, False]


@pytest.mark.slow(160)
def test_demo_finds_and_scores_every_object(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "nerftwin.cli",
            "demo",
            "-o",
            str(out),
            "--quality",
            "draft",
            "--size",
            "128",
            "--views",
            "60",
            "--train-steps",
            "200",
            "--train-seconds",
            "0",
        ],
        capture_output=True,
        text=True,
        timeout=1200,
        env={**os.environ, "OMP_NUM_THREADS": "1"},  # beside another test file: one core each
    )
    assert result.returncode == 0, result.stderr[-3000:]
    demo = json.loads((out / "demo.json").read_text())
    assert demo["n_registered"] >= 50  # COLMAP posed most of the video's frames
    # metres, after a similarity: the poses are right. 128 px × 60 frames give 9.7–10.6 mm over runs
    # (COLMAP's threads; a systematic bend, not one bad camera; 2.7 mm at the demo's 160 px × 100);
    # a pose failure gives errors of the orbit's size (0.5 m)
    assert demo["camera_alignment_rmse"] < 0.015
    # every isolated object is matched to a true part and scored; the parts not found are named
    parts = {"red_box", "blue_cylinder", "yellow_sphere", "grey_bracket"}
    found = {item["truth"] for item in demo["objects"]}
    assert demo["objects"] and found <= parts and set(demo["missing"]) == parts - found, demo
    assert demo["n_true_objects"] == 4
    for item in demo["objects"]:
        assert 0.0 <= item["precision"] <= 1.0 and 0.0 <= item["recall"] <= 1.0 and item["n_points"] > 0
    # (the quality bar of issue 12, F ≥ 0.8 per object, is not met yet: see benchmarks/README.md)
    assert (out / "report.html").is_file() and "demo" in (out / "report.html").read_text().lower()
    for rel in ("cloud.ply", "mesh.glb", "objects/summary.json", "run/eval.json", "manifest.json"):
        assert (out / rel).is_file(), rel
