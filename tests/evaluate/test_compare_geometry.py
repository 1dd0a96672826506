"""Mesh and cloud inputs: formats, area-uniform sampling, clear errors on bad files."""

import numpy as np
import pytest
import trimesh

from nerftwin.errors import FormatError, InputError
from nerftwin.evaluate.geometry import load_geometry, sample_mesh
from nerftwin.io.ply import PointCloud, write_ply


def test_mesh_sampling_is_uniform_by_area():
    # Two triangles in z = 0 with areas 0.5 and 4.5: 10 % and 90 % of the samples.
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [8, 0, 0], [5, 3, 0]], dtype=float)
    mesh = trimesh.Trimesh(vertices, [[0, 1, 2], [3, 4, 5]], process=False)
    cloud = sample_mesh(mesh, 20_000, seed=0)
    share_small = np.mean(cloud.xyz[:, 0] < 2.0)
    assert share_small == pytest.approx(0.1, abs=0.01)
    np.testing.assert_allclose(np.abs(cloud.normals[:, 2]), 1.0, atol=1e-6)
    np.testing.assert_allclose(cloud.xyz[:, 2], 0.0, atol=1e-12)
    with pytest.raises(InputError):
        sample_mesh(mesh, 0)


@pytest.mark.parametrize("suffix", [".obj", ".glb", ".ply", ".stl", ".off"])
def test_every_mesh_format_loads_as_samples_on_the_surface(tmp_path, suffix):
    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    path = tmp_path / f"box{suffix}"
    box.export(path)
    geometry = load_geometry(path, samples=3000, seed=1)
    assert geometry.kind == "mesh" and len(geometry.cloud) == 3000 and geometry.n_faces == 12
    assert geometry.area == pytest.approx(2 * (2 + 3 + 6))
    # Every sample lies on the box surface: one coordinate at its half-extent.
    on_face = np.isclose(np.abs(geometry.cloud.xyz), [0.5, 1.0, 1.5], atol=1e-5).any(axis=1)
    assert on_face.all()


def test_ply_cloud_loads_as_points(tmp_path):
    xyz = np.random.default_rng(0).normal(size=(100, 3)).astype(np.float32)
    write_ply(tmp_path / "c.ply", PointCloud(xyz))
    geometry = load_geometry(tmp_path / "c.ply")
    assert geometry.kind == "points" and geometry.n_faces == 0
    np.testing.assert_array_equal(geometry.cloud.xyz, xyz)


def test_bad_inputs_fail_clearly(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_geometry(tmp_path / "missing.ply")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(InputError, match="use a .ply point cloud"):
        load_geometry(tmp_path / "notes.txt")
    (tmp_path / "bad.ply").write_bytes(b"this is not a ply file")
    with pytest.raises(FormatError, match="not a PLY"):
        load_geometry(tmp_path / "bad.ply")
    (tmp_path / "bad.glb").write_bytes(b"glTF\x02\x00\x00\x00garbage")
    with pytest.raises(FormatError):
        load_geometry(tmp_path / "bad.glb")
    (tmp_path / "empty.obj").write_text("# no faces\nv 0 0 0\nv 1 0 0\n")
    with pytest.raises(FormatError, match="no faces"):
        load_geometry(tmp_path / "empty.obj")
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False)
    flat.export(tmp_path / "flat.obj")
    with pytest.raises(FormatError, match="non-zero area"):
        load_geometry(tmp_path / "flat.obj")
