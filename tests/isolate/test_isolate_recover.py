"""Backdrop planes and recovery (nerftwin.isolate.recover)."""

import numpy as np
import pytest

from nerftwin.errors import InputError
from nerftwin.isolate.cluster import NOISE
from nerftwin.isolate.recover import Plane, fit_backdrop_planes, on_planes, recover_off_planes, recover_radius


def _floor_and_wall(seed: int = 0, sigma: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """A 1 × 1 m floor at z = 0 and a 1 × 0.5 m wall at y = 0.5 (σ noise), plus 300 random points."""
    rng = np.random.default_rng(seed)
    floor = np.column_stack([rng.uniform(-0.5, 0.5, 6000), rng.uniform(-0.5, 0.5, 6000), rng.normal(0, sigma, 6000)])
    wall = np.column_stack([rng.uniform(-0.5, 0.5, 3000), rng.normal(0.5, sigma, 3000), rng.uniform(0, 0.5, 3000)])
    air = rng.uniform([-0.5, -0.5, 0.05], [0.5, 0.45, 0.5], size=(300, 3))
    return np.concatenate([floor, wall, air]), np.repeat([0, 1, 2], [6000, 3000, 300])


def test_planes_of_a_floor_and_a_wall():
    xyz, which = _floor_and_wall()
    planes = fit_backdrop_planes(xyz, threshold=0.01)
    assert len(planes) == 2
    floor, wall = planes  # largest first
    assert abs(abs(floor.normal[2]) - 1) < 1e-3 and abs(floor.offset) < 5e-4
    assert abs(abs(wall.normal[1]) - 1) < 1e-3 and abs(abs(wall.offset) - 0.5) < 5e-4
    for plane in planes:
        assert 0.003 < plane.band < 0.005  # 4 σ with σ = 1 mm
    inside = on_planes(xyz, planes)
    assert inside[which < 2].mean() > 0.999 and inside[which == 2].mean() < 0.05


def test_a_thick_floor_is_one_plane_and_a_shelf_another():
    """A floor reconstructed 3 cm thick is one plane (not three stacked bands); a parallel shelf 10 cm up stays its
    own."""
    rng = np.random.default_rng(2)
    floor = np.column_stack([rng.uniform(-0.5, 0.5, 8000), rng.uniform(-0.5, 0.5, 8000), rng.uniform(0.0, 0.03, 8000)])
    shelf = np.column_stack([rng.uniform(-0.5, 0.5, 3000), rng.uniform(0.2, 0.5, 3000), rng.normal(0.13, 0.001, 3000)])
    planes = fit_backdrop_planes(np.concatenate([floor, shelf]), threshold=0.005)
    heights = sorted(-p.offset / p.normal[2] for p in planes)
    assert len(planes) == 2, heights
    assert abs(heights[0] - 0.015) < 0.003 and abs(heights[1] - 0.13) < 0.002
    assert all(p.band <= 0.005 for p in planes)
    assert planes[0].n_inliers > 0.8 * len(floor) * min(1.0, 50_000 / 11_000)  # the layers' inliers joined the floor


def test_plane_distance_and_json():
    plane = Plane(normal=(0.0, 0.0, 1.0), offset=-0.1, band=0.01, n_inliers=5)
    np.testing.assert_allclose(plane.distance(np.array([[0, 0, 0.1], [0, 0, 0.0], [5, 5, 0.3]])), [0.0, 0.1, 0.2])
    assert plane.to_json() == {"normal": [0.0, 0.0, 1.0], "offset": -0.1, "band": 0.01, "sigma": 0.0, "n_inliers": 5}


def test_no_plane_in_scattered_points_or_a_small_ring():
    rng = np.random.default_rng(1)
    assert fit_backdrop_planes(rng.uniform(-0.5, 0.5, size=(5000, 3)), threshold=0.01) == []
    # a green stripe around a cylinder is nearly flat but holds < 5 % of the backdrop colour
    xyz, _ = _floor_and_wall()
    angle = rng.uniform(0, 2 * np.pi, 300)
    ring = np.column_stack([0.035 * np.cos(angle), 0.035 * np.sin(angle), rng.uniform(0.05, 0.07, 300)])
    planes = fit_backdrop_planes(np.concatenate([xyz, ring]), threshold=0.01)
    assert len(planes) == 2 and not on_planes(ring, planes).any()


def test_plane_errors():
    with pytest.raises(InputError, match="threshold"):
        fit_backdrop_planes(np.zeros((10, 3)), threshold=0.0)


def _brute_force_recovery(xyz, objects, tau, candidates):
    """One round of the paper's rule by pairwise distances (the reference for the KD-tree)."""
    out = objects.copy()
    seeds = np.flatnonzero(objects != NOISE)
    for i in np.flatnonzero(candidates & (objects == NOISE)):
        d = np.linalg.norm(xyz[seeds] - xyz[i], axis=1)
        if d.min() <= tau:
            out[i] = objects[seeds[np.argmin(d)]]
    return out


def test_radius_rule_agrees_with_brute_force():
    rng = np.random.default_rng(2)
    xyz = rng.uniform(0, 0.3, size=(1500, 3))
    objects = np.full(len(xyz), NOISE)
    objects[:200] = rng.integers(0, 3, 200)
    candidates = rng.uniform(size=len(xyz)) < 0.7
    np.testing.assert_array_equal(
        recover_radius(xyz, objects, 0.02, candidates), _brute_force_recovery(xyz, objects, 0.02, candidates)
    )
    np.testing.assert_array_equal(
        recover_radius(xyz, objects, 0.03), _brute_force_recovery(xyz, objects, 0.03, np.ones(len(xyz), bool))
    )


def test_radius_rule_hand_example():
    # object points at x = 0 and 0.01; a chain of free points at 0.025, 0.04, 0.055 and one at 0.2
    xyz = np.array([[0, 0, 0], [0.01, 0, 0], [0.025, 0, 0], [0.04, 0, 0], [0.055, 0, 0], [0.2, 0, 0]], dtype=float)
    objects = np.array([0, 0, NOISE, NOISE, NOISE, NOISE])
    np.testing.assert_array_equal(
        recover_radius(xyz, objects, 0.02), [0, 0, 0, NOISE, NOISE, NOISE]
    )  # the paper: one round
    np.testing.assert_array_equal(recover_radius(xyz, objects, 0.02, steps=2), [0, 0, 0, 0, NOISE, NOISE])
    np.testing.assert_array_equal(recover_radius(xyz, objects, 0.02, steps=0), [0, 0, 0, 0, 0, NOISE])  # until stable
    # a recovered point joins the nearest object: objects 0 at x = 0 and 1 at x = 0.06
    two = np.array([0, NOISE, NOISE, NOISE, NOISE, 1])
    xyz2 = xyz.copy()
    xyz2[5] = [0.06, 0, 0]
    # 0.01 → 0 (0.01 away); 0.025 is 0.025 and 0.035 away: stays out; 0.04 and 0.055 → 1
    np.testing.assert_array_equal(recover_radius(xyz2, two, 0.02), [0, 0, NOISE, 1, 1, 1])


def test_plane_rule_recovers_a_stripe_but_not_the_floor():
    rng = np.random.default_rng(3)
    xyz_bg, which = _floor_and_wall(seed=3)
    # a cylinder (r 3.5 cm, 12 cm tall) on the floor; its band z ∈ [5, 7] cm is backdrop-coloured
    n = 3000
    angle = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0, 0.12, n)
    cylinder = np.column_stack([0.035 * np.cos(angle), 0.035 * np.sin(angle), z]) + rng.normal(0, 0.001, (n, 3))
    stripe = (z >= 0.05) & (z < 0.07)
    xyz = np.concatenate([xyz_bg, cylinder])
    objects = np.concatenate([np.full(len(xyz_bg), NOISE), np.where(stripe, NOISE, 0)])
    backdrop_coloured = np.concatenate([which < 2, stripe])
    planes = fit_backdrop_planes(xyz[backdrop_coloured], threshold=0.01)
    ours = recover_off_planes(xyz, objects, 0.02, planes)
    paper = recover_radius(xyz, objects, 0.02)
    on_cylinder = np.arange(len(xyz)) >= len(xyz_bg)
    floor = np.concatenate([which == 0, np.zeros(n, bool)])
    assert (ours[on_cylinder] == 0).all()  # the whole stripe is back
    assert (ours[floor] == NOISE).all()  # and no floor point
    assert (paper[on_cylinder] == 0).all() and (
        paper[floor] == 0
    ).sum() > 20  # the paper's rule takes the floor ring within τ (about 6000 × π (5.5² − 3.5²) cm² ≈ 34 points)


