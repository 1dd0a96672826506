"""Bad point clouds and absurd options to `nerftwin isolate` / `compare` / `plan`: one line naming
the file or option, exit 1, and no summary.json / object file / output that looks complete."""

import errno
import struct
import tracemalloc

import numpy as np
import pytest
from robust_helpers import assert_clean_error, assert_no_result, coloured_cloud, ply_header, run_cli, write_cloud

from nerftwin.io.ply import PointCloud, read_ply, write_ply


def isolate(cloud, out, *extra):
    return run_cli("isolate", cloud, "-o", out, "--eps", "0.03", "--min-points", "5", *extra)


def assert_no_objects(out):
    assert_no_result(out, "summary.json", "object_000.ply", "hsv.png", "clusters.png")


def test_ply_with_a_bad_header(tmp_path):
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex three\nend_header\n")
    assert_clean_error(isolate(tmp_path / "bad.ply", tmp_path / "obj"), tmp_path / "bad.ply", hint="not a readable PLY")
    assert_no_objects(tmp_path / "obj")


def test_ply_that_is_not_a_ply(tmp_path):
    (tmp_path / "cloud.ply").write_text("x y z\n0 0 0\n")
    assert_clean_error(isolate(tmp_path / "cloud.ply", tmp_path / "obj"), tmp_path / "cloud.ply", hint="expected 'ply'")
    assert_no_objects(tmp_path / "obj")


def test_empty_ply_file(tmp_path):
    (tmp_path / "empty.ply").write_bytes(b"")
    assert_clean_error(isolate(tmp_path / "empty.ply", tmp_path / "obj"), tmp_path / "empty.ply", hint="0 bytes")
    assert_no_objects(tmp_path / "obj")


def test_ply_with_a_truncated_body(tmp_path):
    good = write_cloud(tmp_path / "good.ply").read_bytes()
    (tmp_path / "cut.ply").write_bytes(good[: len(good) - 100])
    assert_clean_error(isolate(tmp_path / "cut.ply", tmp_path / "obj"), tmp_path / "cut.ply", hint="truncated")
    assert_no_objects(tmp_path / "obj")


def test_ascii_ply_with_fewer_rows_than_its_count(tmp_path):
    body = "".join(f"{i * 0.01} 0 0 200 30 30\n" for i in range(5))
    (tmp_path / "short.ply").write_bytes(ply_header(9, "ascii") + body.encode())
    assert_clean_error(isolate(tmp_path / "short.ply", tmp_path / "obj"), tmp_path / "short.ply", hint="truncated")
    assert_no_objects(tmp_path / "obj")


def test_ascii_ply_with_more_values_per_row(tmp_path):
    body = "".join(f"{i * 0.01} 0 0 200 30 30 7 7\n" for i in range(5))
    (tmp_path / "wide.ply").write_bytes(ply_header(5, "ascii") + body.encode())
    assert_clean_error(isolate(tmp_path / "wide.ply", tmp_path / "obj"), tmp_path / "wide.ply")
    assert_no_objects(tmp_path / "obj")


def test_ply_without_colour(tmp_path):
    cloud = coloured_cloud()
    write_ply(tmp_path / "grey.ply", PointCloud(cloud.xyz))
    assert_clean_error(isolate(tmp_path / "grey.ply", tmp_path / "obj"), tmp_path / "grey.ply", hint="no colours")
    assert_no_objects(tmp_path / "obj")


def test_ply_without_positions(tmp_path):
    (tmp_path / "nopos.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float a\nend_header\n1\n")
    assert_clean_error(isolate(tmp_path / "nopos.ply", tmp_path / "obj"), tmp_path / "nopos.ply", hint="no x, y, z")
    assert_no_objects(tmp_path / "obj")


def test_empty_cloud(tmp_path):
    write_ply(tmp_path / "none.ply", PointCloud(np.zeros((0, 3)), np.zeros((0, 3), np.uint8)))
    assert_clean_error(isolate(tmp_path / "none.ply", tmp_path / "obj"), tmp_path / "none.ply", hint="empty")
    assert_no_objects(tmp_path / "obj")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_cloud_with_non_finite_coordinates(tmp_path, bad):
    cloud = coloured_cloud()
    cloud.xyz[7, 1] = bad
    write_ply(tmp_path / "nan.ply", cloud)
    assert_clean_error(isolate(tmp_path / "nan.ply", tmp_path / "obj"), tmp_path / "nan.ply", hint="NaN or infinite")
    assert_no_objects(tmp_path / "obj")


