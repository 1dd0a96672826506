"""Earth Mover's distance: exact against brute force, approximations against exact and closed forms."""

import itertools

import numpy as np
import pytest

from nerftwin.errors import InputError
from nerftwin.evaluate.clouds import normalization
from nerftwin.evaluate.emd import (
    earth_movers_distance,
    emd_assignment,
    emd_exact,
    emd_grid,
    emd_sinkhorn,
    emd_sliced,
    quantize,
    sliced_projected,
)
from nerftwin.synthetic import build_scene

# Documented error (emd.py, README, benchmarks/emd_accuracy.py): ``grid`` is within 5 % of the exact
# EMD when the EMD is at least about one cell size, and always within its reported bound.
GRID_REL_ERROR = 0.05


def brute_force_emd(a: np.ndarray, b: np.ndarray) -> float:
    """Mean cost of the best bijection, by trying all of them (tiny clouds only)."""
    n = len(a)
    cost = np.linalg.norm(a[:, None] - b[None], axis=2)
    return min(cost[np.arange(n), list(perm)].sum() for perm in itertools.permutations(range(n))) / n


def test_exact_equals_brute_force_and_assignment():
    rng = np.random.default_rng(0)
    for _ in range(3):
        a, b = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
        assert emd_exact(a, b).emd == pytest.approx(brute_force_emd(a, b), rel=1e-9)
    a, b = rng.normal(size=(300, 3)), rng.uniform(size=(300, 3))
    assert emd_exact(a, b).emd == pytest.approx(emd_assignment(a, b), rel=1e-9)


def test_exact_by_hand_with_unequal_sizes():
    # On a line: A = {0}, B = {1, 3}: half the mass goes 1, half goes 3 → 0.5·1 + 0.5·3 = 2.
    a = np.array([[0.0, 0.0, 0.0]])
    b = np.array([[1.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    assert emd_exact(a, b).emd == pytest.approx(2.0)
    assert emd_exact(b, a).emd == pytest.approx(2.0)


def test_emd_invariances():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(200, 3)), rng.normal(size=(150, 3)) + [0.5, 0, 0]
    value = emd_exact(a, b).emd
    assert emd_exact(b, a).emd == pytest.approx(value, rel=1e-9)
    assert emd_exact(a[rng.permutation(200)], b[rng.permutation(150)]).emd == pytest.approx(value, rel=1e-9)
    assert emd_exact(a, a).emd == pytest.approx(0.0, abs=1e-12)


def test_translation_has_emd_equal_to_its_length():
    # No plan can move the mean by t for less than |t| (Jensen), and the translation itself costs |t|.
    rng = np.random.default_rng(2)
    a = rng.normal(size=(400, 3))
    t = np.array([0.3, -0.1, 0.2])
    assert emd_exact(a, a + t).emd == pytest.approx(np.linalg.norm(t), rel=1e-9)


def test_grid_is_within_its_bound_of_exact():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(2500, 3))
    b = rng.normal(size=(2000, 3)) * [1.3, 1.0, 0.7] + [0.2, 0.0, 0.0]
    exact = emd_exact(a, b).emd
    for cells in (64, 256, 1024):
        grid = emd_grid(a, b, cells=cells)
        assert max(grid.details["cells_a"], grid.details["cells_b"]) <= cells
        assert abs(grid.emd - exact) <= grid.error_bound + 1e-9
    assert abs(grid.emd - exact) / exact < 0.05  # 1024 cells
    # Identical clouds bin identically: exactly zero.
    assert emd_grid(a, a.copy(), cells=256).emd == pytest.approx(0.0, abs=1e-9)
    # Clouds with fewer points than cells are solved exactly.
    small = emd_grid(a[:300], b[:200], cells=1024)
    assert small.error_bound == 0.0 and small.emd == pytest.approx(emd_exact(a[:300], b[:200]).emd, rel=1e-9)


def test_quantize_keeps_the_mass_and_bounds_its_error():
    rng = np.random.default_rng(4)
    xyz = rng.uniform(size=(5000, 3))
    q = quantize(xyz, np.zeros(3), 0.25)
    assert len(q.weights) == 64 and q.weights.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(q.weights @ q.centroids, xyz.mean(axis=0), atol=1e-12)
    assert 0 < q.mean_error < np.sqrt(3) * 0.25


def test_grid_on_10k_room_clouds_against_closed_forms():
    # Translation: EMD = |t|. Dilation by s about the centroid c: EMD = |s − 1|·mean|x − c| (the
    # 1-Lipschitz potential |x − c| certifies it). 10 k surface points of the unit-normalised room;
    # the EMD is a few cell sizes, the regime where the documented error applies.
    rng = np.random.default_rng(5)
    a = build_scene("room").sample_surfaces(300.0, rng)["xyz"]
    a = normalization(a, "unit").apply(a[rng.choice(len(a), 10_000, replace=False)])
    c = a.mean(axis=0)
    t = np.array([0.12, 0.05, 0.0])
    for b, truth in ((a + t, np.linalg.norm(t)), (c + 1.2 * (a - c), 0.2 * np.mean(np.linalg.norm(a - c, axis=1)))):
        grid = emd_grid(a, b, cells=2048)
        assert truth > 1.5 * grid.details["cell_size"]
        assert abs(grid.emd - truth) <= grid.error_bound
        assert abs(grid.emd - truth) / truth < GRID_REL_ERROR


def test_sinkhorn_is_close_to_the_grid_and_not_below_it():
    rng = np.random.default_rng(6)
    a, b = rng.normal(size=(3000, 3)), rng.normal(size=(3000, 3)) + [0.4, 0.0, 0.0]
    grid = emd_grid(a, b, cells=256)
    sink = emd_sinkhorn(a, b, cells=256, reg=0.01)
    assert sink.method == "sinkhorn" and sink.error_bound is None
    assert sink.details["cells_a"] == grid.details["cells_a"]
    # The entropic plan is feasible for the same centroids, so it costs at least their exact OT.
    assert grid.emd - 1e-4 <= sink.emd <= grid.emd * 1.1
    with pytest.raises(InputError):
        emd_sinkhorn(a, b, reg=0.0)


def test_sliced_matches_pot_and_halves_a_translation():
    import ot

    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(2000, 3)), rng.normal(size=(2000, 3)) + [0.1, 0.2, 0.0]
    directions = rng.normal(size=(3, 40))
    directions /= np.linalg.norm(directions, axis=0)
    reference = ot.sliced_wasserstein_distance(a, b, projections=directions, p=1)
    assert sliced_projected(a, b, directions) == pytest.approx(float(reference), rel=1e-9)
    # For a translation every projection moves by |t·θ|; the mean of |cos| over the sphere is 1/2.
    t = np.array([0.0, 0.0, 1.0])
    value = emd_sliced(a, a + t, projections=2000).emd
    assert value == pytest.approx(0.5, rel=0.03)


