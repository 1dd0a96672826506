"""Camera layouts, the loose region, the visual hull and the pixel footprint (scene.bounds), checked
against cameras and silhouettes whose answers are known by construction."""

from __future__ import annotations

import numpy as np
import pytest

from nerftwin.cameras import Cameras, look_at
from nerftwin.errors import InputError
from nerftwin.scene.bounds import (
    camera_layout,
    convergence_point,
    grid_centres,
    loose_region,
    pixel_footprint,
    sparse_points_box,
    visual_hull_box,
)
from nerftwin.scene.rays import project_points


def _orbit(
    n: int = 24, radius: float = 2.0, center: tuple = (0.3, -0.2, 0.1), size: int = 64, focal: float = 80.0
) -> Cameras:
    c = np.asarray(center)
    poses = []
    for k in range(n):
        a, e = 2 * np.pi * k / n, np.deg2rad((-30.0, 10.0, 45.0)[k % 3])
        eye = c + radius * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        poses.append(look_at(eye, c))
    return Cameras(np.stack(poses), focal, focal, size / 2, size / 2, size, size)


def test_orbit_is_inward_and_converges_on_its_centre() -> None:
    cams = _orbit()
    assert camera_layout(cams) == "inward"
    np.testing.assert_allclose(convergence_point(cams), [0.3, -0.2, 0.1], atol=1e-9)
    region = loose_region(cams)
    np.testing.assert_allclose(region.mean(axis=0), [0.3, -0.2, 0.1], atol=1e-9)
    np.testing.assert_allclose(region[1] - region[0], 2 * 1.5 * 2.0, rtol=1e-9)  # REGION_REACH × radius, both sides


def test_forward_and_outward_layouts() -> None:
    eyes = [np.array([x, y, 0.0]) for x in (-0.2, 0.0, 0.2) for y in (-0.1, 0.1)]
    poses = np.stack([look_at(e, e + np.array([0.05 * e[0], 3.0, 0.0])) for e in eyes])
    forward = Cameras(poses, 50.0, 50.0, 32, 32, 64, 64)
    assert camera_layout(forward) == "forward"
    outward = []
    for k in range(12):  # a walk-through: on a circle, looking away from its centre
        a = 2 * np.pi * k / 12
        eye = 0.5 * np.array([np.cos(a), np.sin(a), 0.0])
        outward.append(look_at(eye, 3 * eye))
    assert camera_layout(Cameras(np.stack(outward), 50.0, 50.0, 32, 32, 64, 64)) == "outward"


def test_pixel_footprint_is_distance_over_focal() -> None:
    cams = _orbit(radius=2.0, focal=80.0)
    assert pixel_footprint(cams, np.array([0.3, -0.2, 0.1])) == pytest.approx(2.0 / 80.0)


def _sphere_silhouettes(cams: Cameras, centre: np.ndarray, radius: float):
    """Exact silhouettes of a sphere: a pixel is inside when its ray passes within ``radius`` of the centre."""
    from nerftwin.scene.rays import camera_rays

    def silhouette(i: int) -> np.ndarray:
        o, d = camera_rays(cams, i)
        t = ((centre - o) * d).sum(axis=1)
        miss = np.linalg.norm(o + t[:, None] * d - centre, axis=1)
        return (miss <= radius).reshape(int(cams.height[i]), int(cams.width[i]))

    return silhouette


def test_visual_hull_of_a_sphere_is_its_box() -> None:
    cams = _orbit(n=24, radius=2.0, center=(0.3, -0.2, 0.1), size=96, focal=110.0)
    centre, radius = np.array([0.5, -0.1, 0.2]), 0.25
    box = visual_hull_box(cams, _sphere_silhouettes(cams, centre, radius), loose_region(cams))
    assert box is not None
    truth = np.stack([centre - radius, centre + radius])
    assert np.all(box[0] <= truth[0] + 1e-9) and np.all(box[1] >= truth[1] - 1e-9)  # holds the sphere
    # and is tight: the hull of 24 views is a little larger than the sphere, plus a refined voxel (~1.6 cm)
    # and a pixel (~1.8 cm at 2 m) of tolerance on each side: 8 cm, a third of the radius
    assert np.all(truth[0] - box[0] < 0.08) and np.all(box[1] - truth[1] < 0.08)


def test_visual_hull_of_empty_silhouettes_is_none() -> None:
    cams = _orbit()
    assert visual_hull_box(cams, lambda i: np.zeros((64, 64), bool), loose_region(cams)) is None


def test_grid_centres_cover_the_box() -> None:
    centres, shape, side = grid_centres(np.array([[0.0, 0.0, 0.0], [2.0, 1.0, 0.5]]), 8)
    assert side == pytest.approx(0.25)
    assert tuple(shape) == (8, 4, 2)
    np.testing.assert_allclose(centres.min(axis=0), [0.125, 0.125, 0.125])
    np.testing.assert_allclose(centres.max(axis=0), [1.875, 0.875, 0.375])


def test_sparse_points_box_and_its_errors() -> None:
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-1, 1, (1000, 3))
    box = sparse_points_box(xyz, percentile=0.0, margin=0.1)
    np.testing.assert_allclose(box[0], xyz.min(axis=0) - 0.1 * (xyz.max(axis=0) - xyz.min(axis=0)).max())
    with pytest.raises(InputError):
        sparse_points_box(xyz[:3])


def test_project_points_agrees_with_the_orbit() -> None:  # the hull relies on this convention
    cams = _orbit()
    uv, depth = project_points(cams, 0, np.array([[0.3, -0.2, 0.1]]))
    np.testing.assert_allclose(uv[0], [32.0, 32.0], atol=1e-9)
    assert depth[0] == pytest.approx(2.0)
