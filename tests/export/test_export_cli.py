"""`nerftwin export cloud|grid|mesh` and `plan contact` on a real (briefly trained) run folder."""

import json

import numpy as np
import pytest
import torch
import trimesh
from robust_helpers import assert_clean_error, run_cli

from nerftwin.io.grid import read_density_grid
from nerftwin.io.ply import read_ply
from nerftwin.scene.dataset import load_dataset
from nerftwin.synthetic import write_synthetic
from nerftwin.train.trainer import TrainConfig, train


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    write_synthetic("object", root / "data", size=32, views=17, supersample=1)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        train(
            load_dataset(root / "data"),
            root / "run",
            TrainConfig(model="fast", max_steps=150, batch_size=2048, precrop_steps=0, lr_decay_steps=10_000),
            {"resolution_start": 24, "resolution": 40, "upsample_steps": "80"},
        )
    finally:
        torch.set_num_threads(threads)
    return root / "run"


@pytest.mark.slow(55)
def test_grid_mesh_cloud_and_plan(run, tmp_path):
    grid = run_cli("export", "grid", run, "-o", tmp_path / "density.npz", "--resolution", "40")
    assert grid.returncode == 0, grid.stderr
    g = read_density_grid(tmp_path / "density.npz")
    np.testing.assert_allclose(g.bbox_min, [-0.3, -0.3, -0.3])  # the scene box, world units
    np.testing.assert_allclose(g.bbox_max, [0.3, 0.3, 0.3])
    mesh = run_cli("export", "mesh", run, "-o", tmp_path / "part.glb", "--resolution", "40", "--largest-component")
    assert mesh.returncode == 0, mesh.stderr
    part = trimesh.load(tmp_path / "part.glb", force="mesh")
    extent = part.bounds[1] - part.bounds[0]
    assert 0.3 < extent.max() < 0.6  # the bar with its ball ends is 0.49 m long
    cloud = run_cli(
        "export", "cloud", run, "-o", tmp_path / "cloud.ply", "--normals", "--bbox", "-0.3,-0.3,-0.3,0.3,0.3,0.3"
    )
    assert cloud.returncode == 0, cloud.stderr
    points = read_ply(tmp_path / "cloud.ply")
    assert len(points) > 100 and points.normals is not None and (np.abs(points.xyz) <= 0.3 + 1e-6).all()
    plan = run_cli("plan", "contact", run, "-o", tmp_path / "waypoints.json", "--resolution", "40", "--step", "0.3")
    assert plan.returncode == 0, plan.stderr
    direction = np.array(json.loads((tmp_path / "waypoints.json").read_text())["direction"])
    assert abs(direction @ np.array([np.cos(np.pi / 6), np.sin(np.pi / 6), 0.0])) > np.cos(np.deg2rad(5))


def test_export_errors(run, tmp_path):
    """In-process (the console entry point, as `nerftwin` runs it): one error line, exit 1, nothing written."""
    missing = run_cli("export", "grid", tmp_path, "-o", tmp_path / "d.npz")
    assert_clean_error(missing, "no checkpoint")
    outside = run_cli("export", "mesh", run, "-o", tmp_path / "m.glb", "--bbox", "5,5,5,6,6,6")
    assert_clean_error(outside, "outside the scene box")
    inverted = run_cli("export", "cloud", run, "-o", tmp_path / "c.ply", "--bbox", "1,1,1,0,0,0")
    assert_clean_error(inverted, "below max")
    nothing = run_cli("export", "cloud", run, "-o", tmp_path / "c.ply", "--bbox", "0.29,0.29,0.29,0.3,0.3,0.3")
    assert_clean_error(nothing, "no point survived")
    assert not list(tmp_path.iterdir())


def test_poisson_mesh_from_the_cli(run, tmp_path):
    pytest.importorskip(
        "open3d", exc_type=ImportError
    )  # also a broken install (a missing system library such as libusb)
    made = run_cli(
        "export",
        "mesh",
        run,
        "-o",
        tmp_path / "part.ply",
        "--method",
        "poisson",
        "--poisson-depth",
        "7",
        "--largest-component",
    )
    assert made.returncode == 0, made.stderr
    assert "Poisson" in made.stdout
    part = trimesh.load(tmp_path / "part.ply", force="mesh")
    assert (part.bounds[0] >= -0.3 - 1e-6).all() and (part.bounds[1] <= 0.3 + 1e-6).all()  # cropped to the scene box
    assert 0.3 < (part.bounds[1] - part.bounds[0]).max() < 0.6


