"""The NDC frame of forward-facing captures (render.frame.ndc_frame), against NeRF's formulas worked
by hand: points and rays map into [−1, 1]³, straight world rays stay straight, and back again."""

from __future__ import annotations

import numpy as np
import pytest

from nerftwin.cameras import Cameras, look_at
from nerftwin.render.frame import NDC_DEPTH_EXTENT, NDC_NEAR_MARGIN, SceneFrame, make_frame, ndc_frame
from nerftwin.scene.rays import camera_rays


def _forward_cameras() -> Cameras:
    eyes = [np.array([x, 0.0, z]) for x in (-0.3, 0.0, 0.3) for z in (-0.2, 0.2)]
    poses = [look_at(e, e + np.array([0.0, 5.0, 0.0])) for e in eyes]  # every camera looks along +y
    return Cameras(np.stack(poses), 60.0, 60.0, 40.0, 30.0, 80, 60)


def _frame() -> SceneFrame:
    cams = _forward_cameras()
    near_far = np.tile([2.0, 20.0], (len(cams), 1))
    return make_frame(cams.c2w, None, near_far, "auto", ndc_camera=(60.0, 60.0, 80, 60))


def test_forward_llff_frame_is_ndc_over_the_unit_cube() -> None:
    frame = _frame()
    assert frame.is_ndc and frame.bounds == "box" and frame.spacing == "linear" and frame.contraction == "none"
    extent = np.array([1.0, 60 / 80, NDC_DEPTH_EXTENT])  # square pixels, a shallower depth
    np.testing.assert_allclose(frame.box_min[2], -NDC_DEPTH_EXTENT)
    np.testing.assert_allclose(frame.box_max[2], NDC_DEPTH_EXTENT)
    assert np.all(frame.box_min <= -extent + 1e-12) and np.all(frame.box_max >= extent - 1e-12)
    cams = _forward_cameras()  # every camera's image corners, at both depth bounds, fall inside the box
    for i in range(len(cams)):
        o, d = camera_rays(cams, i, np.array([[0.0, 0.0], [80.0, 0.0], [0.0, 60.0], [80.0, 60.0]]))
        for depth in (2.0, 20.0):
            along = depth / (-(d @ cams.c2w[i, :3, 2]))  # ray length to that depth along the optical axis
            p = frame.points_to_model(o + along[:, None] * d)
            assert np.all(p[:, :2] >= frame.box_min[:2] - 1e-9) and np.all(p[:, :2] <= frame.box_max[:2] + 1e-9)
    assert frame.scale == pytest.approx(1.0 / (2.0 * NDC_NEAR_MARGIN))


def test_ndc_of_a_point_by_hand() -> None:
    frame = _frame()
    # the mean camera sits at the origin looking along world +y; its x is world +x, its up world +z
    world = np.array([[0.4, 6.0, -0.3]])
    cam = np.array([0.4, -0.3, -6.0]) * frame.scale  # (x, up, back) in the scaled camera frame: z = −depth
    expected = np.array([-(2 * 60 / 80) * cam[0] / cam[2], -(2 * 60 / 60) * cam[1] / cam[2], 1 + 2 * 1.0 / cam[2]])
    expected *= [1.0, 60 / 80, NDC_DEPTH_EXTENT]
    np.testing.assert_allclose(frame.points_to_model(world)[0], expected, atol=1e-12)
    np.testing.assert_allclose(frame.points_to_world(frame.points_to_model(world)), world, atol=1e-9)


def test_world_rays_stay_straight_in_ndc() -> None:
    frame = _frame()
    cams = _forward_cameras()
    origins, directions = camera_rays(cams, 4, np.array([[5.5, 7.5], [70.5, 50.5], [40.0, 30.0]]))
    o, d = frame.rays_to_model(origins, directions)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(o[:, 2], -NDC_DEPTH_EXTENT, atol=1e-9)  # every ray starts on the near plane
    for depth in (3.0, 7.0, 40.0):  # world points along each ray land on the NDC ray
        ndc = frame.points_to_model(origins + depth * directions)
        along = ((ndc - o) * d).sum(axis=1)
        np.testing.assert_allclose(o + along[:, None] * d, ndc, atol=1e-9)
        assert np.all(along > 0)
    t = ((frame.points_to_model(origins + 7.0 * directions) - o) * d).sum(axis=1)
    np.testing.assert_allclose(frame.distances_to_world(origins, o, d, t), 7.0, rtol=1e-9)


def test_ndc_frame_survives_the_checkpoint_dict() -> None:
    frame = _frame()
    again = SceneFrame.from_dict(frame.to_dict())
    world = np.array([[0.1, 4.0, 0.2], [-1.0, 15.0, 0.5]])
    np.testing.assert_allclose(again.points_to_model(world), frame.points_to_model(world))
    box = again.scene_box_world
    assert np.all(box[0] < world.min(axis=0)) and np.all(box[1] > world.max(axis=0))


def test_ndc_frame_needs_distinct_up_and_view() -> None:
    from nerftwin.errors import InputError

    c2w = np.eye(4)[None].repeat(2, axis=0)
    c2w[:, :3, 1] = c2w[:, :3, 2]  # up along the viewing axis
    with pytest.raises(InputError):
        ndc_frame(c2w, np.tile([1.0, 5.0], (2, 1)), (50.0, 50.0, 64, 64))