def test_recovery_errors():
    xyz, objects = np.zeros((3, 3)), np.array([0, NOISE, NOISE])
    with pytest.raises(InputError, match="tau"):
        recover_radius(xyz, objects, 0.0)
    with pytest.raises(InputError, match="steps"):
        recover_radius(xyz, objects, 0.02, steps=-1)
    # nothing to grow from: unchanged
    np.testing.assert_array_equal(recover_radius(xyz, np.full(3, NOISE), 0.02), np.full(3, NOISE))


def test_an_outlier_comes_back_only_on_the_surface_by_hand():
    from nerftwin.isolate.recover import recover_outliers

    # A wall of object 0 in the plane x = 0, points 2 mm apart (spacing 2 mm: reach 4 mm).
    y, z = np.meshgrid(np.arange(0.0, 0.04, 0.002), np.arange(0.01, 0.05, 0.002))
    wall = np.c_[np.zeros(y.size), y.ravel(), z.ravel()]
    probes = np.array(
        [
            [0.003, 0.02, 0.03],  # 3 mm off the wall: its own outlier (an edge, noise)
            [0.012, 0.02, 0.03],  # 12 mm off: within τ, a floater
            [0.0, 0.045, 0.03],  # 5 mm past the wall's edge, in its plane: beyond the reach
            [0.003, 0.01, 0.02],  # on the surface, but no outlier: left to the other rules
        ]
    )
    xyz = np.concatenate([wall, probes])
    objects = np.r_[np.zeros(len(wall)), np.full(len(probes), NOISE)].astype(np.int64)
    outliers = np.r_[np.zeros(len(wall), bool), [True, True, True, False]]
    out = recover_outliers(xyz, objects, outliers, tau=0.02)
    assert out[len(wall) :].tolist() == [0, NOISE, NOISE, NOISE]
    assert (out[: len(wall)] == 0).all()
    # the reach never exceeds τ: with τ = 2 mm the outlier 3 mm off stays out
    assert recover_outliers(xyz, objects, outliers, tau=0.002)[len(wall)] == NOISE