def test_cloud_leaves_out_the_box_faces(run, tmp_path):
    """A bounded scene's faces carry the painted world beyond the box: the default cloud stays 1 % of
    the box's longest side (0.6 m → 6 mm) inside them, and --bbox cannot bring them back."""
    made = run_cli("export", "cloud", run, "-o", tmp_path / "cloud.ply", "--outliers", "none")
    assert made.returncode == 0, made.stderr
    xyz = read_ply(tmp_path / "cloud.ply").xyz
    assert len(xyz) > 100 and (np.abs(xyz) <= 0.3 - 0.006 + 1e-6).all()
    thin = run_cli("export", "cloud", run, "-o", tmp_path / "thin.ply", "--bbox", "0.296,-0.3,-0.3,0.3,0.3,0.3")
    assert thin.returncode == 1 and "faces" in thin.stderr and not (tmp_path / "thin.ply").exists()


def test_seen_only_drops_hidden_and_empty_space_faces(run, tmp_path):
    """``seen_faces``: the part's outside is seen; a surface inside a ball end and one in empty space are not."""
    from nerftwin.export.fromrun import export_mesh, seen_faces
    from nerftwin.export.mesh import MeshConfig
    from nerftwin.synthetic.scenes import OBJECT_AXIS
    from nerftwin.train.checkpoint import load_checkpoint

    ckpt = load_checkpoint(run)
    part, _ = export_mesh(ckpt, MeshConfig(resolution=40, largest_component=True))  # the bar with its ball ends
    assert seen_faces(ckpt, part.vertices, part.faces).mean() > 0.5
    inner = trimesh.creation.icosphere(subdivisions=1, radius=0.003)
    hidden = inner.vertices + 0.2 * OBJECT_AXIS  # at the centre of the 4.5 cm ball end
    floating = inner.vertices + np.array([0.0, 0.0, 0.2])  # 20 cm above the part, where nothing is
    assert not seen_faces(ckpt, hidden, inner.faces, tolerance=0.0).any()  # 32-px views: half a pixel is 1.2 cm
    assert not seen_faces(ckpt, floating, inner.faces).any()
    culled, _ = export_mesh(ckpt, MeshConfig(resolution=40, seen_only=True, largest_component=True))
    assert 0.5 * len(part.faces) < len(culled.faces) < len(part.faces)
    done = run_cli(
        "export", "mesh", run, "-o", tmp_path / "seen.ply", "--resolution", "40", "--seen-only", "--largest-component"
    )
    assert done.returncode == 0, done.stderr
    assert len(trimesh.load(tmp_path / "seen.ply", force="mesh").faces) == len(culled.faces)


def test_supersampled_cloud_is_denser_on_the_same_surface(run, tmp_path):
    """--supersample 2 renders 4 rays a pixel: about 4 times the points, as near the true surface as
    the plain cloud's and covering it more closely."""
    from scipy.spatial import cKDTree

    flags = ("--outliers", "none", "--spread-ratio", "0", "--num-points", "10000000")
    plain = run_cli("export", "cloud", run, "-o", tmp_path / "plain.ply", *flags)
    dense = run_cli("export", "cloud", run, "-o", tmp_path / "dense.ply", "--supersample", "2", *flags)
    assert plain.returncode == 0 and dense.returncode == 0, plain.stderr + dense.stderr
    a, b = read_ply(tmp_path / "plain.ply").xyz.astype(float), read_ply(tmp_path / "dense.ply").xyz.astype(float)
    assert 3.5 < len(b) / len(a) < 4.5
    truth = read_ply(run.parent / "data" / "gt" / "points.ply").xyz.astype(float)
    to_truth = [np.median(cKDTree(truth).query(x)[0]) for x in (a, b)]
    coverage = [np.median(cKDTree(x).query(truth)[0]) for x in (a, b)]
    assert to_truth[1] < 1.2 * to_truth[0] and coverage[1] < 0.8 * coverage[0]
    bad = run_cli("export", "cloud", run, "-o", tmp_path / "bad.ply", "--supersample", "0")
    assert (
        bad.returncode == 1 and "--supersample must be at least 1" in bad.stderr and not (tmp_path / "bad.ply").exists()
    )
