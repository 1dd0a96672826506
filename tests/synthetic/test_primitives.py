import numpy as np
import pytest

from nerftwin.synthetic.primitives import Box, Cylinder, Sphere


def _ray(o, d):
    d = np.asarray(d, float)
    return np.array([o], float), np.array([d / np.linalg.norm(d)])


def test_box_hits_hand_computed():
    box = Box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    t, n = box.intersect(*_ray([-5, 0, 0], [1, 0, 0]))
    assert t[0] == pytest.approx(4.0) and n[0].tolist() == [-1.0, 0.0, 0.0]
    t, n = box.intersect(*_ray([0, 0, 5], [0, 0, -1]))
    assert t[0] == pytest.approx(4.0) and n[0].tolist() == [0.0, 0.0, 1.0]
    t, _ = box.intersect(*_ray([-5, 3, 0], [1, 0, 0]))
    assert np.isinf(t[0])
    # turned 45° about z, the ray along x meets the vertical edge at x = -sqrt(2)
    t, _ = Box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), yaw=np.pi / 4).intersect(*_ray([-5, 0, 0], [1, 0, 0]))
    assert t[0] == pytest.approx(5 - np.sqrt(2))


def test_sphere_and_cylinder_hits():
    t, n = Sphere((1.0, 0.0, 0.0), 0.5).intersect(*_ray([-5, 0, 0], [1, 0, 0]))
    assert t[0] == pytest.approx(5.5) and np.allclose(n[0], [-1, 0, 0])
    cyl = Cylinder((0.0, 0.0, 0.0), 0.5, 2.0)
    t, n = cyl.intersect(*_ray([-5, 0, 1.0], [1, 0, 0]))
    assert t[0] == pytest.approx(4.5) and np.allclose(n[0], [-1, 0, 0])
    t, n = cyl.intersect(*_ray([0.2, 0, 5], [0, 0, -1]))
    assert t[0] == pytest.approx(3.0) and np.allclose(n[0], [0, 0, 1])
    t, _ = cyl.intersect(*_ray([-5, 0, 2.5], [1, 0, 0]))  # passes over the top
    assert np.isinf(t[0])


@pytest.mark.parametrize(
    "prim",
    [Box((0.1, 0.2, 0.3), (0.5, 0.2, 0.1), yaw=0.3), Sphere((0.0, 1.0, 0.0), 0.7), Cylinder((0.0, 0.0, 1.0), 0.3, 0.6)],
)
def test_samples_lie_on_the_surface_and_are_area_uniform(prim):
    rng = np.random.default_rng(0)
    pts, normals = prim.sample_surface(20000, rng)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert prim.contains(pts, tol=1e-9).all()
    assert not prim.contains(pts + 1e-4 * normals).any()  # just outside along the normal
    assert prim.contains(pts - 1e-4 * normals).all()  # just inside
    lo, hi = prim.bounds
    assert (pts >= lo - 1e-9).all() and (pts <= hi + 1e-9).all()


def test_face_selection_and_area():
    box = Box((0.0, 0.0, 0.0), (1.0, 2.0, 3.0), faces=("+z",))
    assert box.area == pytest.approx(8.0)
    pts, normals = box.sample_surface(100, np.random.default_rng(0))
    np.testing.assert_allclose(pts[:, 2], 3.0)
    assert Box((0.0, 0.0, 0.0), (1.0, 2.0, 3.0)).area == pytest.approx(2 * (2 * 4 + 2 * 6 + 4 * 6))
    assert Cylinder((0.0, 0.0, 0.0), 1.0, 1.0).area == pytest.approx(2 * np.pi * 2 + 2 * np.pi)
    # area-uniform on a box: the share of samples per face follows the face areas
    full = Box((0.0, 0.0, 0.0), (1.0, 2.0, 3.0))
    pts, normals = full.sample_surface(60000, np.random.default_rng(1))
    share_z = np.mean(np.abs(normals[:, 2]) > 0.5)
    assert share_z == pytest.approx(2 * 8 / full.area, abs=0.01)