def test_feet_stand_raised_under_the_part_by_hand():
    from nerftwin.isolate.recover import recover_feet

    floor = Plane(normal=(0.0, 0.0, 1.0), offset=0.0, band=0.008, n_inliers=1000, sigma=0.002)
    # A wall of object 0 in the plane x = 0, from just above the band (z 9 mm) to 3 cm, points 2 mm apart.
    y, z = np.meshgrid(np.arange(0.0, 0.04, 0.002), np.arange(0.009, 0.03, 0.002))
    wall = np.c_[np.zeros(y.size), y.ravel(), z.ravel()]
    probes = np.array(
        [
            [0.0005, 0.02, 0.005],  # under the wall, 2.5 σ up: its foot
            [0.004, 0.02, 0.005],  # 4 mm out along the floor: within 3 σ = 6 mm (more than 2 spacings = 4 mm)
            [0.0005, 0.02, 0.003],  # 1.5 σ up: as likely the floor's own noise
            [0.015, 0.02, 0.006],  # 15 mm out: a floor point, however high
            [0.0, 0.02, -0.006],  # under the floor, the other side
        ]
    )
    xyz = np.concatenate([wall, probes])
    objects = np.r_[np.zeros(len(wall)), np.full(len(probes), NOISE)].astype(np.int64)
    candidates = np.r_[np.zeros(len(wall), bool), np.ones(len(probes), bool)]
    out = recover_feet(xyz, objects, [floor], candidates, tau=0.02)
    assert out[len(wall) :].tolist() == [0, 0, NOISE, NOISE, NOISE]


