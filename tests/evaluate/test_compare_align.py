"""ICP: a synthetic part moved by a known transform is put back to under 1 mm / 0.5°."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nerftwin.capture.pose_math import rotation_angle_deg, transform_points
from nerftwin.errors import InputError
from nerftwin.evaluate.align import icp, principal_axes_starts
from nerftwin.synthetic import build_scene


def part_samples(scene: str, n_target: float, n_source: float, seed: int, objects=None):
    """Two independent area-uniform samplings of a scene's surfaces (no shared points)."""
    built = build_scene(scene)
    rng = np.random.default_rng(seed)
    target = built.sample_surfaces(n_target, rng, objects=objects)["xyz"]
    source = built.sample_surfaces(n_source, rng, objects=objects)["xyz"]
    return source, target


def test_rigid_icp_recovers_a_known_motion_of_the_object_part():
    # The `object` scene's bar with ball ends (metres), moved by 12° and 4 cm.
    source, target = part_samples("object", 2e5, 4e4, seed=0)
    rotation = Rotation.from_euler("xyz", [8.0, -5.0, 12.0], degrees=True).as_matrix()
    shift = np.array([0.03, -0.02, 0.015])
    moved = source @ rotation.T + shift
    result = icp(moved, target, init="identity", max_points=5000)
    # The truth takes `moved` back onto `source`: R^T (x − t).
    assert rotation_angle_deg(result.rotation[None], rotation.T[None])[0] < 0.5
    error_mm = 1000 * np.linalg.norm(result.apply(moved) - source, axis=1).max()
    assert error_mm < 1.0
    assert result.scale == 1.0 and result.init == "identity"
    assert result.rmse < 0.002


def test_similarity_icp_with_principal_axes_start_when_frames_differ():
    # The tabletop's four objects (an asymmetric set), turned by large angles, scaled 2.5× and moved
    # far away: identity cannot converge, a principal-axes start does.
    source, target = part_samples("tabletop", 2e5, 4e4, seed=1, objects=[2, 3, 4, 5])
    rotation = Rotation.from_euler("zyx", [130.0, 40.0, -70.0], degrees=True).as_matrix()
    scale, shift = 2.5, np.array([1.0, 2.0, -0.5])
    moved = scale * source @ rotation.T + shift
    result = icp(moved, target, scale=True, init="auto", max_points=5000)
    assert result.init == "pca"
    assert result.scale == pytest.approx(1.0 / scale, rel=1e-3)
    assert rotation_angle_deg(result.rotation[None], rotation.T[None])[0] < 0.5
    assert 1000 * np.linalg.norm(result.apply(moved) - source, axis=1).max() < 1.0


def test_trimmed_icp_ignores_clutter():
    source, target = part_samples("object", 2e5, 4e4, seed=2)
    rng = np.random.default_rng(3)
    rotation = Rotation.from_euler("z", 6.0, degrees=True).as_matrix()
    clutter = rng.uniform(-0.3, 0.3, size=(len(source) // 8, 3)) + [0.0, 0.0, 0.4]
    moved = np.concatenate([source @ rotation.T, clutter])
    result = icp(moved, target, init="identity", trim=0.2, max_points=6000)
    assert rotation_angle_deg(result.rotation[None], rotation.T[None])[0] < 0.5
    assert 1000 * np.linalg.norm(result.apply(moved[: len(source)]) - source, axis=1).max() < 1.0


def test_principal_axes_starts_are_proper_rotations_onto_the_target_axes():
    rng = np.random.default_rng(4)
    source = rng.normal(size=(2000, 3)) * [3.0, 1.0, 0.3]
    rotation = Rotation.from_euler("xyz", [30, 60, -20], degrees=True).as_matrix()
    target = 2.0 * source @ rotation.T + [1.0, 0.0, 0.0]
    starts = principal_axes_starts(source, target, scale=True)
    assert len(starts) == 4
    for m in starts:
        assert np.linalg.det(m[:3, :3] / 2.0) == pytest.approx(1.0, rel=1e-2)
    # One of the four is the true transform (up to sampling noise of the axes).
    errors = [np.abs(transform_points(m, source) - target).max() for m in starts]
    assert min(errors) < 0.2


def test_icp_errors():
    pts = np.random.default_rng(5).normal(size=(50, 3))
    with pytest.raises(InputError, match="at least 3"):
        icp(pts[:2], pts)
    with pytest.raises(InputError, match="unknown ICP start"):
        icp(pts, pts, init="random")
    with pytest.raises(InputError, match="trim"):
        icp(pts, pts, trim=0.95)
