"""`nerftwin isolate` as a user runs it: the output folder of DESIGN.md, and clear errors that leave
nothing behind that looks like a result."""

import json

import numpy as np
import pytest
from robust_helpers import CliResult, run_cli

from nerftwin.io.ply import PointCloud, read_ply, write_ply
from nerftwin.synthetic.clouds import tabletop_cloud


def nerftwin(*args: str) -> CliResult:
    return run_cli(*args, columns=200)


@pytest.fixture(scope="module")
def cloud_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("isolate") / "cloud.ply"
    truth = tabletop_cloud(n_points=60_000, seed=4)
    write_ply(path, truth.cloud)
    return path, truth


def test_isolate_writes_the_objects_folder(cloud_file, tmp_path):
    path, truth = cloud_file
    out = tmp_path / "objects"
    out.mkdir()
    write_ply(out / "object_007.ply", PointCloud(np.zeros((3, 3))))  # left over from an earlier run
    result = nerftwin("isolate", str(path), "-o", str(out), "--hsv", "auto")
    assert result.returncode == 0, result.stderr
    assert "4 object(s)" in result.stdout
    summary = json.loads((out / "summary.json").read_text())
    # DESIGN.md's keys
    assert set(summary) >= {"hsv", "dbscan", "recover", "objects", "removed"}
    assert set(summary["hsv"]) >= {"h", "s", "v", "auto"} and summary["hsv"]["auto"] is True
    assert summary["dbscan"]["eps"] == 0.02 and summary["dbscan"]["min_points"] == 10
    assert summary["recover"]["tau"] == 0.02 and summary["recover"]["method"] == "plane"
    assert set(summary["removed"]) >= {"background", "noise"}
    files = sorted(p.name for p in out.glob("object_*.ply"))
    assert files == ["object_000.ply", "object_001.ply", "object_002.ply", "object_003.ply"]  # the stale one is gone
    total = 0
    for item in summary["objects"]:
        assert set(item) >= {"file", "n_points", "centroid", "bbox_min", "bbox_max"}
        part = read_ply(out / item["file"])
        assert len(part) == item["n_points"] and part.rgb is not None and "label" in part.extra
        np.testing.assert_allclose(part.xyz.mean(axis=0), item["centroid"], atol=1e-5)
        np.testing.assert_allclose(part.xyz.min(axis=0), item["bbox_min"], atol=1e-6)
        total += len(part)
        # each file is one ground-truth object (the truth travels as the "label" property)
        assert np.bincount(part.extra["label"]).max() / len(part) >= 0.98
    assert total + summary["removed"]["background"] + summary["removed"]["noise"] == len(truth.cloud)
    sizes = [item["n_points"] for item in summary["objects"]]
    assert sizes == sorted(sizes, reverse=True)
    for picture in ("hsv.png", "clusters.png"):
        assert (out / picture).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_isolate_takes_the_papers_thresholds_and_options(cloud_file, tmp_path):
    path, truth = cloud_file
    small = tmp_path / "small.ply"  # these ranges keep this screen's green: cluster a small cloud
    write_ply(small, truth.cloud.subset(slice(0, 15_000)))
    out = tmp_path / "paper"
    result = nerftwin(
        "isolate",
        str(small),
        "-o",
        str(out),
        "--hsv-lower",
        "66,24,141",
        "--hsv-upper",
        "101,67,206",
        "--eps",
        "0.02",
        "--min-points",
        "10",
        "--recover",
        "radius",
        "--recover-radius",
        "0.02",
        "--objects",
        "largest",
        "--min-object-points",
        "50",
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [summary["hsv"][k] for k in ("h", "s", "v", "auto")] == [[66, 101], [24, 67], [141, 206], False]
    assert len(summary["objects"]) == 1 and summary["recover"]["method"] == "radius"


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--hsv-lower", "180,24,141", "--hsv-upper", "101,67,206"], "--hsv-lower: H = 180 is outside 0–179"),
        (["--hsv-lower", "66,24,141"], "both"),
        (["--hsv", "green"], "--hsv must be 'auto'"),
        (["--eps", "0"], "--eps must be positive"),
        (["--hsv-lower", "0,0,0", "--hsv-upper", "179,255,255"], "remove all"),
    ],
)
def test_isolate_errors_leave_no_result(cloud_file, tmp_path, extra, message):
    path, _ = cloud_file
    out = tmp_path / "bad"
    result = nerftwin("isolate", str(path), "-o", str(out), *extra)
    assert result.returncode == 1, result.stderr
    assert message in result.stderr and result.stderr.strip().splitlines()[-1].startswith("error:")
    if out.exists():
        assert not (out / "summary.json").exists() and not list(out.glob("object_*.ply"))


def test_isolate_needs_colours_and_points(tmp_path):
    bare = tmp_path / "bare.ply"
    write_ply(bare, PointCloud(np.random.default_rng(0).normal(size=(100, 3))))
    result = nerftwin("isolate", str(bare), "-o", str(tmp_path / "o1"))
    assert result.returncode == 1 and "no colours" in result.stderr
    empty = tmp_path / "empty.ply"
    write_ply(empty, PointCloud(np.zeros((0, 3)), rgb=np.zeros((0, 3), np.uint8)))
    result = nerftwin("isolate", str(empty), "-o", str(tmp_path / "o2"))
    assert result.returncode == 1 and "empty" in result.stderr
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists()
