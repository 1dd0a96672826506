"""`nerftwin view`: the viser server of a run folder listens on 127.0.0.1 only, serves its page over
HTTP and holds one node per camera, cloud, object and mesh; viser missing is a clear error."""

from __future__ import annotations

import json
import socket
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner
from viewer_helpers import listeners

from nerftwin.cameras import look_at
from nerftwin.cli import app
from nerftwin.errors import InputError, NotAvailableError
from nerftwin.io.ply import PointCloud, read_ply, write_ply
from nerftwin.synthetic import write_synthetic


def run_folder(root: Path) -> Path:
    """transforms.json + images (synthetic), the ground-truth points as cloud.ply and sparse_pc.ply,
    two object clouds (by label) and two meshes (mesh.glb, object_000.glb)."""
    import trimesh

    out = root / "out"
    write_synthetic("tabletop", out, size=24, views=6, supersample=1)
    gt = read_ply(out / "gt" / "points.ply")
    write_ply(out / "cloud.ply", PointCloud(gt.xyz, gt.rgb))
    write_ply(out / "sparse_pc.ply", gt.subset(np.arange(0, len(gt), 50)))
    (out / "objects").mkdir()
    for k, label in enumerate(sorted(set(gt.extra["label"].tolist()) - {0})[:2]):
        write_ply(out / "objects" / f"object_{k:03d}.ply", gt.subset(gt.extra["label"] == label))
    trimesh.creation.box(extents=(0.1, 0.2, 0.3)).export(out / "objects" / "object_000.glb")
    trimesh.creation.icosphere(subdivisions=1, radius=0.5).export(out / "mesh.glb")
    return out


def test_viewer_serves_the_scene_on_localhost_only(tmp_path):
    pytest.importorskip("viser", reason="viser is not installed (pip install 'nerftwin[viewer]')")
    from nerftwin.viewer.server import start_viewer

    out = run_folder(tmp_path)
    viewer = start_viewer(out, port=0)
    try:
        assert viewer.host == "127.0.0.1" and viewer.port > 0 and viewer.url == f"http://127.0.0.1:{viewer.port}"
        if Path("/proc/net/tcp").is_file():
            assert listeners(viewer.port) == ["0100007F"]  # 127.0.0.1, and nothing on other addresses or IPv6
        with urllib.request.urlopen(viewer.url, timeout=20) as response:
            assert response.status == 200 and b"<html" in response.read().lower()
        n_views = len(json.loads((out / "transforms.json").read_text())["frames"])
        layers = viewer.layers.layers
        assert len(layers["cameras"]) == n_views == 6
        assert layers["cloud"] == ["/cloud"] and layers["sparse points"] == ["/sparse_pc"]
        assert layers["objects"] == ["/objects/object_000", "/objects/object_001"]
        assert layers["meshes"] == ["/meshes/mesh", "/meshes/object_000"]
        scene = viewer.server.scene
        for name in viewer.layers.names:
            assert scene.get_handle_by_name(name) is not None, name
        objects = [scene.get_handle_by_name(n) for n in layers["objects"]]
        assert all(h.visible for h in objects)
        viewer.controls["objects"].value = False  # the layer's checkbox hides every object
        assert not any(h.visible for h in objects)
    finally:
        viewer.stop()
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", viewer.port), timeout=2).close()


def test_frustum_pose_looks_where_the_camera_looks():
    pytest.importorskip("viser", reason="viser is not installed (pip install 'nerftwin[viewer]')")
    import viser.transforms as vtf

    from nerftwin.viewer.scene import frustum_pose

    c2w = look_at(np.array([1.0, -2.0, 1.5]), np.zeros(3))
    wxyz, position = frustum_pose(c2w)
    rotation = vtf.SO3(np.asarray(wxyz)).as_matrix()
    np.testing.assert_allclose(position, [1.0, -2.0, 1.5])
    forward = -np.array([1.0, -2.0, 1.5]) / np.linalg.norm([1.0, -2.0, 1.5])
    np.testing.assert_allclose(rotation[:, 2], forward, atol=1e-9)  # viser's +z (OpenCV forward) = our −z
    np.testing.assert_allclose(rotation[:, 1], -c2w[:3, 1], atol=1e-9)  # image down = −up


def test_missing_viser_is_a_clear_error(monkeypatch, tmp_path):
    from nerftwin.viewer.server import start_viewer

    monkeypatch.setitem(sys.modules, "viser", None)  # import viser now raises ImportError
    (tmp_path / "out").mkdir()
    with pytest.raises(NotAvailableError, match=r"pip install 'nerftwin\[viewer\]'"):
        start_viewer(tmp_path / "out")


def test_view_errors(tmp_path):
    result = CliRunner().invoke(app, ["view", str(tmp_path / "missing")])
    assert result.exit_code != 0 and isinstance(result.exception, InputError)
    pytest.importorskip("viser", reason="viser is not installed (pip install 'nerftwin[viewer]')")
    from nerftwin.viewer.server import start_viewer

    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="nothing to show"):
        start_viewer(tmp_path / "empty", port=0)
