import json

import numpy as np
import pytest
from robust_helpers import run_cli

from nerftwin.errors import InputError
from nerftwin.export.grid import GridConfig, grid_shape, sample_grid
from nerftwin.io.grid import DensityGrid, read_density_grid, write_density_grid
from nerftwin.plan.trajectory import ContactConfig, DustError, plan_contact, principal_axes
from nerftwin.synthetic import build_scene
from nerftwin.synthetic.field import AnalyticField
from nerftwin.synthetic.scenes import OBJECT_AXIS


@pytest.fixture(scope="module")
def object_grid() -> DensityGrid:
    field = AnalyticField(build_scene("object"), sigma=100.0)
    return sample_grid(field.density, np.full(3, -0.3), np.full(3, 0.3), GridConfig(resolution=97))


def test_grid_index_convention_and_round_trip(tmp_path):
    lo, hi = np.array([0.0, -1.0, 2.0]), np.array([1.0, 1.0, 3.0])
    grid = sample_grid(lambda p: p[:, 0] + 10 * p[:, 1] + 100 * p[:, 2], lo, hi, GridConfig(resolution=11, chunk=7))
    assert grid.density.shape == (6, 11, 6)  # equal spacing 0.2 on every axis
    i, j, k = 3, 4, 5
    x, y, z = lo + np.array([i, j, k]) / (np.array(grid.density.shape) - 1) * (hi - lo)  # DESIGN.md's formula
    assert grid.density[i, j, k] == pytest.approx(x + 10 * y + 100 * z, rel=1e-6)
    back = read_density_grid(write_density_grid(tmp_path / "d.npz", grid))
    np.testing.assert_array_equal(back.density, grid.density)
    assert back.sample(np.array([[x, y, z]]))[0] == pytest.approx(
        x + 10 * y + 100 * z, rel=1e-5
    )  # trilinear is exact on a linear field


def test_direction_follows_the_true_axis(object_grid):
    plan = plan_contact(object_grid, ContactConfig(threshold=10.0, step=0.5))
    angle = np.degrees(np.arccos(min(1.0, abs(np.dot(plan["direction"], OBJECT_AXIS)))))
    assert angle < 2.0
    # the waypoints are centroid ± step · direction, with the centroid of the occupied points
    occupied = object_grid.points(np.argwhere(object_grid.density > 10.0))
    centroid = occupied.mean(axis=0)
    np.testing.assert_allclose(plan["centroid"], centroid, atol=1e-9)
    np.testing.assert_allclose(plan["waypoints"][0], centroid - 0.5 * np.asarray(plan["direction"]), atol=1e-9)
    np.testing.assert_allclose(plan["waypoints"][1], centroid + 0.5 * np.asarray(plan["direction"]), atol=1e-9)
    assert plan["variance"] == pytest.approx(occupied.var(axis=0).sum())
    assert plan["clearance"]["max_density_before_target"] < 10.0  # free path outside the part
    assert plan["clearance"]["distance_to_target"] > 0.2


def test_minor_axis_is_perpendicular(object_grid):
    major = plan_contact(object_grid, ContactConfig(principal_axis=0))
    minor = plan_contact(object_grid, ContactConfig(principal_axis=2))
    assert abs(np.dot(major["direction"], minor["direction"])) < 1e-6


def test_floaters_trip_the_variance_check():
    rng = np.random.default_rng(0)
    floaters = rng.uniform(-0.28, 0.28, size=(400, 3))
    field = AnalyticField(build_scene("object"), sigma=100.0, floaters=floaters, floater_radius=0.02)
    grid = sample_grid(field.density, np.full(3, -0.3), np.full(3, 0.3), GridConfig(resolution=65))
    with pytest.raises(DustError, match="floaters"):
        plan_contact(grid)
    forced = plan_contact(grid, force=True)
    assert forced["variance"] > forced["variance_limit"]


def test_hand_computed_two_points():
    density = np.zeros((3, 3, 3))
    density[0, 1, 1] = density[2, 1, 1] = 50.0  # at x = 0 and x = 2 on a unit-spaced grid
    grid = DensityGrid(density, np.zeros(3), np.full(3, 2.0))
    plan = plan_contact(grid, ContactConfig(step=1.5, max_variance=10.0))
    np.testing.assert_allclose(plan["centroid"], [1, 1, 1])
    np.testing.assert_allclose(plan["direction"], [1, 0, 0])
    np.testing.assert_allclose(plan["variance"], 1.0)  # ((0 - 1)² + (2 - 1)²) / 2
    np.testing.assert_allclose(plan["waypoints"], [[-0.5, 1, 1], [2.5, 1, 1]])


def test_errors():
    grid = DensityGrid(np.zeros((4, 4, 4)), np.zeros(3), np.ones(3))
    with pytest.raises(InputError, match="no grid point"):
        plan_contact(grid)
    single = np.zeros((4, 4, 4))
    single[1, 1, 1] = 100
    with pytest.raises(InputError, match="at least 2"):
        plan_contact(DensityGrid(single, np.zeros(3), np.ones(3)))
    with pytest.raises(InputError, match="zero or negative"):
        grid_shape(np.zeros(3), np.array([1.0, 0.0, 1.0]), 10)
    with pytest.raises(InputError):
        DensityGrid(np.zeros((4, 4, 4)), np.ones(3), np.zeros(3))
    with pytest.raises(InputError):
        principal_axes(np.zeros((5, 3)))


def test_cli_contact(tmp_path, object_grid):
    write_density_grid(tmp_path / "density.npz", object_grid)

    def run(*a):
        return run_cli("plan", "contact", *a)

    result = run(str(tmp_path / "density.npz"), "-o", str(tmp_path / "waypoints.json"), "--step", "0.4")
    assert result.returncode == 0, result.stderr
    plan = json.loads((tmp_path / "waypoints.json").read_text())
    assert {"threshold", "n_points", "variance", "centroid", "direction", "waypoints"} <= set(plan)
    assert (tmp_path / "waypoints.png").stat().st_size > 1000
    cropped = run(str(tmp_path), "-o", str(tmp_path / "w2.json"), "--bbox", "0,0,-0.3,0.3,0.3,0.3")
    assert cropped.returncode == 0, cropped.stderr
    assert json.loads((tmp_path / "w2.json").read_text())["n_points"] < plan["n_points"]
    none = run(str(tmp_path / "density.npz"), "-o", str(tmp_path / "w3.json"), "--threshold", "1000")
    assert none.returncode == 1 and "lower --threshold" in none.stderr and not (tmp_path / "w3.json").exists()
