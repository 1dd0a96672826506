"""Nearest neighbours, Chamfer, F-score, normalisation and trimming: hand values, references, errors."""

import numpy as np
import pytest

from nerftwin.errors import InputError
from nerftwin.evaluate.clouds import (
    chamfer,
    check_points,
    fscore,
    nearest_distances,
    nearest_distances_brute,
    normalization,
    trim_farthest,
    trim_to_equal,
)

# A = {(0,0,0), (1,0,0)}, B = {(0,0,0), (0,2,0)}.
# A→B: 0 and min(1, √5) = 1 → mean 0.5;  B→A: 0 and min(2, √5) = 2 → mean 1.
# Chamfer = 0.5 + 1 = 1.5; squared: (0 + 1)/2 + (0 + 4)/2 = 2.5.
A = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
B = np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0]])


def test_chamfer_by_hand():
    result = chamfer(A, B)
    assert result.a_to_b == pytest.approx(0.5)
    assert result.b_to_a == pytest.approx(1.0)
    assert result.chamfer == pytest.approx(1.5)
    assert result.chamfer_squared == pytest.approx(2.5)


def test_fscore_by_hand_and_swap():
    # τ = 1: both A points are within 1 of B (the boundary counts) → precision 1; one of the two
    # B points is within 1 of A → recall 0.5; F = 2·1·0.5 / 1.5 = 2/3.
    result = fscore(A, B, tau=1.0)
    assert (result.precision, result.recall) == (1.0, 0.5)
    assert result.f == pytest.approx(2.0 / 3.0)
    swapped = fscore(B, A, tau=1.0)
    assert (swapped.precision, swapped.recall) == (0.5, 1.0) and swapped.f == pytest.approx(result.f)
    assert fscore(A + 10.0, B, tau=1.0).f == 0.0
    with pytest.raises(InputError, match="positive"):
        fscore(A, B, tau=0.0)


def test_chamfer_is_symmetric_and_permutation_invariant():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(500, 3)), rng.normal(size=(300, 3)) + 0.2
    ab, ba = chamfer(a, b), chamfer(b, a)
    assert ab.chamfer == pytest.approx(ba.chamfer, rel=1e-12)
    assert ab.chamfer_squared == pytest.approx(ba.chamfer_squared, rel=1e-12)
    assert ab.a_to_b == pytest.approx(ba.b_to_a, rel=1e-12)
    shuffled = chamfer(a[rng.permutation(500)], b[rng.permutation(300)])
    assert shuffled.chamfer == pytest.approx(ab.chamfer, rel=1e-12)
    assert chamfer(a, a).chamfer == 0.0


def test_kd_tree_agrees_with_brute_force_on_planar_clouds():
    # Surface data queried from empty space (the case the KD-tree is chosen for).
    rng = np.random.default_rng(1)
    floor = np.c_[rng.uniform(-1, 1, (3000, 2)), np.zeros(3000)]
    wall = np.c_[rng.uniform(-1, 1, 2000), np.ones(2000), rng.uniform(0, 1, 2000)]
    ref = np.concatenate([floor, wall])
    query = np.c_[rng.uniform(-1, 1, (1000, 2)), rng.uniform(0.0, 0.9, 1000)]
    d_fast, i_fast = nearest_distances(query, ref)
    d_slow, i_slow = nearest_distances_brute(query, ref)
    np.testing.assert_allclose(d_fast, d_slow, rtol=0, atol=1e-12)
    assert np.mean(i_fast == i_slow) > 0.99  # ties may pick another point at the same distance


def test_normalization_modes():
    rng = np.random.default_rng(2)
    xyz = rng.normal(size=(200, 3)) * 3.0 + [5.0, -2.0, 1.0]
    unit = normalization(xyz, "unit").apply(xyz)
    np.testing.assert_allclose(unit.mean(axis=0), 0.0, atol=1e-12)
    assert np.linalg.norm(unit, axis=1).max() == pytest.approx(1.0)
    centred = normalization(xyz, "center").apply(xyz)
    np.testing.assert_allclose(centred, xyz - xyz.mean(axis=0))
    np.testing.assert_array_equal(normalization(xyz, "none").apply(xyz), xyz)
    with pytest.raises(InputError, match="unknown normalisation"):
        normalization(xyz, "sphere")
    with pytest.raises(InputError, match="coincide"):
        normalization(np.ones((5, 3)), "unit")


def test_trim_drops_the_farthest_points_from_the_origin():
    xyz = np.array([[0.0, 0, 0], [5.0, 0, 0], [1.0, 0, 0], [0, -3.0, 0], [0, 0, 2.0]])
    np.testing.assert_array_equal(trim_farthest(xyz, 3), [0, 2, 4])  # radii 0, 5, 1, 3, 2
    np.testing.assert_array_equal(trim_farthest(xyz, 5), np.arange(5))
    with pytest.raises(InputError):
        trim_farthest(xyz, 6)
    ka, kb = trim_to_equal(xyz, xyz[:2])
    assert len(ka) == len(kb) == 2
    np.testing.assert_array_equal(ka, [0, 2])
    np.testing.assert_array_equal(kb, [0, 1])


def test_bad_clouds_are_refused_with_a_clear_message():
    with pytest.raises(InputError, match="no points"):
        check_points(np.zeros((0, 3)), "A")
    with pytest.raises(InputError, match="shape"):
        check_points(np.zeros((4, 2)), "A")
    bad = np.array([[0.0, 0, 0], [np.nan, 0, 0], [np.inf, 1, 1]])
    with pytest.raises(InputError, match="2 points with NaN.*--drop-nonfinite"):
        check_points(bad, "A")
    assert len(check_points(bad, "A", drop_nonfinite=True)) == 1
    with pytest.raises(InputError, match="no points"):
        chamfer(np.zeros((0, 3)), B)
