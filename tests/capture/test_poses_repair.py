"""Repair of a reconstruction that does not verify (issue 24), on a tiny synthetic video through real COLMAP.

The mapping step is patched to fold its model on purpose (a block of cameras turned 180° about a
horizontal axis through the scene, as in test_poses_verify) on its first calls: the folded model
fails its verification, the repair retries in the stated order, keeps the first attempt whose
model verifies (verdict ``repaired``) and records every attempt in ``nerftwin_poses.repair``;
when every attempt is folded, ``poses`` refuses, naming them all, unless ``accept_suspect``.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from robust_helpers import CliResult, run_cli
from test_poses_verify import _half_turn

from nerftwin.capture import pose_folder, sfm
from nerftwin.capture.pose_folder import pose_with_sfm
from nerftwin.capture.pose_math import pose_errors
from nerftwin.capture.repair import REPAIR_ORDER
from nerftwin.capture.sfm import SfmConfig
from nerftwin.errors import PoseError, PoseVerificationError
from nerftwin.io.transforms import read_transforms
from nerftwin.synthetic import write_synthetic

pytestmark = pytest.mark.slow(150)
VIEWS, SIZE = 40, 128
BLOCK = range(12, 20)
"""Frames folded on purpose."""


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("repair")
    write_synthetic("tabletop", root / "truth", size=SIZE, views=VIEWS, texture=True, video=True)
    frames = [
        {
            "file": f"images/frame_{i:05d}.png",
            "source": "video.mp4",
            "video_frame": i,
            "time_s": i / 12,
            "sharpness": 100.0,
            "misalignment": 0.0,
            "exposure": 0.5,
            "kept": True,
        }
        for i in range(VIEWS)
    ]
    (root / "frames.json").write_text(json.dumps({"source": "video.mp4", "kind": "video", "frames": frames}))
    return root


@pytest.fixture
def data(capture: Path, tmp_path: Path) -> Path:
    shutil.copytree(capture / "truth" / "images", tmp_path / "data" / "images")
    shutil.copy(capture / "frames.json", tmp_path / "data" / "frames.json")
    return tmp_path / "data"


def fold_model(path: Path, block: range = BLOCK) -> None:
    """Turn the block's cameras 180° about a horizontal axis through the sparse points' median (in place)."""
    import pycolmap

    rec = pycolmap.Reconstruction(str(path))
    images = {rec.image(i).name: rec.image(i) for i in rec.reg_image_ids()}
    rotations = np.array([im.cam_from_world().rotation.matrix() for im in images.values()])
    up = -rotations[:, 1, :].mean(axis=0)  # the cameras' mean up (−y in OpenCV axes), in COLMAP's world
    up /= np.linalg.norm(up)
    axis = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    centre = np.median(np.array([p.xyz for p in rec.points3D.values()]), axis=0)
    turn = _half_turn(axis, centre)  # its own inverse: cam_from_world' = cam_from_world · turn
    for k in block:
        image = images.get(f"frame_{k:05d}.png")
        if image is None:
            continue
        pose = image.cam_from_world()
        rotation, translation = pose.rotation.matrix(), pose.translation
        folded = pycolmap.Rigid3d(pycolmap.Rotation3d(rotation @ turn[:3, :3]), rotation @ turn[:3, 3] + translation)
        rec.frame(image.frame_id).rig_from_world = folded
    rec.write(str(path))


@pytest.fixture
def folding(monkeypatch: pytest.MonkeyPatch):
    """Patch the mapping step to fold its model on the first ``calls["fold"]`` calls; ``calls["made"]`` records
    (attempt folder, mapper, initial pair) per call."""
    real = sfm.map_images
    calls: dict = {"fold": 1, "made": [], "block": BLOCK}

    def mapping(
        database_path,
        image_dir,
        output_dir,
        config,
        mapper="incremental",  # noqa: ANN001, ANN202
        init_pair=None,
        on_registered=None,
    ):
        mapped = real(
            database_path, image_dir, output_dir, config, mapper, init_pair=init_pair, on_registered=on_registered
        )
        calls["made"].append((Path(output_dir).parent.name, mapper, init_pair))
        if len(calls["made"]) <= calls["fold"]:
            fold_model(mapped.model_path, calls["block"])
        return mapped

    monkeypatch.setattr(sfm, "map_images", mapping)
    return calls


def _poses(data: Path) -> dict:
    return json.loads((data / "transforms.json").read_text())["nerftwin_poses"]


def test_a_folded_model_is_repaired_by_sequential_matches(data, folding, capture):
    report = pose_with_sfm(data, SfmConfig(max_features=2048))
    poses = _poses(data)
    assert report.verification.verdict == "repaired" and poses["verdict"] == "repaired", poses["reasons"]
    repair = poses["repair"]
    attempts = repair["attempts"]
    assert [a["name"] for a in attempts] == ["first", "sequential"] and repair["attempt"] == "sequential"
    first, kept = attempts
    assert first["verdict"] == "failed" and "path_rotation" in first["failed_checks"]
    assert first["matcher"] == "sequential+loops" and kept["matcher"] == "sequential"
    assert kept["verdict"] == "ok" and kept["failed_checks"] == [] and kept["pairs_left_out"] >= 1
    assert all(a["seconds"] > 0 and a["map_s"] > 0 and a["mapper"] == "incremental" for a in attempts)
    assert poses["mapper"] == "incremental" and poses["timings_s"]["repair"] == pytest.approx(kept["seconds"], abs=1e-3)
    assert any("kept repair attempt sequential" in w for w in report.warnings)
    # what was written is the repaired model, and it is right
    gt = read_transforms(capture / "truth" / "transforms.json")
    est = read_transforms(data / "transforms.json")
    index = {p.name: i for i, p in enumerate(gt.image_paths)}
    errors = pose_errors(est.cameras.c2w, gt.cameras.c2w[[index[p.name] for p in est.image_paths]])
    assert len(est.cameras) >= 0.9 * VIEWS and errors.rotation_deg.max() < 5.0
    assert (data / "sparse" / "0").is_dir() and (data / "sparse" / "database.db").is_file()

    from nerftwin.report.page import build_page

    cameras = next(s for s in build_page(data).sections if s.key == "cameras")
    assert "Pose verdict: <b>repaired</b>" in cameras.body and "repair attempt <b>sequential</b>" in cameras.body


def test_a_first_mapping_that_makes_no_model_is_repaired(data, capture, monkeypatch):
    """COLMAP's first mapping registers too few images (patched: it raises as map_images does then); the
    repair still runs on the features and matches, and its first attempt (sequential) makes the model."""
    real, calls = sfm.map_images, []

    def mapping(database_path, image_dir, output_dir, config, mapper="incremental", **kwargs):  # noqa: ANN001, ANN202
        calls.append(Path(output_dir).parent.name)
        if len(calls) == 1:
            raise PoseError(f"registered only 2 of {VIEWS} images")
        return real(database_path, image_dir, output_dir, config, mapper, **kwargs)

    monkeypatch.setattr(sfm, "map_images", mapping)
    report = pose_with_sfm(data, SfmConfig(max_features=2048))
    poses = _poses(data)
    assert report.verification.verdict == "repaired" and poses["repair"]["attempt"] == "sequential"
    first = poses["repair"]["attempts"][0]
    assert first["verdict"] == "failed" and first["message"] == f"registered only 2 of {VIEWS} images"
    assert first["model_sizes"] == [] and calls[1:] == ["sequential"]
    gt = read_transforms(capture / "truth" / "transforms.json")
    est = read_transforms(data / "transforms.json")
    index = {p.name: i for i, p in enumerate(gt.image_paths)}
    errors = pose_errors(est.cameras.c2w, gt.cameras.c2w[[index[p.name] for p in est.image_paths]])
    assert len(est.cameras) >= 0.9 * VIEWS and errors.rotation_deg.max() < 5.0


def test_the_repair_follows_the_stated_order(data, folding):
    folding["fold"] = 3  # the first, sequential and the next attempt made are folded
    report = pose_with_sfm(data, SfmConfig(max_features=2048))
    repair = _poses(data)["repair"]
    names = [a["name"] for a in repair["attempts"]]
    made = [name for name, _, _ in folding["made"]]
    assert names[0] == "first" and made[1:] == names[1:]  # one mapping per attempt, recorded in order
    order = [n for n in REPAIR_ORDER if n in names[1:]]
    assert names[1:] == order and len(names) == 4  # a subsequence of the stated order
    skipped = [s["name"] for s in repair["skipped"]]
    assert sorted(names[1:] + skipped, key=REPAIR_ORDER.index) == list(
        REPAIR_ORDER[: REPAIR_ORDER.index(names[-1]) + 1]
    )
    assert [a["verdict"] for a in repair["attempts"]] == ["failed", "failed", "failed", "ok"]
    assert repair["attempt"] == names[-1] and report.verification.verdict == "repaired"
    mappers = {name: (mapper, init) for name, mapper, init in folding["made"]}
    if "initial_pair" in mappers:
        mapper, init = mappers["initial_pair"]
        record = next(a for a in repair["attempts"] if a["name"] == "initial_pair")
        assert mapper == "incremental" and init is not None and len(record["init_pair"]) == 2
    if "global" in mappers:
        assert mappers["global"][0] == "global"


def test_loop_pairs_that_disagree_with_the_sequential_model_are_left_out(data, folding):
    """Frames 0 and 39 are orbit neighbours that only loop detection pairs (test_poses_sfm); with frames 0–5 folded in
    the first and the sequential model, the pairs of frame 0 with the end of the orbit disagree with the sequential
    model and are left out, the near ones kept, and that attempt (not folded) verifies."""
    folding["fold"], folding["block"] = 2, range(0, 6)
    report = pose_with_sfm(data, SfmConfig(max_features=2048))
    repair = _poses(data)["repair"]
    assert [a["name"] for a in repair["attempts"]] == ["first", "sequential", "verified_loops"], repair["skipped"]
    kept = repair["attempts"][-1]
    assert repair["attempt"] == "verified_loops" and report.verification.verdict == "repaired"
    assert kept["matcher"] == "sequential+verified loops" and kept["loop_pairs_rejected"] >= 1
    assert 1 <= kept["pairs_left_out"] < kept["loop_pairs"]
    assert kept["pairs_left_out"] == kept["loop_pairs"] - kept["loop_pairs_near"] - kept["loop_pairs_agree"]


def test_when_no_attempt_verifies_poses_refuses_naming_every_attempt(data, folding, monkeypatch, capsys):
    from nerftwin import cli

    folding["fold"] = 100
    with pytest.raises(PoseVerificationError) as caught:
        pose_with_sfm(data, SfmConfig(max_features=2048))
    made = ["first"] + [name for name, _, _ in folding["made"][1:]]
    assert made[1:] == [n for n in REPAIR_ORDER if n in made]
    assert {"sequential", "global", "exhaustive"} <= set(made)
    message = str(caught.value)
    assert f"after {len(made)} attempt(s)" in message
    for name in made:
        assert f"{name}: failed" in message
    assert not any((data / name).exists() for name in ("transforms.json", "sparse", "sparse_pc.ply"))
    assert not list(data.glob(".nerftwin_sfm_*"))  # the work folder is gone

    # `nerftwin poses` exits 1 with that message (the same error, raised without a third full repair)
    def refuse(*args, **kwargs):
        raise caught.value

    monkeypatch.setattr(pose_folder, "pose_with_sfm", refuse)
    monkeypatch.setattr(sys, "argv", ["nerftwin", "poses", str(data), "--max-features", "2048"])
    with pytest.raises(SystemExit) as exited:
        cli.main()
    err = " ".join(capsys.readouterr().err.split())
    assert exited.value.code == 1 and "check failed: path_rotation" in err
    assert f"error: the reconstruction did not verify after {len(made)} attempt(s) (first: failed (" in err

    folding["made"].clear()
    report = pose_with_sfm(data, SfmConfig(max_features=2048), accept_suspect=True)
    poses = _poses(data)
    assert report.verification.verdict == "suspect" and poses["verdict"] == "suspect" and poses["accepted"]
    assert poses["repair"]["attempt"] is None and [a["name"] for a in poses["repair"]["attempts"]] == made


def test_a_global_repair_that_passes_every_check_stays_suspect(data, monkeypatch):
    """Every incremental attempt folded, the global mapper's model not: it passes the checks but is not taken as a
    repair (`global_fallback`); the repair goes on to `exhaustive`, and the global model is the best kept."""
    real = sfm.map_images

    def fold_but_global(database_path, image_dir, output_dir, config, mapper="incremental", **kwargs):  # noqa: ANN001, ANN202
        mapped = real(database_path, image_dir, output_dir, config, mapper, **kwargs)
        if mapper != "global":
            fold_model(mapped.model_path, BLOCK)
        return mapped

    monkeypatch.setattr(sfm, "map_images", fold_but_global)
    report = pose_with_sfm(data, SfmConfig(max_features=2048), accept_suspect=True)
    poses = _poses(data)
    attempts = {a["name"]: a for a in poses["repair"]["attempts"]}
    assert list(attempts)[-2:] == ["global", "exhaustive"]  # it went on after the global model
    assert attempts["global"]["verdict"] == "suspect" and attempts["global"]["failed_checks"] == ["global_fallback"]
    assert attempts["exhaustive"]["verdict"] == "failed" and poses["repair"]["attempt"] is None
    assert report.verification.verdict == "suspect" and poses["verdict"] == "suspect" and poses["accepted"]
    assert poses["mapper"] == "global"  # the best of them: suspect before failed
    fallback = next(c for c in poses["checks"] if c["name"] == "global_fallback")
    assert not fallback["passed"] and "--mapper global" in fallback["message"]


# ------------------------------------------------------------------------------------- --mapper
def test_the_global_mapper_is_recorded(data):
    report = pose_with_sfm(data, SfmConfig(max_features=2048, mapper="global"))
    poses = _poses(data)
    assert report.verification.verdict == "ok" and poses["mapper"] == "global" and report.sfm.mapper == "global"
    assert [a["name"] for a in poses["repair"]["attempts"]] == ["first"] and poses["repair"]["attempt"] == "first"
    assert poses["repair"]["attempts"][0]["mapper"] == "global" and poses["timings_s"]["map"] > 0
    assert poses["timings_s"]["repair"] == 0


def _cli(*args: object) -> CliResult:
    return run_cli(*args, columns=200)


def test_run_takes_the_mapper_and_refuses_an_unknown_one(capture, tmp_path):
    out = tmp_path / "out"
    run = _cli(
        "run",
        capture / "truth" / "video.mp4",
        "-o",
        out,
        "--until",
        "poses",
        "--max-features",
        "2048",
        "--mapper",
        "global",
    )
    assert run.returncode == 0, run.stderr
    assert _poses(out)["mapper"] == "global"
    bad = _cli("poses", out, "--mapper", "bundle")
    assert bad.returncode == 1 and "--mapper must be one of auto, incremental, global" in bad.stderr
