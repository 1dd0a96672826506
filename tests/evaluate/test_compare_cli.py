"""The compare stage end to end: library pipeline, heatmap outputs, and `nerftwin compare`."""

import json

import numpy as np
import pytest
import trimesh
from robust_helpers import CliResult, run_cli

from nerftwin.errors import InputError
from nerftwin.evaluate.clouds import nearest_distances_brute, normalization, trim_to_equal
from nerftwin.evaluate.compare import CompareConfig, compare_clouds, compare_files
from nerftwin.evaluate.emd import emd_exact
from nerftwin.io.ply import PointCloud, read_ply, write_ply
from nerftwin.synthetic import build_scene


def nerftwin(*args: str) -> CliResult:
    return run_cli(*args, columns=200)


def test_pipeline_follows_001_normalise_then_trim():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(900, 3)) * 2.0 + 5.0
    b = rng.normal(size=(700, 3))
    result = compare_clouds(a, b, CompareConfig(normalize="unit", trim_to_equal=True, emd="exact", fscore_tau=0.1))
    # The same steps by hand.
    an, bn = normalization(a, "unit").apply(a), normalization(b, "unit").apply(b)
    ka, kb = trim_to_equal(an, bn)
    an, bn = an[ka], bn[kb]
    d_ab, d_ba = nearest_distances_brute(an, bn)[0], nearest_distances_brute(bn, an)[0]
    s = result.summary
    assert (s["n_a"], s["n_b"], s["n_a_input"], s["trimmed"]) == (700, 700, 900, {"a": 200, "b": 0})
    assert s["chamfer"] == pytest.approx(d_ab.mean() + d_ba.mean(), rel=1e-9)
    assert s["chamfer_squared"] == pytest.approx(np.mean(d_ab**2) + np.mean(d_ba**2), rel=1e-9)
    assert s["fscore"]["precision"] == pytest.approx(np.mean(d_ab <= 0.1))
    assert s["emd"] == pytest.approx(emd_exact(an, bn).emd, rel=1e-9) and s["emd_method"] == "exact"
    assert set(s["fscore"]) == {"tau", "f", "precision", "recall"}
    assert "Euclidean" in s["chamfer_definition"] and "squared" not in s["chamfer_definition"]
    json.dumps(s)  # JSON-ready


def test_signed_deviation_follows_the_reference_normals():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    pts, face = trimesh.sample.sample_surface(sphere, 4000, seed=0)
    normals = sphere.face_normals[face]
    outside = compare_clouds(pts * 1.01, pts, CompareConfig(emd="none"), b_normals=normals)
    inside = compare_clouds(pts * 0.99, pts, CompareConfig(emd="none"), b_normals=normals)
    assert np.median(outside.signed_ab) == pytest.approx(0.01, rel=0.05)
    assert np.median(inside.signed_ab) == pytest.approx(-0.01, rel=0.05)
    assert outside.summary["emd"] is None and outside.summary["emd_method"] == "none"


def test_compare_files_writes_heatmap_and_histogram(tmp_path):
    rng = np.random.default_rng(1)
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    box.export(tmp_path / "cad.obj")
    scan, _ = trimesh.sample.sample_surface(box, 3000, seed=2)
    scan = scan[np.argsort(-scan[:, 2], kind="stable")]  # top face first
    scan = scan + rng.normal(scale=0.003, size=scan.shape)
    scan[:30] += [0.0, 0.0, 0.2]  # a bump on the top face
    write_ply(tmp_path / "scan.ply", PointCloud(scan))
    result = compare_files(
        tmp_path / "scan.ply",
        tmp_path / "cad.obj",
        CompareConfig(samples=20_000, emd="none"),
        heatmap=tmp_path / "dev.ply",
    )
    heat = read_ply(tmp_path / "dev.ply")
    assert (tmp_path / "dev_histogram.png").stat().st_size > 1000
    assert result.summary["histogram"].endswith("dev_histogram.png")
    assert len(heat) == 3000 and heat.rgb is not None
    np.testing.assert_allclose(heat.extra["deviation"], result.d_ab, rtol=1e-6)
    assert "signed_deviation" in heat.extra
    assert heat.extra["deviation"][:30].min() > 0.1 > np.median(heat.extra["deviation"])
    # Colours run along the colormap: the bump (clipped at the top) differs from typical points.
    assert not np.array_equal(heat.rgb[0], heat.rgb[2000])
    assert np.median(heat.extra["signed_deviation"][:30]) > 0.1
    assert result.summary["inputs"]["b"]["kind"] == "mesh"
    with pytest.raises(InputError, match=".ply"):
        compare_files(tmp_path / "scan.ply", tmp_path / "cad.obj", heatmap=tmp_path / "dev.png")


