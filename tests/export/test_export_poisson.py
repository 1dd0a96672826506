"""Poisson meshing (``export mesh --method poisson``): Open3D is an optional extra, so the
reconstruction tests skip without it; the error saying how to get it is tested everywhere."""

import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree

from nerftwin.errors import InputError, NotAvailableError
from nerftwin.export.mesh import MeshConfig
from nerftwin.export.poisson import poisson_mesh
from nerftwin.synthetic import build_scene


def test_missing_open3d_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "open3d", None)  # import open3d → ImportError
    with pytest.raises(NotAvailableError, match="pip install"):
        poisson_mesh(np.random.default_rng(0).normal(size=(200, 3)), np.tile([0.0, 0.0, 1.0], (200, 1)))


def test_options_are_checked():
    with pytest.raises(InputError, match="--method"):
        MeshConfig(method="tsdf")
    with pytest.raises(InputError, match="--poisson-depth"):
        MeshConfig(method="poisson", poisson_depth=20)
    with pytest.raises(InputError, match="at least 100"):
        poisson_mesh(np.zeros((10, 3)), np.zeros((10, 3)))


def test_poisson_surface_of_exact_samples_matches_the_part():
    pytest.importorskip(
        "open3d", exc_type=ImportError
    )  # also a broken install (a missing system library such as libusb)
    scene = build_scene("object")
    samples = scene.sample_surfaces(400_000.0, np.random.default_rng(0))
    truth = scene.sample_surfaces(2_000_000.0, np.random.default_rng(1))["xyz"]
    box = (samples["xyz"].min(axis=0) - 0.02, samples["xyz"].max(axis=0) + 0.02)
    vertices, faces = poisson_mesh(samples["xyz"], samples["normal"], depth=8, trim=0.02, box=box)
    assert len(faces) > 1000 and faces.max() < len(vertices)
    assert ((vertices >= box[0]) & (vertices <= box[1])).all()
    import trimesh

    surface = trimesh.sample.sample_surface(trimesh.Trimesh(vertices, faces, process=False), 50_000, seed=0)[0]
    chamfer = cKDTree(truth).query(surface)[0].mean() + cKDTree(surface).query(truth)[0].mean()
    assert chamfer < 0.004  # the bar is 0.49 m long; a depth-8 octree has ~2 mm cells over it
