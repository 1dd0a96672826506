import numpy as np
import pytest

from nerftwin.cameras import Cameras, focal_from_fov, look_at
from nerftwin.errors import InputError, PoseError
from nerftwin.scene.rays import camera_rays, distort, pixel_grid, project_points, undistort


def test_pixel_grid_is_row_major_with_centres():
    grid = pixel_grid(3, 2)
    np.testing.assert_allclose(grid, [[0.5, 0.5], [1.5, 0.5], [2.5, 0.5], [0.5, 1.5], [1.5, 1.5], [2.5, 1.5]])


def test_identity_camera_rays_hand_computed():
    # Identity pose: camera at the origin looking down -z, y up. fx = fy = 10, cx = 2, cy = 1.
    cams = Cameras(np.eye(4), 10.0, 10.0, 2.0, 1.0, 4, 2)
    origins, dirs = camera_rays(cams, 0, np.array([[2.0, 1.0], [12.0, 1.0], [2.0, 11.0]]), normalize=False)
    np.testing.assert_allclose(origins, 0.0)
    # principal point -> (0, 0, -1); 10 px right -> x = +1; 10 px down -> y = -1 (image v grows downwards)
    np.testing.assert_allclose(dirs, [[0, 0, -1], [1, 0, -1], [0, -1, -1]])


def test_projection_hand_computed_and_inverse_of_rays():
    c2w = look_at(np.array([0.0, -2.0, 0.0]), np.zeros(3))  # at -2 y, looking at the origin, z up
    cams = Cameras(c2w, 100.0, 100.0, 50.0, 40.0, 100, 80)
    pixels, depth = project_points(cams, 0, np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.1]]))
    # the origin is on the optical axis at depth 2; (0.2, 0, 0.1) is 0.2 right and 0.1 up at depth 2:
    # u = 50 + 100 * 0.2 / 2 = 60, v = 40 - 100 * 0.1 / 2 = 35
    np.testing.assert_allclose(pixels, [[50, 40], [60, 35]], atol=1e-9)
    np.testing.assert_allclose(depth, [2, 2])
    o, d = camera_rays(cams, 0, pixels, normalize=False)
    np.testing.assert_allclose(o + d * depth[:, None], [[0, 0, 0], [0.2, 0, 0.1]], atol=1e-9)


@pytest.mark.parametrize(
    "model,params",
    [("OPENCV", [0.12, -0.05, 0.01, 0, 0.002, -0.001]), ("OPENCV_FISHEYE", [0.05, -0.01, 0.002, -0.0005, 0, 0])],
)
def test_undistort_inverts_distort(model, params):
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.6, 0.6, size=(200, 2))
    params = np.array(params, dtype=float)
    np.testing.assert_allclose(undistort(distort(xy, params, model), params, model), xy, atol=1e-9)


def test_distorted_rays_round_trip_through_projection():
    c2w = look_at(np.array([1.0, -2.0, 0.5]), np.zeros(3))
    cams = Cameras(c2w, 80.0, 82.0, 40.0, 30.0, 80, 60, np.array([0.1, -0.03, 0, 0, 0.001, 0.002]), "OPENCV")
    pixels = pixel_grid(80, 60)[::37]
    o, d = camera_rays(cams, 0, pixels)
    back, depth = project_points(cams, 0, o + 3.0 * d)
    np.testing.assert_allclose(back, pixels, atol=1e-6)
    assert (depth > 0).all()
    # one hand-checked value: with k1 = 0.1 only, a point at normalised x = 0.5 lands at 0.5 * (1 + 0.1 * 0.25)
    np.testing.assert_allclose(
        distort(np.array([[0.5, 0.0]]), np.array([0.1, 0, 0, 0, 0, 0]), "OPENCV"), [[0.5125, 0.0]]
    )


def test_camera_validation_and_helpers():
    with pytest.raises(PoseError):
        Cameras(np.full((4, 4), np.nan), 1.0, 1.0, 1.0, 1.0, 2, 2)
    with pytest.raises(InputError):
        Cameras(np.eye(4), -1.0, 1.0, 1.0, 1.0, 2, 2)
    with pytest.raises(InputError):
        Cameras(np.eye(4), 1.0, 1.0, 1.0, 1.0, 2, 2, camera_model="FOO")
    np.testing.assert_allclose(focal_from_fov(np.pi / 2, 100), 50.0)
    cams = Cameras(np.stack([np.eye(4)] * 3), 10.0, 10.0, 5.0, 5.0, 10, 10)
    half = cams.scaled(0.5)
    assert half.width[0] == 5 and half.fx[0] == 5.0 and half.cx[0] == 2.5
    assert len(cams[np.array([0, 2])]) == 2 and len(cams[1]) == 1
    moved = cams.transformed(np.diag([2.0, 2.0, 2.0, 1.0]) @ np.eye(4))
    np.testing.assert_allclose(np.linalg.det(moved.c2w[0, :3, :3]), 1.0)


def test_look_at_is_opengl():
    c2w = look_at(np.array([0.0, 0.0, 5.0]) + np.array([3.0, 0, 0]), np.array([0.0, 0.0, 5.0]))
    np.testing.assert_allclose(-c2w[:3, 2], [-1, 0, 0], atol=1e-12)  # looks down -z towards the target
    np.testing.assert_allclose(c2w[:3, 1], [0, 0, 1], atol=1e-12)  # y up = world z
    np.testing.assert_allclose(np.linalg.det(c2w[:3, :3]), 1.0)
