"""Pose conventions, orientation, relative poses and similarity alignment against hand-built values."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nerftwin.cameras import look_at
from nerftwin.capture.pose_math import (
    CONVENTIONS,
    apply_transform,
    convert_convention,
    invert_rigid,
    opencv_w2c_to_opengl_c2w,
    orient_and_centre,
    pose_errors,
    relative_poses,
    rotation_angle_deg,
    rotation_between,
    scale_from_distance,
    transform_points,
    umeyama,
)
from nerftwin.errors import InputError, PoseError
from nerftwin.synthetic import camera_path


def _rigid(rng, scale=1.0):
    m = np.eye(4)
    m[:3, :3] = scale * Rotation.random(random_state=rng).as_matrix()
    m[:3, 3] = rng.normal(size=3)
    return m


def test_opencv_w2c_to_opengl_c2w_by_hand():
    # A camera at (1, 2, 3) looking along world +x with world z up. OpenCV axes in world terms:
    # x (right) = -y_world, y (down) = -z_world, z (forward) = +x_world.
    r_c2w_cv = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    centre = np.array([1.0, 2.0, 3.0])
    w2c = np.eye(4)
    w2c[:3, :3] = r_c2w_cv.T
    w2c[:3, 3] = -r_c2w_cv.T @ centre
    c2w = opencv_w2c_to_opengl_c2w(w2c[None])[0]
    np.testing.assert_allclose(c2w[:3, 3], centre, atol=1e-12)
    np.testing.assert_allclose(c2w[:3, 0], [0.0, -1.0, 0.0], atol=1e-12)  # right
    np.testing.assert_allclose(c2w[:3, 1], [0.0, 0.0, 1.0], atol=1e-12)  # up = world z
    np.testing.assert_allclose(-c2w[:3, 2], [1.0, 0.0, 0.0], atol=1e-12)  # looks along +x
    np.testing.assert_allclose(c2w, look_at(centre, centre + [1.0, 0.0, 0.0]), atol=1e-12)


def test_ros_and_opencv_conventions_by_hand():
    eye = np.array([0.5, -1.0, 0.2])
    expected = look_at(eye, eye + [0.0, 1.0, 0.0])  # OpenGL camera looking along +y, z up
    ros = np.eye(4)
    ros[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # x fwd=+y, y left=-x, z up=+z
    ros[:3, 3] = eye
    np.testing.assert_allclose(convert_convention(ros, "ros")[0], expected, atol=1e-12)
    cv = np.eye(4)
    cv[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # x right=+x, y down=-z, z fwd=+y
    cv[:3, 3] = eye
    np.testing.assert_allclose(convert_convention(cv, "opencv")[0], expected, atol=1e-12)


@pytest.mark.parametrize("source", CONVENTIONS)
@pytest.mark.parametrize("target", CONVENTIONS)
def test_conventions_round_trip(source, target):
    rng = np.random.default_rng(3)
    poses = np.stack([_rigid(rng) for _ in range(4)])
    there = convert_convention(poses, source, target)
    np.testing.assert_allclose(convert_convention(there, target, source), poses, atol=1e-12)
    np.testing.assert_allclose(there[:, :3, 3], poses[:, :3, 3])
    assert np.allclose(np.linalg.det(there[:, :3, :3]), 1.0)


def test_unknown_convention():
    with pytest.raises(InputError, match="convention"):
        convert_convention(np.eye(4), "directx")


def test_invert_rigid_matches_numpy_inverse():
    rng = np.random.default_rng(0)
    poses = np.stack([_rigid(rng, scale=s) for s in (1.0, 0.3, 2.5)])
    np.testing.assert_allclose(invert_rigid(poses), np.linalg.inv(poses), atol=1e-10)
    np.testing.assert_allclose(invert_rigid(poses[0]), np.linalg.inv(poses[0]), atol=1e-12)


def test_rotation_between():
    rng = np.random.default_rng(1)
    for _ in range(5):
        a, b = rng.normal(size=3), rng.normal(size=3)
        rot = rotation_between(a, b)
        np.testing.assert_allclose(rot @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
        assert np.isclose(np.linalg.det(rot), 1.0)
    flip = rotation_between([0.0, 0.0, 1.0], [0.0, 0.0, -1.0])
    np.testing.assert_allclose(flip @ [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], atol=1e-12)
    assert np.isclose(np.linalg.det(flip), 1.0)


def test_orient_and_centre_undoes_a_tilt():
    cameras = camera_path("tabletop", 24, 32)  # z-up orbit: the mean camera up is world z
    rng = np.random.default_rng(2)
    tilt = _rigid(rng)
    moved = apply_transform(tilt, cameras.c2w)
    transform = orient_and_centre(moved)
    fixed = apply_transform(transform, moved)
    np.testing.assert_allclose(fixed[:, :3, 3].mean(axis=0), 0.0, atol=1e-12)
    up = fixed[:, :3, 1].mean(axis=0)
    np.testing.assert_allclose(up / np.linalg.norm(up), [0.0, 0.0, 1.0], atol=1e-12)
    # The original z-up scene is recovered up to a turn about z and a shift.
    original_up = cameras.c2w[:, :3, 1].mean(axis=0)
    assert np.allclose(original_up / np.linalg.norm(original_up), [0.0, 0.0, 1.0], atol=1e-9)
    combined = transform @ tilt
    np.testing.assert_allclose(combined[:3, :3] @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], atol=1e-9)


def test_relative_poses_by_hand():
    # Target at (1, 0, 0) turned 90° about z; the camera sits at world (1, 2, 0) with the world's axes.
    target = np.eye(4)
    target[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    target[:3, 3] = [1.0, 0.0, 0.0]
    camera = np.eye(4)
    camera[:3, 3] = [1.0, 2.0, 0.0]
    rel = relative_poses(camera[None], target[None])[0]
    # In the target's frame the camera is 2 m along the target's +x (world +y) ...
    np.testing.assert_allclose(rel[:3, 3], [2.0, 0.0, 0.0], atol=1e-12)
    # ... and its axes are the world's, seen from a frame turned +90°: rotated by −90° about z.
    np.testing.assert_allclose(rel[:3, :3], np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), atol=1e-12)


def test_relative_poses_ignore_a_shared_motion():
    rng = np.random.default_rng(4)
    cams = np.stack([_rigid(rng) for _ in range(5)])
    targets = np.stack([_rigid(rng) for _ in range(5)])
    motion = _rigid(rng)
    np.testing.assert_allclose(
        relative_poses(motion @ cams, motion @ targets), relative_poses(cams, targets), atol=1e-10
    )
    with pytest.raises(InputError):
        relative_poses(cams, targets[:3])


def test_umeyama_recovers_a_similarity_and_agrees_with_colmap():
    import pycolmap

    rng = np.random.default_rng(5)
    src = rng.normal(size=(30, 3))
    truth = _rigid(rng, scale=0.37)
    dst = transform_points(truth, src)
    np.testing.assert_allclose(umeyama(src, dst), truth, atol=1e-10)
    noisy = dst + rng.normal(scale=0.01, size=dst.shape)
    ours = umeyama(src, noisy)
    colmap = pycolmap.estimate_sim3d(src, noisy).matrix()
    np.testing.assert_allclose(ours[:3], colmap, atol=1e-6)
    rigid = umeyama(src, transform_points(_rigid(rng), src), with_scale=False)
    assert np.isclose(np.linalg.det(rigid[:3, :3]), 1.0)


def test_umeyama_never_reflects_and_checks_input():
    rng = np.random.default_rng(6)
    src = rng.normal(size=(10, 3))
    mirrored = src * [1.0, 1.0, -1.0]
    assert np.linalg.det(umeyama(src, mirrored)[:3, :3]) > 0
    with pytest.raises(PoseError):
        umeyama(src[:2], src[:2])
    with pytest.raises(PoseError):
        umeyama(np.zeros((4, 3)), src[:4])
    with pytest.raises(InputError):
        umeyama(src, src[:5])


def test_pose_errors_measure_a_known_perturbation():
    gt = camera_path("tabletop", 16, 32).c2w
    sim = _rigid(np.random.default_rng(7), scale=3.0)
    est = apply_transform(sim, gt)
    turn = Rotation.from_rotvec(np.deg2rad(1.0) * np.array([0.0, 1.0, 0.0])).as_matrix()
    est[:, :3, :3] = est[:, :3, :3] @ turn  # every camera turned by 1° in its own frame
    errors = pose_errors(est, gt)
    np.testing.assert_allclose(errors.rotation_deg, 1.0, atol=1e-9)
    np.testing.assert_allclose(errors.centre_error, 0.0, atol=1e-9)
    assert errors.scale == pytest.approx(1.0 / 3.0)
    summary = errors.summary()
    assert summary["median_rotation_deg"] == pytest.approx(1.0) and summary["median_centre_error_rel"] < 1e-9
    assert rotation_angle_deg(np.eye(3)[None], turn[None])[0] == pytest.approx(1.0)


def test_scale_from_distance():
    centres = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [1.0, 1.0, 1.0]])
    assert scale_from_distance(centres, 0, 1, 2.5) == pytest.approx(0.5)
    with pytest.raises(InputError):
        scale_from_distance(centres, 0, 3, 1.0)
    with pytest.raises(InputError):
        scale_from_distance(centres, 1, 1, 1.0)
    with pytest.raises(InputError):
        scale_from_distance(centres, 0, 1, -1.0)
    with pytest.raises(PoseError):
        scale_from_distance(np.zeros((2, 3)), 0, 1, 1.0)
