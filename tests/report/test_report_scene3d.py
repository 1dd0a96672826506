"""The report's 3D view data: frustum segments by hand, the layers a run folder gives (subsampled, decimated, coloured
as the clusters picture), where the view opens, the data block's encoding, and the vendored bundle's check."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest
import trimesh
from report_fixtures import composed_run

from nerftwin.cameras import Cameras
from nerftwin.errors import NerftwinError
from nerftwin.io.ply import PointCloud, read_ply, write_ply
from nerftwin.isolate.figures import object_colours
from nerftwin.report import scene3d
from nerftwin.report.html import CSP, page_csp
from nerftwin.report.page import build_page
from nerftwin.report.previews import frustum_segments
from nerftwin.report.run_folder import RunFolder
from nerftwin.report.scene3d import Layer, scene_json, scene_layers, view_of


def _decode(b64: str, dtype: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(b64), dtype=dtype)


def test_frustum_segments_by_hand():
    cameras = Cameras(np.eye(4), fx=[100.0], fy=[100.0], cx=[50.0], cy=[25.0], width=[100], height=[50])
    segments = frustum_segments(cameras, 2.0)
    assert segments.shape == (1, 8, 2, 3)
    # Image corners (0,0), (w,0), (w,h), (0,h) at depth 2 on -z, y up: x = (u - cx) / fx * 2, y = -(v - cy) / fy * 2.
    corners = np.array([[-1.0, 0.5, -2.0], [1.0, 0.5, -2.0], [1.0, -0.5, -2.0], [-1.0, -0.5, -2.0]])
    np.testing.assert_allclose(segments[0, :4, 0], np.zeros((4, 3)))
    np.testing.assert_allclose(segments[0, :4, 1], corners)
    np.testing.assert_allclose(segments[0, 4:, 0], corners)
    np.testing.assert_allclose(segments[0, 4:, 1], corners[[1, 2, 3, 0]])


def test_layers_of_a_run_folder(tmp_path, monkeypatch):
    out = composed_run(tmp_path)
    monkeypatch.setattr(scene3d, "MAX_SCENE_POINTS", 1000)
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    box.export(out / "mesh.glb")
    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.05)
    ball.export(out / "objects" / "object_001.glb")
    (out / "objects" / "object_001.ply").unlink()  # a mesh without its cloud
    layers, problems, centres, ups = scene_layers(RunFolder.open(out))
    n_objects = len(json.loads((out / "objects" / "summary.json").read_text())["objects"])
    names = [layer.name for layer in layers]
    assert problems == [] and names[:3] == ["cameras", "scene cloud", "scene mesh"]
    assert names[3:] == [f"object_{k:03d} {'mesh' if k == 1 else 'cloud'}" for k in range(n_objects)]
    by_name = {layer.name: layer for layer in layers}
    # Cameras: 8 segments (16 vertices) each; centres are transforms.json's.
    transforms = json.loads((out / "transforms.json").read_text())
    assert len(by_name["cameras"].positions) == 16 * len(transforms["frames"]) == 16 * len(centres)
    np.testing.assert_allclose(centres[0], np.array(transforms["frames"][0]["transform_matrix"])[:3, 3], atol=1e-6)
    assert ups.shape == centres.shape
    # The scene cloud: a subset of the file's points with their own colours.
    cloud = read_ply(out / "cloud.ply")
    scene = by_name["scene cloud"]
    assert len(scene.positions) == 1000 < len(cloud)
    index = {tuple(p): k for k, p in enumerate(cloud.xyz.tolist())}
    rows = [index[tuple(p)] for p in scene.positions.tolist()]
    np.testing.assert_array_equal(scene.colours, cloud.rgb[rows])
    # The scene mesh: every face as its own three vertices, hidden while the cloud is shown.
    mesh = by_name["scene mesh"]
    assert mesh.kind == "triangles" and not mesh.visible and scene.visible
    np.testing.assert_allclose(mesh.positions, box.vertices[box.faces].reshape(-1, 3), atol=1e-6)
    # Objects in the clusters picture's colours, their meshes shown only when they have no cloud.
    palette = np.clip(np.round(object_colours(n_objects) * 255), 0, 255)
    object_layers = layers[3:]
    for k, layer in enumerate(object_layers):
        assert layer.colours is None and layer.colour == tuple(int(c) for c in palette[k])
        assert layer.visible == (layer.kind == "points" or layer.name == "object_001 mesh")
    assert by_name["object_001 mesh"].label == f"{len(ball.faces)} faces"


def test_meshes_are_decimated_to_their_share(tmp_path, monkeypatch):
    monkeypatch.setattr(scene3d, "MAX_SCENE_FACES", 2000)
    sphere = trimesh.creation.icosphere(subdivisions=5)
    sphere.export(tmp_path / "mesh.glb")
    layers, problems, _, _ = scene_layers(RunFolder.open(tmp_path))
    assert problems == [] and [layer.name for layer in layers] == ["scene mesh"]
    n_faces = len(layers[0].positions) // 3
    assert 1500 <= n_faces <= 2100 < len(sphere.faces)
    assert layers[0].visible and layers[0].label == f"{n_faces:,} of {len(sphere.faces):,} faces"
    radius = np.linalg.norm(layers[0].positions, axis=1)
    assert np.abs(radius - 1.0).max() < 0.05  # still the sphere


def test_view_opens_on_the_scene_with_every_camera_in_sight():
    rng = np.random.default_rng(3)
    points = rng.uniform(-1, 1, size=(5000, 3)) + [5.0, 0.0, 0.0]
    layer = Layer("scene cloud", "points", points.astype(np.float32), None, (9, 9, 9), "")
    centres = np.array([[5.0, -10.0, 3.0], [15.0, 0.0, 3.0], [5.0, 8.0, 3.0]])
    ups = np.tile([0.0, 0.0, 1.0], (3, 1))
    view = view_of([layer], centres, ups)
    np.testing.assert_allclose(view["centre"], [5.0, 0.0, 0.0], atol=0.1)
    assert view["radius"] == pytest.approx(np.sqrt(3) * 0.96, rel=0.05)  # half the 2–98 % box diagonal
    eye = np.asarray(view["eye"]) - view["centre"]
    assert np.linalg.norm(eye) >= np.linalg.norm(centres - view["centre"], axis=1).max()
    first = centres[0] - [5.0, 0.0, 0.0]
    np.testing.assert_allclose(eye / np.linalg.norm(eye), first / np.linalg.norm(first), atol=0.02)
    assert view["up"] == [0.0, 0.0, 1.0]
    # A camera straight above: the view opens tilted, not at the pole where turning is stuck.
    above = view_of([layer], np.array([[5.0, 0.0, 10.0]]), ups[:1])
    eye = np.asarray(above["eye"]) - above["centre"]
    assert abs(eye[2]) / np.linalg.norm(eye) <= 0.95


def test_layer_json_round_trips_and_cannot_close_its_script():
    xyz = np.array([[0.5, -1.25, 3.0], [1e-3, 2.0, -7.5]], dtype=np.float32)
    rgb = np.array([[255, 0, 10], [1, 2, 3]], dtype=np.uint8)
    layer = Layer("</script><b>x", "points", xyz, rgb, (1, 2, 3), "2 points")
    text = scene_json([layer], {"centre": [0, 0, 0], "radius": 1.0, "up": [0, 0, 1], "eye": [1, 1, 1]})
    assert "<" not in text
    doc = json.loads(text)["layers"][0]
    assert doc["name"] == "</script><b>x" and doc["swatch"] == "rgb(1, 2, 3)"
    np.testing.assert_array_equal(_decode(doc["positions"], "<f4").reshape(-1, 3), xyz)
    np.testing.assert_array_equal(_decode(doc["colours"], "u1").reshape(-1, 3), rgb)


def test_the_page_allows_exactly_its_scripts():
    assert page_csp([]) == CSP
    policy = page_csp(["a()", "b()", "a()"])
    allowed = policy.split("script-src ", 1)[1].split()
    assert policy.startswith(CSP + "; ") and len(allowed) == 2
    import hashlib

    assert f"'sha256-{base64.b64encode(hashlib.sha256(b'b()').digest()).decode()}'" in allowed


def test_the_bundle_is_the_one_shipped(tmp_path, monkeypatch):
    assert scene3d.three_script().startswith("var THREE=")
    (tmp_path / "vendor").mkdir()
    (tmp_path / "vendor" / "three.min.js").write_text("var THREE = {};")
    monkeypatch.setattr(scene3d, "_HERE", tmp_path)
    scene3d.three_script.cache_clear()
    try:
        with pytest.raises(NerftwinError, match="sha256 differs"):
            scene3d.three_script()
    finally:
        monkeypatch.undo()
        scene3d.three_script.cache_clear()


def test_nothing_to_draw_says_so(tmp_path):
    write_ply(tmp_path / "cloud.ply", PointCloud(np.zeros((0, 3), np.float32), None))
    (tmp_path / "frames.json").write_text(json.dumps({"frames": []}))
    section = next(s for s in build_page(tmp_path).sections if s.key == "scene3d")
    assert not section.present and section.scripts == ()
    assert "nothing to draw" in section.body and "cloud.ply holds no points" in section.body