def test_a_raised_floor_point_is_a_foot_only_under_a_painted_surface():
    from nerftwin.isolate.recover import recover_feet

    floor = Plane(normal=(0.0, 0.0, 1.0), offset=0.0, band=0.008, n_inliers=1000, sigma=0.002)
    # The wall of the test above, and a floor around the probe: a 2 mm grid at z = 0, 2–12 mm out from the wall.
    y, z = np.meshgrid(np.arange(0.0, 0.04, 0.002), np.arange(0.009, 0.03, 0.002))
    wall = np.c_[np.zeros(y.size), y.ravel(), z.ravel()]
    fx, fy = np.meshgrid(np.arange(0.002, 0.013, 0.002), np.arange(0.0, 0.04, 0.002))
    ground = np.c_[fx.ravel(), fy.ravel(), np.zeros(fx.size)]
    probe = np.array([[0.0005, 0.02, 0.005]])  # 2.5 σ up under the wall
    xyz = np.concatenate([wall, ground, probe])
    objects = np.r_[np.zeros(len(wall)), np.full(len(ground) + 1, NOISE)].astype(np.int64)
    band_points = np.r_[np.zeros(len(wall), bool), np.ones(len(ground) + 1, bool)]
    own_colour = np.r_[np.zeros(len(wall), bool), np.ones(len(ground) + 1, bool)]  # only the floor is backdrop
    painted_wall = np.ones(len(xyz), bool)  # the wall above is backdrop-coloured too: a stripe
    assert recover_feet(xyz, objects, [floor], band_points, 0.02)[-1] == 0  # no paint test: taken
    assert recover_feet(xyz, objects, [floor], band_points, 0.02, painted=own_colour)[-1] == NOISE  # floor noise
    assert recover_feet(xyz, objects, [floor], band_points, 0.02, painted=painted_wall)[-1] == 0  # the stripe's foot
    # A stripe wholly inside the band: no painted point above it, but its points stand high around the probe.
    high = np.c_[np.full(20, 0.0008), np.linspace(0.01, 0.03, 20), np.full(20, 0.006)]
    xyz2 = np.concatenate([wall, ground, high, probe])
    objects2 = np.r_[np.zeros(len(wall)), np.full(len(ground) + 21, NOISE)].astype(np.int64)
    band2 = np.r_[np.zeros(len(wall), bool), np.ones(len(ground) + 21, bool)]
    out = recover_feet(xyz2, objects2, [floor], band2, 0.02, painted=band2)
    assert out[-1] == 0 and (out[len(wall) + len(ground) : -1] == 0).all()
    assert (out[len(wall) : len(wall) + len(ground)] == NOISE).all()  # the floor itself stays floor


def test_painted_anchors_by_hand():
    from nerftwin.isolate.recover import painted_anchors

    # Cluster 0: a 20 × 20 patch (400 points, 5 mm grid) far away; clusters 1 and 2: 3 × 4 fragments either side of
    # a painted 10 × 4 sheet S (40 points) that touches them; threshold 60 (S and the fragments: 64).
    def sheet(x0, nx, ny=4, z=0.0):
        xy = np.stack(np.meshgrid(np.arange(nx), np.arange(ny)), -1).reshape(-1, 2) * 0.005 + [x0, 0.0]
        return np.c_[xy, np.full(nx * ny, z)]

    big = sheet(1.0, 20, 20)
    left, surface, right = sheet(0.0, 3), sheet(0.015, 10), sheet(0.065, 3)
    xyz = np.concatenate([big, left, right, surface])
    labels = np.r_[np.zeros(400), np.ones(12), np.full(12, 2), np.full(40, NOISE)].astype(np.int64)
    painted = np.r_[np.zeros(424, bool), np.ones(40, bool)]
    anchors = np.array([True, False, False])
    out = painted_anchors(xyz, labels, anchors, painted, eps=0.008, min_points=4, tau=0.02, threshold=60)
    assert out.tolist() == [True, True, True]
    assert painted_anchors(xyz, labels, anchors, painted, 0.008, 4, 0.02, threshold=70).tolist() == [
        True,
        False,
        False,
    ]  # 64 points are too few
    # The same sheet touching the big cluster: that object's, not a new one.
    near_big = np.concatenate([big + [-0.99, 0.03, 0.0], left, right, surface])  # 1.5 cm beyond the sheet, in y
    out = painted_anchors(near_big, labels, anchors, painted, 0.008, 4, 0.02, threshold=60)
    assert out.tolist() == [True, False, False]
    # A sheet with more points than the largest cluster (an unfitted wall) makes no object.
    wall = sheet(0.015, 10, 45)  # 450 points
    xyz3 = np.concatenate([big, left, right, wall])
    labels3 = np.r_[labels[:424], np.full(450, NOISE)]
    painted3 = np.r_[np.zeros(424, bool), np.ones(450, bool)]
    assert painted_anchors(xyz3, labels3, anchors, painted3, 0.008, 4, 0.02, 60).tolist() == [True, False, False]
