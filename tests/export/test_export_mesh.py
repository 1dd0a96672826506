import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from nerftwin.errors import InputError
from nerftwin.export.grid import GridConfig, sample_grid
from nerftwin.export.mesh import (
    MeshConfig,
    auto_threshold,
    largest_component,
    marching_cubes,
    mesh_from_grid,
    write_mesh,
)
from nerftwin.io.grid import DensityGrid
from nerftwin.synthetic import build_scene
from nerftwin.synthetic.field import AnalyticField


@pytest.fixture(scope="module")
def part():
    scene = build_scene("object")
    field = AnalyticField(scene, sigma=100.0)
    grid = sample_grid(
        field.density, np.array([-0.27, -0.18, -0.07]), np.array([0.27, 0.18, 0.07]), GridConfig(resolution=160)
    )
    truth = scene.sample_surfaces(2_000_000.0, np.random.default_rng(0))["xyz"]
    return field, grid, truth


def _chamfer(a: np.ndarray, b: np.ndarray) -> float:
    return float(cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())


def test_sphere_marching_cubes_hand_checked():
    lo, hi = np.full(3, -1.0), np.full(3, 1.0)
    grid = sample_grid(lambda p: 1.0 - np.linalg.norm(p, axis=1), lo, hi, GridConfig(resolution=41))
    verts, faces, normals = marching_cubes(grid, 0.5)  # the sphere of radius 0.5
    np.testing.assert_allclose(np.linalg.norm(verts, axis=1), 0.5, atol=1e-3)
    assert (np.einsum("ij,ij->i", normals, verts) > 0).all()  # outward = towards lower density
    sphere = trimesh.Trimesh(verts, faces)
    assert sphere.is_watertight and sphere.volume == pytest.approx(
        4 / 3 * np.pi * 0.5**3, rel=0.02
    )  # positive: outward winding


def test_part_mesh_matches_the_truth(part):
    field, grid, truth = part
    auto = auto_threshold(grid.density)
    assert auto == pytest.approx(np.sqrt(101.0) - 1.0)  # the log-scale midpoint of a {0, 100} grid
    mesh, level = mesh_from_grid(grid, MeshConfig(threshold=50.0), colour_fn=lambda p, n: field.rgb(p - 4e-3 * n))
    samples, _ = trimesh.sample.sample_surface(mesh.to_trimesh(), 100_000, seed=0)
    chamfer = _chamfer(samples, truth)
    assert chamfer < 0.002  # 3.4 mm grid spacing; the export issue's bar for a trained field is 3 mm
    assert mesh.to_trimesh().is_watertight
    # vertex colours from the field: the bar is orange, the ends purple
    orange = np.array(build_scene("object").objects[0].colour)
    near_centre = np.linalg.norm(mesh.vertices, axis=1) < 0.05
    np.testing.assert_allclose(np.median(mesh.vertex_colors[near_centre], axis=0), orange, atol=0.02)


def test_decimation_and_islands(part):
    field, grid, truth = part
    density = grid.density.copy()
    density[2:5, 2:5, 2:5] = 100.0  # a floater in a corner
    noisy = DensityGrid(density, grid.bbox_min, grid.bbox_max)
    mesh, _ = mesh_from_grid(noisy, MeshConfig(threshold=50.0))
    keep = largest_component(mesh.vertices, mesh.faces)
    assert 0 < (~keep).sum() < 0.05 * len(keep)
    clean, _ = mesh_from_grid(noisy, MeshConfig(threshold=50.0, largest_component=True, target_faces=5000))
    assert len(clean.faces) <= 5200
    samples, _ = trimesh.sample.sample_surface(clean.to_trimesh(), 50_000, seed=0)
    assert _chamfer(samples, truth) < 0.004


def test_texture_bake_and_formats(tmp_path, part):
    field, grid, _ = part
    colour = lambda p, n: field.rgb(p - 4e-3 * n)  # noqa: E731
    mesh, _ = mesh_from_grid(
        grid, MeshConfig(threshold=50.0, target_faces=3000, texture=True, texture_size=256), colour_fn=colour
    )
    assert mesh.uv is not None and mesh.texture.shape == (256, 256, 3)
    # the texture looked up at each vertex's UV reproduces the field's colour there
    px = np.clip(np.round(mesh.uv[:, 0] * 255).astype(int), 0, 255)
    py = np.clip(np.round((1 - mesh.uv[:, 1]) * 255).astype(int), 0, 255)
    normals = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).vertex_normals
    err = np.abs(mesh.texture[py, px] - colour(mesh.vertices, normals)).max(axis=1)
    assert np.median(err) < 0.05
    for suffix in (".glb", ".obj", ".ply", ".stl"):
        path = write_mesh(tmp_path / f"part{suffix}", mesh)
        loaded = trimesh.load(path, force="mesh")
        assert len(loaded.faces) == len(mesh.faces), suffix
    glb = trimesh.load(tmp_path / "part.glb", force="mesh")
    assert glb.visual.material.baseColorTexture.size == (256, 256)
    assert (tmp_path / "part.mtl").is_file()


def test_errors(tmp_path):
    flat = DensityGrid(np.zeros((4, 4, 4)), np.zeros(3), np.ones(3))
    with pytest.raises(InputError, match="constant"):
        auto_threshold(flat.density)
    with pytest.raises(InputError, match="outside"):
        mesh_from_grid(flat, MeshConfig(threshold=1.0))
    from nerftwin.export.mesh import Mesh

    with pytest.raises(InputError, match="not supported"):
        write_mesh(tmp_path / "m.fbx", Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]])))
    with pytest.raises(InputError, match="no faces"):
        write_mesh(tmp_path / "m.glb", Mesh(np.zeros((3, 3)), np.zeros((0, 3), dtype=int)))
    assert not list(tmp_path.iterdir())
