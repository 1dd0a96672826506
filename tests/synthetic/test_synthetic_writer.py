import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from nerftwin.io.images import read_image
from nerftwin.io.ply import read_ply
from nerftwin.io.video import count_video_frames, iter_video_frames
from nerftwin.scene.dataset import load_dataset
from nerftwin.scene.rays import camera_rays
from nerftwin.synthetic import build_scene, camera_path, write_synthetic
from nerftwin.synthetic.scenes import BACKDROP_GREEN, OBJECT_AXIS


@pytest.fixture(scope="module")
def tabletop(tmp_path_factory):
    out = tmp_path_factory.mktemp("tabletop")
    write_synthetic("tabletop", out, size=48, views=9, video=True, texture=True)
    return out


def test_layout_and_both_loaders(tabletop):
    for rel in [
        "transforms.json",
        "transforms_train.json",
        "transforms_val.json",
        "transforms_test.json",
        "video.mp4",
        "gt/scene.json",
        "gt/points.ply",
        "gt/depth.npz",
        "gt/masks/frame_00008.png",
        "gt/labels/frame_00008.png",
        "images/frame_00008.png",
    ]:
        assert (tabletop / rel).is_file(), rel
    ns = load_dataset(tabletop)
    bl = load_dataset(tabletop / "transforms_train.json")
    assert len(ns) == len(bl) == 9 and ns.metric is True
    assert ns.split("test").tolist() == [0, 8]
    assert [bl.image_paths[i].name for i in bl.split("test")] == ["frame_00000.png", "frame_00008.png"]
    order = [bl.image_paths.index(p) for p in ns.image_paths]  # Blender lists train, then val / test
    np.testing.assert_allclose(ns.cameras.c2w, bl.cameras.c2w[order])
    np.testing.assert_allclose(ns.cameras.fx, bl.cameras.fx)
    np.testing.assert_allclose(ns.image(3), bl.image(order[3]))


def test_video_decodes_to_the_same_frames(tabletop):
    assert count_video_frames(tabletop / "video.mp4") == 9
    ns = load_dataset(tabletop)
    for i, (_, frame) in enumerate(iter_video_frames(tabletop / "video.mp4")):
        # H.264 is lossy: frames match the PNGs closely, in order
        assert np.abs(frame / 255.0 - ns.image(i)).mean() < 0.03


def test_rendered_depth_lands_on_the_ground_truth_surfaces(tabletop):
    """Ray casting (render) and area sampling (ground truth) are separate code paths: they must agree."""
    ns = load_dataset(tabletop)
    gt = read_ply(tabletop / "gt" / "points.ply")
    tree = cKDTree(gt.xyz)
    depth = np.load(tabletop / "gt" / "depth.npz")["depth"]
    for i in (1, 5):
        labels = (read_image(tabletop / "gt" / "labels" / f"frame_{i:05d}.png")[:, :, 0] * 65535).round().astype(int)
        o, d = camera_rays(ns.cameras, i, normalize=False)
        z = depth[i].ravel()
        hit = np.isfinite(z)
        points = o[hit] + d[hit] * z[hit, None]
        dist, nearest = tree.query(points)
        assert np.median(dist) < 0.004 and np.quantile(dist, 0.99) < 0.02
        same_label = gt.extra["label"][nearest] == labels.ravel()[hit]
        assert same_label.mean() > 0.97


def test_masks_labels_and_the_backdrop_coloured_stripe(tabletop):
    scene = json.loads((tabletop / "gt" / "scene.json").read_text())
    names = {o["label"]: o["name"] for o in scene["objects"]}
    assert sorted(names.values()) == ["blue_cylinder", "floor", "grey_bracket", "red_box", "wall", "yellow_sphere"]
    fg = set(scene["foreground_labels"])
    assert {names[k] for k in fg} == {"blue_cylinder", "grey_bracket", "red_box", "yellow_sphere"}
    for i in range(9):
        labels = (read_image(tabletop / "gt" / "labels" / f"frame_{i:05d}.png")[:, :, 0] * 65535).round().astype(int)
        mask = read_image(tabletop / "gt" / "masks" / f"frame_{i:05d}.png")[:, :, 0] > 0.5
        np.testing.assert_array_equal(mask, np.isin(labels, list(fg)))
    gt = read_ply(tabletop / "gt" / "points.ply")
    cylinder = gt.extra["label"] == [k for k, v in names.items() if v == "blue_cylinder"][0]
    band = cylinder & (gt.xyz[:, 2] >= 0.05) & (gt.xyz[:, 2] < 0.07)
    assert band.sum() > 50
    # the texture scales brightness only, so the stripe keeps the backdrop's chromaticity
    chroma = gt.rgb[band].astype(float) / gt.rgb[band].sum(axis=1, keepdims=True)
    np.testing.assert_allclose(chroma.mean(axis=0), np.array(BACKDROP_GREEN) / sum(BACKDROP_GREEN), atol=0.01)


def test_every_scene_renders_with_exact_labels():
    for name in ("room", "object"):
        scene = build_scene(name)
        cams = camera_path(name, 4, 24)
        out = scene.render(cams, 2, supersample=1)
        assert out["rgb"].shape == (24, 24, 3) and out["label"].max() > 0
        assert np.isfinite(out["depth"]).any()


def test_object_scene_axis_and_room_empty(tmp_path):
    write_synthetic("object", tmp_path / "obj", size=24, views=4)
    scene = json.loads((tmp_path / "obj" / "gt" / "scene.json").read_text())
    np.testing.assert_allclose(scene["principal_axis"], OBJECT_AXIS)
    pts = read_ply(tmp_path / "obj" / "gt" / "points.ply").xyz
    centred = pts - pts.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    assert abs(axis @ OBJECT_AXIS) > np.cos(np.deg2rad(1.0))
    furnished = build_scene("room")
    empty = build_scene("room_empty")
    assert {o.category for o in furnished.objects} - {o.category for o in empty.objects} == {
        "table",
        "chair",
        "lamp",
        "shelf",
    }
    assert all(o.architectural for o in empty.objects)
