"""ArUco decals in synthetic scenes, marker detection and triangulation against exact ground truth."""

import numpy as np
import pytest

from nerftwin.cameras import Cameras, focal_from_fov, look_at
from nerftwin.capture.marker import detect_markers, marker_scale, triangulate
from nerftwin.capture.pose_math import apply_transform, scale_transform
from nerftwin.errors import InputError, PoseError
from nerftwin.synthetic import build_scene
from nerftwin.synthetic.decal import aruco_image, marker_corners
from nerftwin.synthetic.scenes import MARKER_CENTER
from nerftwin.synthetic.writer import foreground_labels

SIZE = 0.08


@pytest.fixture(scope="module")
def views():
    """Four 160-px views of the tabletop's marker from different sides, and their exact renders."""
    scene = build_scene("tabletop", texture=True, marker=SIZE)
    centre = np.asarray(MARKER_CENTER)
    eyes = [centre + [0.25 * np.cos(a), 0.25 * np.sin(a), 0.3] for a in np.deg2rad([-160, -70, 60, 150])]
    c2w = np.stack([look_at(eye, centre) for eye in eyes])
    focal = focal_from_fov(np.deg2rad(50.0), 160)
    cameras = Cameras(c2w, focal, focal, 80.0, 80.0, 160, 160)
    images = [scene.render(cameras, i)["rgb"] for i in range(len(cameras))]
    return scene, cameras, images, marker_corners(scene.objects[-1], SIZE)


def test_marker_option_adds_one_untextured_object_and_keeps_the_default_scene():
    plain, marked = build_scene("tabletop", texture=True), build_scene("tabletop", texture=True, marker=SIZE)
    assert [o.name for o in marked.objects] == [o.name for o in plain.objects] + ["marker"]
    assert all(o.textured for o in plain.objects) and marked.objects[-1].textured is False
    assert len(marked.objects) not in foreground_labels(marked).tolist()  # the marker is not an object to isolate
    np.testing.assert_array_equal(foreground_labels(marked), foreground_labels(plain))
    with pytest.raises(InputError, match="only the tabletop"):
        build_scene("room", marker=SIZE)


def test_decal_albedo_reproduces_the_marker_cells():
    import cv2

    scene = build_scene("tabletop", texture=True, marker=SIZE)
    decal = scene.objects[-1]
    image, fraction = aruco_image(0)
    assert fraction == pytest.approx(6 / 8)  # 4×4 bits + black border = 6 cells, one white cell of margin each side
    bits = (
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50).generateImageMarker(0, 6, borderBits=1) > 127
    )  # one pixel per cell
    cell = SIZE / 6
    top_left = np.asarray(marker_corners(decal, SIZE)[0])
    rows, cols = np.meshgrid(np.arange(6), np.arange(6), indexing="ij")
    points = np.stack(
        [
            top_left[0] + (cols.ravel() + 0.5) * cell,
            top_left[1] - (rows.ravel() + 0.5) * cell,
            np.full(36, top_left[2]),
        ],
        axis=1,
    )
    label = np.full(36, len(scene.objects))
    albedo = scene.albedo(points, label)  # the scene's noise texture must leave the print alone
    np.testing.assert_array_equal(albedo[:, 0] > 0.5, bits.ravel())
    assert set(np.unique(albedo).tolist()) <= {0.0, 1.0}
    margin = top_left + [-0.5 * cell, 0.5 * cell, 0.0]
    np.testing.assert_allclose(scene.albedo(margin[None], label[:1]), 1.0)


def test_detected_corners_match_the_projected_ground_truth(views):
    from nerftwin.scene.rays import project_points

    _, cameras, images, corners = views
    for i, image in enumerate(images):
        found = detect_markers(image)
        assert list(found) == [0], i
        expected, _ = project_points(cameras, i, corners)
        error = found[0] - expected  # pixel convention off by half a pixel would show in the mean
        assert np.abs(error).mean() < 0.2 and np.abs(error).max() < 0.5, (i, error)


def test_triangulated_corners_and_scale(views):
    _, cameras, images, corners = views
    found = [detect_markers(image)[0] for image in images]
    for c in range(4):
        point = triangulate(cameras, list(range(4)), np.stack([f[c] for f in found]))
        assert np.linalg.norm(point - corners[c]) < 1e-3  # 1.25 % of the marker's edge
    shrunk = Cameras(
        apply_transform(scale_transform(0.4), cameras.c2w),
        cameras.fx,
        cameras.fy,
        cameras.cx,
        cameras.cy,
        cameras.width,
        cameras.height,
    )
    result = marker_scale(shrunk, iter(images), SIZE)
    assert result.factor == pytest.approx(2.5, rel=0.01)
    assert (
        result.marker_id == 0
        and result.views == [0, 1, 2, 3]
        and result.edge_spread < 0.02
        and result.reprojection_error_px < 0.5
    )


def test_marker_errors(views):
    _, cameras, images, _ = views
    blank = [np.full((160, 160, 3), 0.5)] * 4
    with pytest.raises(PoseError, match="no DICT_4X4_50 ArUco marker"):
        marker_scale(cameras, blank, SIZE)
    with pytest.raises(PoseError, match="found in 1 frame"):
        marker_scale(cameras, [images[0]] + blank[1:], SIZE)
    with pytest.raises(PoseError, match="marker 7 was found in 0"):
        marker_scale(cameras, images, SIZE, marker_id=7)
    with pytest.raises(InputError, match="marker-size"):
        marker_scale(cameras, images, 0.0)
    with pytest.raises(InputError, match="unknown ArUco dictionary"):
        detect_markers(images[0], "DICT_9X9_1")