@pytest.mark.parametrize(
    "option, value", [("--eps", "-0.02"), ("--min-points", "0"), ("--recover-radius", "0"), ("--max-memory", "-1")]
)
def test_absurd_isolate_options(tmp_path, option, value):
    cloud = write_cloud(tmp_path / "c.ply")
    assert_clean_error(isolate(cloud, tmp_path / "obj", option, value), option)
    assert_no_objects(tmp_path / "obj")


def test_header_claiming_50_million_points_is_refused_without_reading(tmp_path):
    path = tmp_path / "huge.ply"
    path.write_bytes(ply_header(50_000_000) + struct.pack("<fffBBB", 0, 0, 0, 1, 2, 3) * 1000)
    tracemalloc.start()
    result = isolate(path, tmp_path / "obj")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert_clean_error(result, path, "50000000", hint="truncated")
    assert peak < 50e6  # 50 M points would be 750 MB; nothing of that size was allocated
    assert_no_objects(tmp_path / "obj")


def test_cloud_over_the_memory_limit_is_downsampled_with_a_warning(tmp_path):
    cloud = write_cloud(tmp_path / "c.ply", coloured_cloud(4000))
    with pytest.warns(Warning, match="random 1,000 of them"):
        small = read_ply(cloud, max_points=1000)
    assert len(small) == 1000 and len({tuple(p) for p in small.xyz}) == 1000  # distinct points of the original
    original = {tuple(p) for p in read_ply(cloud).xyz}
    assert all(tuple(p) in original for p in small.xyz)


def test_disk_full_while_writing_an_object(tmp_path, monkeypatch):
    import plyfile

    cloud = write_cloud(tmp_path / "c.ply", coloured_cloud(600))
    real_write = plyfile.PlyData.write

    def full_disk(self, stream):
        real_write(self, stream)
        with open(stream, "r+b") as f:  # keep only half of what was written, as a full disk would
            f.truncate(max(1, f.seek(0, 2) // 2))
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(plyfile.PlyData, "write", full_disk)
    result = isolate(cloud, tmp_path / "obj")
    assert_clean_error(result, tmp_path / "obj" / "object_000.ply", hint="free disk space")
    assert_no_objects(tmp_path / "obj")


def test_compare_empty_cloud(tmp_path):
    a = write_cloud(tmp_path / "a.ply")
    write_ply(tmp_path / "b.ply", PointCloud(np.zeros((0, 3))))
    result = run_cli("compare", a, tmp_path / "b.ply", "-o", tmp_path / "cmp.json")
    assert_clean_error(result, "b.ply", hint="empty")
    assert_no_result(tmp_path, "cmp.json")


def test_compare_negative_fscore_tau(tmp_path):
    a = write_cloud(tmp_path / "a.ply")
    result = run_cli("compare", a, a, "--fscore-tau", "-0.01", "-o", tmp_path / "cmp.json")
    assert_clean_error(result, "--fscore-tau")
    assert_no_result(tmp_path, "cmp.json")


def density_npz(path):
    from nerftwin.io.grid import DensityGrid, write_density_grid

    density = np.zeros((8, 8, 8), np.float32)
    density[3:5, 3:5, 2:6] = 50.0
    write_density_grid(path, DensityGrid(density, np.zeros(3), np.ones(3)))
    return path


def test_plan_contact_bbox_min_above_max(tmp_path):
    grid = density_npz(tmp_path / "density.npz")
    result = run_cli("plan", "contact", grid, "--bbox", "0.9,0,0,0.1,1,1", "-o", tmp_path / "waypoints.json")
    assert_clean_error(result, "--bbox", hint="below max")
    assert_no_result(tmp_path, "waypoints.json", "waypoints.png")


def test_plan_capture_zero_rings(tmp_path):
    result = run_cli("plan", "capture", "--bbox", "0,0,0,1,1,1", "--latitudes", "0", "-o", tmp_path / "poses.json")
    assert_clean_error(result, "latitudes")
    assert_no_result(tmp_path, "poses.json")