def test_dispatch_and_errors():
    rng = np.random.default_rng(8)
    a, b = rng.normal(size=(100, 3)), rng.normal(size=(120, 3))
    assert earth_movers_distance(a, b).method == "exact"
    assert earth_movers_distance(a, b, exact_max_points=50, cells=64).method == "grid"
    with pytest.raises(InputError, match="unknown EMD method"):
        earth_movers_distance(a, b, "fast")
    with pytest.raises(InputError, match="too large"):
        emd_exact(a, b, max_points=50)
    with pytest.raises(InputError, match="at least 1 cell"):
        emd_grid(a, b, cells=0)
    with pytest.raises(InputError, match="projection"):
        emd_sliced(a, b, projections=0)
    with pytest.raises(InputError, match="equal size"):
        emd_assignment(a, b)


@pytest.mark.slow
def test_grid_against_exact_on_random_5k_clouds():
    # One 5 k vs 5 k pair solved exactly (~15 s, ~1 GB) at the cells per point of 4096 for 10 k (the 10 k
    # figure is benchmarks/emd_accuracy.py's): the grid is 3.7-4.0 % high over seeds 1, 2, 9.
    rng = np.random.default_rng(9)
    a = rng.normal(size=(5_000, 3))
    b = rng.normal(size=(5_000, 3)) * [1.2, 1.0, 0.8] + [0.3, 0.0, 0.0]
    exact = emd_exact(a, b, max_points=5_000).emd
    grid = emd_grid(a, b, cells=2048)
    assert abs(grid.emd - exact) <= grid.error_bound
    assert abs(grid.emd - exact) / exact < GRID_REL_ERROR
