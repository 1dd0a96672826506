"""COLMAP structure from motion on a textured synthetic orbit, checked against the exact cameras;
metric scale from the ArUco marker on its floor and from a known camera distance."""

import json
import shutil

import numpy as np
import pytest
from robust_helpers import run_cli
from scipy.spatial import cKDTree

from nerftwin.capture.pose_folder import NOT_REGISTERED, pose_from_model, pose_with_sfm
from nerftwin.capture.pose_math import pose_errors, transform_points
from nerftwin.capture.sfm import SfmConfig
from nerftwin.capture.sfm_progress import sequential_pair_count
from nerftwin.io.colmap import read_colmap_model
from nerftwin.io.images import write_image
from nerftwin.io.ply import read_ply
from nerftwin.io.transforms import read_transforms
from nerftwin.scene.dataset import load_dataset
from nerftwin.synthetic import write_synthetic

pytestmark = pytest.mark.slow(25)
VIEWS, SIZE, MARKER = 32, 160, 0.08
PROGRESS: list[tuple[int, int]] = []
"""(done, total) of the capture fixture's extraction and matching, as pose_with_sfm reported them."""


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """A video-like capture: 32 orbit frames, one frame of noise that cannot register, one dropped frame."""
    root = tmp_path_factory.mktemp("sfm")
    truth = root / "truth"
    write_synthetic("tabletop", truth, size=SIZE, views=VIEWS, texture=True, marker=MARKER)
    data = root / "data"
    shutil.copytree(truth / "images", data / "images")
    write_image(data / "images" / f"frame_{VIEWS:05d}.png", np.random.default_rng(0).random((SIZE, SIZE, 3)))
    frames = [
        {
            "file": f"images/frame_{i:05d}.png",
            "source": "video.mp4",
            "video_frame": 2 * i,
            "time_s": i / 12,
            "sharpness": 100.0,
            "misalignment": 0.0,
            "exposure": 0.5,
            "kept": True,
        }
        for i in range(VIEWS + 1)
    ]
    frames.insert(
        5,
        {
            "file": "images/blurry.png",
            "source": "video.mp4",
            "video_frame": 9,
            "time_s": 0.75,
            "sharpness": 1.0,
            "misalignment": 0.0,
            "exposure": 0.5,
            "kept": False,
            "reason": "blurry",
        },
    )
    (data / "frames.json").write_text(json.dumps({"source": "video.mp4", "frames": frames}))
    report = pose_with_sfm(data, SfmConfig(max_features=2048), on_progress=lambda *event: PROGRESS.append(event))
    return truth, data, report


def test_extraction_and_matching_report_their_progress(capture):
    n = VIEWS + 1  # the dropped frame is not posed; the noise frame is
    pairs = sequential_pair_count(n, SfmConfig().overlap)
    extraction = [done for done, total in PROGRESS if total == n]
    matching = [done for done, total in PROGRESS if total == pairs]
    assert extraction and extraction == sorted(extraction) and extraction[-1] == n
    assert matching and matching == sorted(matching) and matching[-1] >= 0.5 * pairs
    assert len(extraction) + len(matching) == len(PROGRESS)


def errors_against_truth(truth, data):
    gt = read_transforms(truth / "transforms.json")
    est = read_transforms(data / "transforms.json")
    index = {p.name: i for i, p in enumerate(gt.image_paths)}
    return pose_errors(est.cameras.c2w, gt.cameras.c2w[[index[p.name] for p in est.image_paths]])


def test_frames_register_and_the_failure_is_marked(capture):
    _, data, report = capture
    assert report.sfm is not None and report.sfm.matcher == "sequential"  # frames.json → a video
    assert report.n_images == VIEWS + 1
    assert report.n_registered >= 0.95 * VIEWS and report.registered_fraction >= 0.95
    assert f"images/frame_{VIEWS:05d}.png" in report.unregistered
    frames = {f["file"]: f for f in json.loads((data / "frames.json").read_text())["frames"]}
    assert (
        frames[f"images/frame_{VIEWS:05d}.png"]["kept"] is False
        and frames[f"images/frame_{VIEWS:05d}.png"]["reason"] == NOT_REGISTERED
    )
    assert frames["images/blurry.png"]["reason"] == "blurry"  # frames dropped earlier are left alone
    assert sum(f["kept"] for f in frames.values()) == report.n_registered
    assert all(f["reason"] is None for f in frames.values() if f["kept"])  # issue 3's layout: reason null when kept


def test_poses_match_the_ground_truth(capture):
    truth, data, _ = capture
    errors = errors_against_truth(truth, data)
    summary = errors.summary()
    assert summary["median_rotation_deg"] < 0.5, summary
    assert summary["median_centre_error_rel"] < 0.01, summary


