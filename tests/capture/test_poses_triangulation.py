"""Sparse points for known cameras (``capture.triangulation``): on a textured synthetic tabletop the points lie on the
true surfaces, the cameras are not moved, the known-pose import writes them, and the trainer bounds the scene by
them; textureless images leave the poses standing alone, with the reason said."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from nerftwin.cameras import Cameras
from nerftwin.capture.pose_folder import pose_from_csv
from nerftwin.capture.pose_math import opengl_c2w_to_opencv_w2c
from nerftwin.capture.triangulation import colmap_model, colmap_parameters, triangulate_known_cameras
from nerftwin.io.images import write_image
from nerftwin.io.paths import relative_to_root
from nerftwin.io.ply import read_ply
from nerftwin.io.transforms import read_transforms
from nerftwin.scene.dataset import load_dataset
from nerftwin.synthetic import write_synthetic
from nerftwin.train.bounds import find_bounds

pytestmark = pytest.mark.slow(10)


@pytest.fixture(scope="module")
def tabletop(tmp_path_factory):
    """A textured 128² tabletop of 24 views, its exact cameras, its true surface points and the parts' points."""
    root = tmp_path_factory.mktemp("tri") / "truth"
    write_synthetic("tabletop", root, size=128, views=24, texture=True)
    posed = read_transforms(root / "transforms.json")
    names = [relative_to_root(posed.root, p) for p in posed.image_paths]
    cloud = read_ply(root / "gt" / "points.ply")
    scene = json.loads((root / "gt" / "scene.json").read_text())
    parts = [o["label"] for o in scene["objects"] if o["category"] == "object"]
    return root, posed.cameras, names, cloud.xyz, cloud.xyz[np.isin(cloud.extra["label"], parts)]


def _csv(path, cameras: Cameras, names: list[str]) -> None:
    """The cameras as a pose CSV in OpenGL axes (camera-to-world, scalar-last quaternions), with intrinsics."""
    rows = ["file,tx,ty,tz,qx,qy,qz,qw,fl_x,fl_y,cx,cy"]
    for k, name in enumerate(names):
        q = Rotation.from_matrix(cameras.c2w[k, :3, :3]).as_quat()
        t = cameras.c2w[k, :3, 3]
        values = [*t, *q, cameras.fx[k], cameras.fy[k], cameras.cx[k], cameras.cy[k]]
        rows.append(",".join([name, *(f"{v:.17g}" for v in values)]))
    path.write_text("\n".join(rows) + "\n")


def test_points_lie_on_the_true_surfaces(tabletop):
    root, cameras, names, truth, _ = tabletop
    points = triangulate_known_cameras(root, cameras, names)
    assert points is not None and len(points.xyz) >= 200
    distance, _ = cKDTree(truth).query(points.xyz)
    extent = float(np.ptp(truth, axis=0).max())
    # a point triangulated with the exact cameras sits on a surface the views show, within a pixel's footprint
    assert np.median(distance) < 0.005 * extent
    assert np.mean(distance < 0.02 * extent) > 0.9
    assert np.median(points.error) < 1.0 and points.track_length.min() >= 2
    assert not list(root.glob(".nerftwin_sfm_*"))  # the work folder is gone


def test_the_import_writes_them_and_training_bounds_the_scene_by_them(tabletop, tmp_path):
    root, cameras, names, truth, parts = tabletop
    data = tmp_path / "data"
    (data / "images").mkdir(parents=True)
    for name in names:
        (data / name).symlink_to(root / name)
    _csv(data / "poses.csv", cameras, names)
    report = pose_from_csv(data, data / "poses.csv", convention="opengl")
    meta = json.loads(report.transforms.read_text())
    assert meta["ply_file_path"] == "sparse_pc.ply" and meta["nerftwin_poses"]["sparse_points"]["n_points"] >= 200
    written = read_transforms(report.transforms).cameras
    np.testing.assert_allclose(written.c2w, cameras.c2w, atol=1e-9)  # the poses are kept as given
    sparse = read_ply(data / "sparse_pc.ply").xyz
    assert np.median(cKDTree(truth).query(sparse)[0]) < 0.005 * float(np.ptp(truth, axis=0).max())
    choice = find_bounds(load_dataset(data))
    assert choice.method == "sparse_points"
    assert (choice.box[0] <= parts.min(axis=0)).all() and (choice.box[1] >= parts.max(axis=0)).all()
    plain = tmp_path / "plain"
    (plain / "images").mkdir(parents=True)
    for name in names:
        (plain / name).symlink_to(root / name)
    _csv(plain / "poses.csv", cameras, names)
    alone = pose_from_csv(plain, plain / "poses.csv", convention="opengl", triangulate=False)
    meta = json.loads(alone.transforms.read_text())
    assert "ply_file_path" not in meta and not (plain / "sparse_pc.ply").exists()


def test_textureless_images_keep_their_poses_and_say_why(tmp_path):
    cameras = Cameras(np.tile(np.eye(4), (4, 1, 1)), 30.0, 30.0, 16.0, 12.0, 32, 24)
    cameras.c2w[:, 0, 3] = np.arange(4) * 0.1
    names = [f"images/f{i}.png" for i in range(4)]
    for name in names:
        write_image(tmp_path / name, np.full((24, 32, 3), 0.5))
    _csv(tmp_path / "poses.csv", cameras, names)
    report = pose_from_csv(tmp_path, tmp_path / "poses.csv", convention="opengl")
    meta = json.loads(report.transforms.read_text())
    assert report.n_registered == 4 and "ply_file_path" not in meta
    assert meta["nerftwin_poses"]["sparse_points"]["n_points"] == 0
    assert "textureless" in meta["nerftwin_poses"]["sparse_points"]["reason"]


def test_colmap_cameras_by_hand():
    c2w = np.eye(4)
    c2w[:3, 3] = [1.0, 2.0, 3.0]
    plain = Cameras(c2w[None], 50.0, 51.0, 16.0, 12.0, 32, 24)
    assert colmap_model(plain) == "PINHOLE" and colmap_parameters(plain, 0, "PINHOLE") == [50.0, 51.0, 16.0, 12.0]
    lens = Cameras(c2w[None], 50.0, 51.0, 16.0, 12.0, 32, 24, np.array([0.1, -0.02, 0, 0, 0.001, 0.002]), "OPENCV")
    assert colmap_model(lens) == "OPENCV"
    assert colmap_parameters(lens, 0, "OPENCV") == [50.0, 51.0, 16.0, 12.0, 0.1, -0.02, 0.001, 0.002]
    with pytest.raises(ValueError, match="k3"):
        colmap_model(Cameras(c2w[None], 50.0, 50.0, 16.0, 12.0, 32, 24, np.array([0, 0, 0.1, 0, 0, 0]), "OPENCV"))
    # an OpenGL camera at (1, 2, 3) looking down −z: COLMAP's world-to-camera flips y and z, and maps the centre to 0
    w2c = opengl_c2w_to_opencv_w2c(c2w)[0]
    np.testing.assert_allclose(w2c[:3, :3], np.diag([1.0, -1.0, -1.0]))
    np.testing.assert_allclose(w2c[:3, :3] @ [1.0, 2.0, 3.0] + w2c[:3, 3], 0.0, atol=1e-12)
