"""The verification on a real reconstruction: `nerftwin run` on a tiny synthetic video (frames → COLMAP) writes
verdict ok and every check's record into transforms.json, prints the verdict, and costs a sliver of the SfM time."""

import json
import os
import subprocess
import sys

import pytest

from nerftwin.capture.pose_math import pose_errors
from nerftwin.io.transforms import read_transforms
from nerftwin.report.page import build_page
from nerftwin.synthetic import write_synthetic

pytestmark = pytest.mark.slow(25)
VIEWS, SIZE = 40, 128


@pytest.fixture(scope="module")
def posed(tmp_path_factory):
    root = tmp_path_factory.mktemp("verify_sfm")
    write_synthetic("tabletop", root / "capture", size=SIZE, views=VIEWS, texture=True, video=True)
    out = root / "out"
    video = root / "capture" / "video.mp4"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "nerftwin.cli",
            "run",
            str(video),
            "-o",
            str(out),
            "--until",
            "poses",
            "--max-features",
            "2048",
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "COLUMNS": "200"},
    )  # one table row per line
    assert run.returncode == 0, run.stderr
    return root, out, run


def test_the_pipeline_writes_verdict_ok_and_the_checks(posed):
    root, out, run = posed
    poses = json.loads((out / "transforms.json").read_text())["nerftwin_poses"]
    assert poses["verdict"] == "ok" and poses["reasons"] == [] and poses["accepted"] is False, poses["reasons"]
    checks = {c["name"]: c for c in poses["checks"]}
    assert list(checks) == [
        "path_rotation",
        "path_position",
        "cheirality",
        "plane_side",
        "registration",
        "loop_closure",
        "lens",
        "precision",
    ]
    assert all(c["passed"] for c in checks.values())
    assert not any(c["skipped"] for c in checks.values())
    assert checks["registration"]["value"] >= 0.9
    assert abs(checks["lens"]["value"]) < 0.01  # rendered through a pinhole: the fitted k1 bends the corners < 1 %
    assert checks["cheirality"]["value"] > 0.99 and checks["plane_side"]["details"]["plane_share"] > 0.4
    # the first and last frames are neighbours on the orbit, 39 apart in time: only loop detection pairs them
    # (test_poses_sfm), so the database gives the loop check pairs, and the correct model agrees with them
    loop = checks["loop_closure"]["details"]
    assert loop["n_pairs"] >= 1 and loop["n_disagree"] == 0
    assert loop["median_rotation_error_deg"] < 10.0 and loop["median_epipolar_error_px"] < 1.0
    assert "verdict ok" in run.stdout  # `nerftwin run` prints the poses stage's verdict
    # the verdict is right: no camera is folded (a fold is ~180° off; 128-pixel video frames pose to ~1°)
    gt = read_transforms(root / "capture" / "transforms.json")
    est = read_transforms(out / "transforms.json")
    frames = {f["file"]: f["video_frame"] for f in json.loads((out / "frames.json").read_text())["frames"]}
    errors = pose_errors(est.cameras.c2w, gt.cameras.c2w[[frames[f"images/{p.name}"] for p in est.image_paths]])
    assert len(est.cameras) >= 0.9 * VIEWS and errors.rotation_deg.max() < 5.0
    assert errors.summary()["median_centre_error_rel"] < 0.05


def test_verification_costs_under_five_percent_of_sfm(posed):
    """The checks on poses and points under 5 % of SfM; the split-half adjustments (``precision``) under 15 %."""
    _, out, _ = posed
    poses = json.loads((out / "transforms.json").read_text())["nerftwin_poses"]
    timings = poses["timings_s"]
    sfm = timings["extract"] + timings["match"] + timings["map"]
    precision = next(c for c in poses["checks"] if c["name"] == "precision")["details"]["seconds"]
    assert 0 < precision < 0.15 * sfm, timings
    assert timings["verify"] - precision < 0.05 * sfm, timings


def test_the_report_shows_the_verdict(posed):
    _, out, _ = posed
    page = build_page(out)
    cameras = next(s for s in page.sections if s.key == "cameras")
    assert "Pose verdict: <b>ok</b> (" in cameras.body
    assert "<h3>Pose verification</h3>" in cameras.body and "FAILED" not in cameras.body
    assert ("pose verdict", "ok") in page.headline