def test_dataset_layout_and_sparse_points_on_the_surfaces(capture):
    truth, data, report = capture
    meta = json.loads((data / "transforms.json").read_text())
    assert meta["metric"] is False and meta["ply_file_path"] == "sparse_pc.ply" and len(meta["applied_transform"]) == 3
    assert meta["camera_model"] == "OPENCV" and meta["nerftwin_poses"]["matcher"] == "sequential"
    focal = meta["nerftwin_poses"]["focal_start"]  # an orbit's optical axes meet: F cannot fix the focal length
    assert focal["source"] == "colmap default" and focal["focal_px"] is None and focal["reason"]
    dataset = load_dataset(data)
    assert len(dataset) == report.n_registered and dataset.metric is False
    assert len(read_colmap_model(data / "sparse" / "0")) == report.n_registered
    assert (data / "sparse" / "database.db").is_file()
    assert not list(data.glob(".nerftwin_sfm_*"))
    # The sparse points, carried into the ground-truth frame by the camera alignment, lie on the surfaces.
    errors = errors_against_truth(truth, data)
    points = transform_points(errors.transform, read_ply(data / "sparse_pc.ply").xyz)
    distance, _ = cKDTree(read_ply(truth / "gt" / "points.ply").xyz).query(points)
    assert len(points) > 500 and np.median(distance) < 0.005  # ground-truth samples are ~3 mm apart


def test_marker_scale_recovers_metres(capture, tmp_path):
    truth, data, _ = capture
    described = json.loads((truth / "gt" / "scene.json").read_text())["marker"]
    assert described["size"] == MARKER and described["dictionary"] == "DICT_4X4_50" and len(described["corners"]) == 4
    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    before = errors_against_truth(truth, copy)
    ply_before = read_ply(copy / "sparse_pc.ply").xyz
    run = run_cli("scale", copy, "--marker-size", MARKER)
    assert run.returncode == 0, run.stderr
    meta = json.loads((copy / "transforms.json").read_text())
    assert (
        meta["metric"] is True
        and meta["nerftwin_scale"]["method"] == "marker"
        and meta["nerftwin_scale"]["n_views"] >= 2
    )
    after = errors_against_truth(truth, copy)
    assert after.scale == pytest.approx(1.0, rel=0.02)  # metric within 2 %
    factor = meta["nerftwin_scale"]["factor"]
    assert factor == pytest.approx(before.scale, rel=0.02)
    np.testing.assert_allclose(read_ply(copy / "sparse_pc.ply").xyz, ply_before * factor, rtol=1e-5, atol=1e-6)


def test_distance_scale(capture, tmp_path):
    truth, data, _ = capture
    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    posed = read_transforms(copy / "transforms.json")
    gt = read_transforms(truth / "transforms.json")
    i, j = 0, len(posed.cameras) // 2
    gt_index = {p.name: k for k, p in enumerate(gt.image_paths)}
    metres = float(
        np.linalg.norm(
            gt.cameras.centers[gt_index[posed.image_paths[i].name]]
            - gt.cameras.centers[gt_index[posed.image_paths[j].name]]
        )
    )
    run = run_cli("scale", copy, "--distance", i, posed.image_paths[j].name, metres)
    assert run.returncode == 0, run.stderr
    scaled = read_transforms(copy / "transforms.json")
    assert np.linalg.norm(scaled.cameras.centers[i] - scaled.cameras.centers[j]) == pytest.approx(metres, rel=1e-9)
    assert scaled.metric is True and errors_against_truth(truth, copy).scale == pytest.approx(1.0, rel=0.02)
    assert run_cli("scale", copy).returncode == 1


def test_skip_sfm_reuses_the_model(capture, tmp_path):
    _, data, _ = capture
    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    first = read_transforms(copy / "transforms.json")
    report = pose_from_model(copy, copy / "sparse")
    again = read_transforms(copy / "transforms.json")
    np.testing.assert_allclose(again.cameras.c2w, first.cameras.c2w, atol=1e-9)
    assert report.n_registered == len(first.cameras)


def test_loop_detection_closes_the_orbit(capture):
    """Frames 0 and 31 are neighbours on the orbit but 31 apart in time: neither the sequential
    window (10) nor the quadratic overlap (2^k) pairs them, only loop detection can."""
    import pycolmap

    _, data, _ = capture
    with pycolmap.Database.open(str(data / "sparse" / "database.db")) as db:
        frame_of = {im.image_id: int(im.name[6:11]) for im in db.read_all_images()}
        pair_ids, geometries = db.read_two_view_geometries()
    inliers = {
        tuple(sorted(frame_of[k] for k in pycolmap.pair_id_to_image_pair(p))): len(g.inlier_matches)
        for p, g in zip(pair_ids, geometries)
    }
    assert inliers.get((0, VIEWS - 1), 0) >= 15