def test_config_is_validated():
    pts = np.zeros((3, 3)) + np.arange(3)[:, None]
    for bad in (
        {"normalize": "x"},
        {"emd": "x"},
        {"align": "x"},
        {"align_init": "x"},
        {"fscore_tau": 0.0},
        {"samples": 0},
        {"emd_cells": 0},
        {"heatmap_max": -1.0},
    ):
        with pytest.raises(InputError):
            compare_clouds(pts, pts, CompareConfig(**bad))


def test_cli_compare_aligns_the_moved_object_and_prints_json(tmp_path):
    scene = build_scene("object")
    rng = np.random.default_rng(3)
    ref = scene.sample_surfaces(1e5, rng)["xyz"]
    part = scene.sample_surfaces(3e4, rng)["xyz"]
    c, s = np.cos(np.radians(7.0)), np.sin(np.radians(7.0))
    moved = part @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + [0.02, 0.01, -0.01]
    write_ply(tmp_path / "ref.ply", PointCloud(ref))
    write_ply(tmp_path / "moved.ply", PointCloud(moved))
    result = nerftwin(
        "compare",
        str(tmp_path / "moved.ply"),
        str(tmp_path / "ref.ply"),
        "--align",
        "icp",
        "--align-init",
        "identity",
        "--emd",
        "sliced",
        "--fscore-tau",
        "0.005",
        "--heatmap",
        str(tmp_path / "h.ply"),
        "-o",
        str(tmp_path / "c.json"),
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary == json.loads((tmp_path / "c.json").read_text()) | {"seconds": summary["seconds"]}
    for key in ("chamfer", "emd", "fscore", "n_a", "n_b", "chamfer_squared", "emd_method"):
        assert key in summary
    assert summary["align"]["rotation_deg"] == pytest.approx(7.0, abs=0.5)
    assert summary["fscore"]["f"] > 0.95 and summary["emd_method"] == "sliced"
    assert (tmp_path / "h.ply").exists() and (tmp_path / "h_histogram.png").exists()
    unaligned = nerftwin(
        "compare", str(tmp_path / "moved.ply"), str(tmp_path / "ref.ply"), "--emd", "none", "--fscore-tau", "0.005"
    )
    assert json.loads(unaligned.stdout)["chamfer"] > 3 * summary["chamfer"]


def test_cli_errors_are_one_line(tmp_path):
    xyz = np.random.default_rng(4).normal(size=(10, 3)).astype(np.float32)
    xyz[3] = np.nan
    write_ply(tmp_path / "nan.ply", PointCloud(xyz))
    write_ply(tmp_path / "ok.ply", PointCloud(np.nan_to_num(xyz)))
    for args, message in (
        ([str(tmp_path / "nan.ply"), str(tmp_path / "ok.ply")], "--drop-nonfinite"),
        ([str(tmp_path / "missing.ply"), str(tmp_path / "ok.ply")], "not found"),
        ([str(tmp_path / "ok.ply"), str(tmp_path / "ok.ply"), "--emd", "fast"], "--emd must be one of"),
    ):
        result = nerftwin("compare", *args)
        assert result.returncode == 1, result.stderr
        assert result.stderr.startswith("error:") and message in result.stderr
        assert result.stderr.strip().count("\n") == 0
    dropped = nerftwin("compare", str(tmp_path / "nan.ply"), str(tmp_path / "ok.ply"), "--drop-nonfinite")
    assert dropped.returncode == 0 and json.loads(dropped.stdout)["n_a"] == 9
