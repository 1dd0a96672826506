"""`nerftwin run` on a tiny posed synthetic tabletop: stages, outputs, skipping, reruns, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from nerftwin.errors import InputError
from nerftwin.pipeline.config import RunConfig
from nerftwin.pipeline.runner import detect_input, run_pipeline
from nerftwin.synthetic import write_synthetic


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("capture")
    write_synthetic("tabletop", root, size=40, views=16, texture=True)
    return root


def _config(**changes) -> RunConfig:  # noqa: ANN003
    base = {"train_steps": 40, "mesh_resolution": 32, "num_points": 20_000, "report": False, "device": "cpu"}
    return RunConfig(**{**base, **changes})


def _statuses(report) -> dict[str, str]:  # noqa: ANN001
    return {stage.name: stage.status for stage in report.stages}


@pytest.fixture(scope="module")
def first_run(capture: Path, tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201
    out = tmp_path_factory.mktemp("run")
    return out, run_pipeline(capture, out, _config())


@pytest.mark.slow(45)
def test_posed_input_runs_every_stage_after_poses(first_run) -> None:  # noqa: ANN001
    out, report = first_run
    assert _statuses(report) == {name: "ran" for name in ("train", "eval", "cloud", "isolate", "meshes")}
    for rel in ("run/checkpoint.pt", "run/eval.json", "cloud.ply", "objects/summary.json", "mesh.glb", "manifest.json"):
        assert (out / rel).is_file(), rel
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["kind"] == "posed"
    assert {s["status"] for s in manifest["stages"].values()} == {"done"}
    assert report.summary("train")["steps"] == 40
    assert (
        json.loads((out / "run" / "config.json").read_text())["model_config"]["sh_degree"] == 0
    )  # tabletop: view-independent colour
    # the synthetic tabletop is metric: DBSCAN used the paper's 0.02 m
    assert report.summary("isolate")["eps"] == pytest.approx(0.02)


def test_rerun_skips_complete_stages(first_run, capture: Path) -> None:  # noqa: ANN001
    out, _ = first_run
    checkpoint = (out / "run" / "checkpoint.pt").stat().st_mtime_ns
    again = run_pipeline(capture, out, _config())
    assert set(_statuses(again).values()) == {"skipped"}
    assert (out / "run" / "checkpoint.pt").stat().st_mtime_ns == checkpoint
    assert again.summary("train")["steps"] == 40  # summaries come back from the manifest


def test_changed_option_reruns_that_stage_and_downstream_only(first_run, capture: Path) -> None:  # noqa: ANN001
    out, _ = first_run
    changed = run_pipeline(capture, out, _config(min_accumulation=0.6))
    assert _statuses(changed) == {
        "train": "skipped",
        "eval": "skipped",
        "cloud": "ran",
        "isolate": "ran",
        "meshes": "ran",
    }


def test_from_stage_forces_a_rerun(first_run, capture: Path) -> None:  # noqa: ANN001
    out, _ = first_run
    forced = run_pipeline(capture, out, _config(min_accumulation=0.6), from_stage="isolate")
    assert _statuses(forced) == {
        "train": "skipped",
        "eval": "skipped",
        "cloud": "skipped",
        "isolate": "ran",
        "meshes": "ran",
    }


def test_until_stops_after_the_stage(capture: Path, tmp_path: Path) -> None:
    report = run_pipeline(capture, tmp_path / "out", _config(train_steps=5), until="train")
    assert _statuses(report) == {"train": "ran"}
    assert not (tmp_path / "out" / "cloud.ply").exists()


def test_a_longer_training_budget_continues_the_run(capture: Path, tmp_path: Path) -> None:
    """More --train-steps on a finished run trains on from its checkpoint (not from scratch, not skipped); the same
    again skips."""
    import json as _json

    out = tmp_path / "out"
    run_pipeline(capture, out, _config(train_steps=5), until="eval")
    first_lines = (out / "run" / "train_log.jsonl").read_text().splitlines()
    longer = run_pipeline(capture, out, _config(train_steps=12), until="eval")
    assert _statuses(longer) == {"train": "ran", "eval": "ran"}
    assert longer.summary("train")["resumed"] is True and longer.summary("train")["steps"] == 12
    steps = [_json.loads(line)["step"] for line in (out / "run" / "train_log.jsonl").read_text().splitlines()]
    assert steps[: len(first_lines)] == [_json.loads(line)["step"] for line in first_lines] and max(steps) == 12
    assert set(_statuses(run_pipeline(capture, out, _config(train_steps=12), until="eval")).values()) == {"skipped"}


def test_detect_input_kinds(capture: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert detect_input(capture, out)[0] == "posed"
    assert detect_input(capture / "transforms.json", out)[0] == "posed"
    assert detect_input(capture / "images", out) == ("photos", out, out / "transforms.json")
    video = tmp_path / "clip.mp4"
    video.write_bytes(b"")
    assert detect_input(video, out)[0] == "video"


@pytest.mark.parametrize(
    ("changes", "until", "message"),
    [
        ({}, "bogus", "--until must be one of"),
        ({}, "frames", "has no frames stage"),
        ({"marker_size": 0.1}, None, "already posed"),
        ({"preset": "garden"}, None, "unknown preset"),
        ({"eps": -1.0}, None, "--eps must be positive"),
    ],
)
def test_bad_requests_fail_before_any_work(
    capture: Path, tmp_path: Path, changes: dict, until: str | None, message: str
) -> None:
    with pytest.raises(InputError, match=message):
        run_pipeline(capture, tmp_path / "out", _config(**changes), until=until)
    assert not (tmp_path / "out" / "run").exists()


def test_missing_input_names_what_to_give(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist; give a video"):
        run_pipeline(tmp_path / "nothing.mp4", tmp_path / "out", _config())


def test_sparse_scene_box_leaves_out_stray_points() -> None:
    import numpy as np

    from nerftwin.pipeline.stages import sparse_scene_box

    rng = np.random.default_rng(0)
    xyz = rng.uniform([-1, -2, 0], [1, 2, 0.5], size=(10_000, 3))
    xyz[:20] = 100.0  # 0.2 % wild triangulations
    box = sparse_scene_box(xyz, percentile=1.0, margin=0.1)
    # 1st..99th percentiles of a uniform box are 1 % of each side in; then 10 % of the longest side out
    longest = 4.0 * 0.98
    expected_lo = np.array([-1, -2, 0]) + 0.01 * np.array([2.0, 4.0, 0.5]) - 0.1 * longest
    np.testing.assert_allclose(box[0], expected_lo, atol=0.02)
    assert (box[1] < 10).all()
    with pytest.raises(InputError, match="sparse points"):
        sparse_scene_box(xyz[:3])


def test_room_preset_removes_by_words(tmp_path: Path) -> None:
    """The room preset ends with 001's removal (project mode, the test encoder): cleaned.ply + removal.json."""
    room = tmp_path / "room"
    write_synthetic("room", room, size=32, views=12, texture=True)
    report = run_pipeline(room, tmp_path / "out", _config(preset="room", encoder="test", train_steps=30))
    assert [s.name for s in report.stages] == ["train", "eval", "cloud", "remove", "meshes"]
    removal = json.loads((tmp_path / "out" / "removal.json").read_text())
    assert removal["n_points"] == report.summary("cloud")["n_points"]
    assert removal["n_kept"] + removal["n_removed"] == removal["n_points"]
    assert (tmp_path / "out" / "cleaned.ply").is_file()


def test_presets_fill_drop_on_planes() -> None:
    from nerftwin.pipeline.config import RunConfig, resolve

    assert (
        resolve(RunConfig(preset="tabletop")).drop_on_planes is True
    )  # a green screen: shadows and the marker lie on the floor
    assert resolve(RunConfig(preset="object")).drop_on_planes is False
    assert resolve(RunConfig(preset="tabletop", drop_on_planes=False)).drop_on_planes is False  # the user's word wins
    assert (
        resolve(RunConfig(preset="tabletop")).view_dependent is False
        and resolve(RunConfig(preset="object")).view_dependent is True
    )
