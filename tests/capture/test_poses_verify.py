"""Verification of a reconstruction and its verdict (issue 24), on exact poses.

A correct orbit (the tabletop's camera path, its true surface points, what each camera sees)
passes every check. Folded on purpose it is caught:

- a mirror fold (a block of cameras turned 180° about a horizontal axis through the scene centre,
  which puts them under the floor, still looking at the scene): the jump checks name the frames at
  the block's two boundaries, the plane check the cameras under the floor, the loop check the pairs
  across the fold; cheirality cannot see it (a rotation about the scene centre keeps every camera
  looking at the scene), which is why the plane check exists;
- cameras turned around in place (looking away from the scene): cheirality flags exactly them.

`nerftwin poses --skip-sfm` on a COLMAP model of the folded orbit exits 1 naming the failed checks
and writes nothing, unless --accept-suspect (verdict suspect); the report draws the flagged frames.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from robust_helpers import CliResult, run_cli
from scipy.spatial.transform import Rotation

from nerftwin.cameras import Cameras
from nerftwin.capture.precision import SplitHalf
from nerftwin.capture.verify import (
    Check,
    TwoViewPairs,
    VerifyConfig,
    cheirality_check,
    corner_distortion,
    epipolar_errors,
    fit_plane,
    lens_check,
    loop_closure_check,
    model_relative_poses,
    path_position_check,
    path_rotation_check,
    plane_side_check,
    registration_check,
    verdict_of,
    verify_reconstruction,
)
from nerftwin.errors import InputError, PoseVerificationError
from nerftwin.io.images import write_image
from nerftwin.synthetic import build_scene, camera_path
from nerftwin.synthetic.scenes import CAMERA_PATHS

N, SIZE = 40, 128
BLOCK = np.arange(12, 20)
"""The cameras folded on purpose: frames 12..19 of 40."""
BOUNDARY = [11, 12, 19, 20]
"""The frames on either side of the fold's two edges."""
CENTRE = np.array(CAMERA_PATHS["tabletop"].center)
WINDOW = 10


@dataclass
class Orbit:
    c2w: np.ndarray
    names: list[str]
    points: np.ndarray
    observations: np.ndarray
    pairs: TwoViewPairs
    focal: float


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two rotations, via scipy's quaternion of aᵀb (not the code under test)."""
    return float(np.degrees(Rotation.from_matrix(a.T @ b).magnitude()))


def _half_turn(axis: np.ndarray, through: np.ndarray) -> np.ndarray:
    """(4, 4) rotation by 180° about the line through ``through`` along ``axis``."""
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    m = np.eye(4)
    m[:3, :3] = 2.0 * np.outer(a, a) - np.eye(3)
    m[:3, 3] = through - m[:3, :3] @ through
    return m


def mirror_fold(c2w: np.ndarray, block: np.ndarray = BLOCK) -> np.ndarray:
    """The block turned 180° about the world x axis through the scene centre: under the floor, looking up at it."""
    out = c2w.copy()
    out[block] = _half_turn(np.array([1.0, 0.0, 0.0]), CENTRE) @ c2w[block]
    return out


def turned_around(c2w: np.ndarray, block: np.ndarray = BLOCK) -> np.ndarray:
    """The block turned 180° about each camera's own x axis: same place, looking away from the scene."""
    out = c2w.copy()
    out[block] = c2w[block] @ np.diag([1.0, -1.0, -1.0, 1.0])
    return out


@pytest.fixture(scope="module")
def orbit() -> Orbit:
    cameras = camera_path("tabletop", N, SIZE)
    samples = build_scene("tabletop", texture=True).sample_surfaces(2000.0, np.random.default_rng(0))
    points, normals = samples["xyz"], samples["normal"]
    seen = np.zeros((N, len(points)), dtype=bool)
    normalised = np.zeros((N, len(points), 2))
    for i in range(N):
        w2c = np.linalg.inv(cameras.c2w[i] @ np.diag([1.0, -1.0, -1.0, 1.0]))  # OpenCV: x right, y down, z forward
        cam = points @ w2c[:3, :3].T + w2c[:3, 3]
        xy = cam[:, :2] / np.maximum(cam[:, 2:3], 1e-9)
        pixels = xy * cameras.fx[i] + SIZE / 2.0
        inside = (cam[:, 2] > 0) & (pixels >= 0).all(axis=1) & (pixels < SIZE).all(axis=1)
        facing = np.einsum("ij,ij->i", normals, cameras.c2w[i, :3, 3] - points) > 0
        seen[i], normalised[i] = inside & facing, xy
    first, second = np.array([(i, j) for i in range(N) for j in range(i + WINDOW + 1, N)]).T
    both = [seen[i] & seen[j] for i, j in zip(first, second)]
    matches = [np.concatenate([normalised[i][m], normalised[j][m]], axis=1) for i, j, m in zip(first, second, both)]
    # the two-view rotation of a correct pair is the true one: R_j_from_i = R_w2c_j · R_w2c_iᵀ (OpenCV)
    w2c_rot = np.array([np.linalg.inv(c @ np.diag([1.0, -1.0, -1.0, 1.0]))[:3, :3] for c in cameras.c2w])
    rotation = np.einsum("mij,mkj->mik", w2c_rot[second], w2c_rot[first])
    pairs = TwoViewPairs(first, second, rotation, matches, np.full(len(first), float(cameras.fx[0])))
    return Orbit(
        cameras.c2w.copy(),
        [f"images/frame_{i:05d}.png" for i in range(N)],
        points,
        np.argwhere(seen),
        pairs,
        float(cameras.fx[0]),
    )


def verify(orbit: Orbit, c2w: np.ndarray, **changes) -> dict[str, Check]:  # noqa: ANN003
    args = {
        "is_video": True,
        "points": orbit.points,
        "observations": orbit.observations,
        "pairs": orbit.pairs,
        **changes,
    }
    result = verify_reconstruction(c2w, orbit.names, VerifyConfig(window=WINDOW), **args)
    return {c.name: c for c in result.checks}


def _lens(n: int, width: int, height: int, focal: float, k1: float = 0.0, model: str = "OPENCV") -> Cameras:
    """n cameras of one fitted SIMPLE_RADIAL lens (principal point at the centre; the poses do not matter)."""
    distortion = np.zeros((n, 6))
    distortion[:, 0] = k1
    return Cameras(np.tile(np.eye(4), (n, 1, 1)), focal, focal, width / 2, height / 2, width, height, distortion, model)


# ------------------------------------------------------------------------------ the correct orbit
def test_the_correct_orbit_passes_every_check(orbit):
    result = verify_reconstruction(
        orbit.c2w,
        orbit.names,
        VerifyConfig(window=WINDOW),
        is_video=True,
        points=orbit.points,
        observations=orbit.observations,
        pairs=orbit.pairs,
        n_images=N,
        lens=_lens(N, SIZE, SIZE, orbit.focal),
        precision=SplitHalf(0.2, 0.004, np.array([[0.2, 0.004]]), len(orbit.points), 0.1),
    )
    assert result.verdict == "ok" and result.reasons == [] and result.flagged == []
    assert [c.name for c in result.checks] == [
        "path_rotation",
        "path_position",
        "cheirality",
        "plane_side",
        "registration",
        "loop_closure",
        "lens",
        "precision",
    ]
    assert all(c.passed and not c.skipped for c in result.checks), [c.line() for c in result.checks]
    checks = {c.name: c for c in result.checks}
    steps = [_angle_deg(orbit.c2w[i, :3, :3], orbit.c2w[i + 1, :3, :3]) for i in range(N - 1)]
    assert checks["path_rotation"].value == pytest.approx(max(steps), abs=1e-6)
    # ~9° a step: the 30° ceiling caps 4 × the median
    assert checks["path_rotation"].limit == pytest.approx(min(4.0 * np.median(steps), 30.0), rel=0.05)
    assert checks["cheirality"].value == 1.0 and checks["plane_side"].value == 0.0
    assert checks["registration"].value == 1.0
    assert checks["loop_closure"].details["n_pairs"] == sum(j - i > WINDOW for i in range(N) for j in range(i + 1, N))
    record = json.loads(json.dumps(result.to_json()))
    assert record["verdict"] == "ok" and len(record["checks"]) == 8
    assert checks["lens"].value == 0.0
    assert set(record["checks"][0]) >= {"name", "passed", "skipped", "value", "limit", "flagged", "message"}


# ------------------------------------------------------------------------------------ the folds
def test_mirror_fold_jumps_name_exactly_the_boundary_frames(orbit):
    checks = verify(orbit, mirror_fold(orbit.c2w))
    rotation = checks["path_rotation"]
    assert not rotation.passed and rotation.flagged == [orbit.names[k] for k in BOUNDARY]
    assert rotation.value > 150.0  # a fold shows as a half turn between neighbours
    for a, b in ((11, 12), (19, 20)):
        assert f"frame_{a:05d}.png → frame_{b:05d}.png" in rotation.message
    assert set(checks["path_position"].flagged) <= {orbit.names[k] for k in BOUNDARY}


def test_mirror_fold_puts_the_block_on_the_wrong_side_of_the_floor(orbit):
    folded = mirror_fold(orbit.c2w)
    under_floor = [orbit.names[k] for k in range(N) if folded[k, 2, 3] < 0.0]  # the floor is z = 0
    assert len(under_floor) == len(BLOCK)
    plane = verify(orbit, folded)["plane_side"]
    assert not plane.passed and plane.flagged == under_floor and plane.value == len(BLOCK)
    assert plane.details["plane_share"] > 0.4 and abs(plane.details["normal"][2]) > 0.99  # the floor dominates


def test_mirror_fold_keeps_cheirality(orbit):
    """A half turn about the scene centre keeps each camera looking at the scene: its points stay in front."""
    assert verify(orbit, mirror_fold(orbit.c2w))["cheirality"].passed


def test_turned_around_cameras_fail_cheirality(orbit):
    checks = verify(orbit, turned_around(orbit.c2w))
    cheirality = checks["cheirality"]
    assert not cheirality.passed and cheirality.flagged == [orbit.names[k] for k in BLOCK] and cheirality.value == 0.0
    assert checks["path_rotation"].flagged == [orbit.names[k] for k in BOUNDARY]
    assert checks["plane_side"].passed and checks["path_position"].passed  # the centres did not move


def test_loop_pairs_across_the_fold_disagree(orbit):
    loop = verify(orbit, mirror_fold(orbit.c2w))["loop_closure"]
    inside = set(BLOCK.tolist())
    across = [(i, j) for i, j in zip(orbit.pairs.first, orbit.pairs.second) if (i in inside) != (j in inside)]
    assert loop.value == len(across) and not loop.passed
    assert set(loop.flagged) == {orbit.names[k] for pair in across for k in pair}
    assert loop.limit == np.floor(0.1 * len(orbit.pairs))


def test_a_wrong_two_view_rotation_the_model_explains_is_no_disagreement(orbit):
    """Few, nearly coplanar matches decompose into an ambiguous rotation (seen on the demo's capture: 38 of 97
    pairs 10–115° off a correct model whose tracks hold those very matches); the matches decide."""
    turned = Rotation.from_euler("x", 90, degrees=True).as_matrix() @ np.asarray(orbit.pairs.rotation)
    pairs = TwoViewPairs(orbit.pairs.first, orbit.pairs.second, turned, orbit.pairs.matches, orbit.pairs.focal)
    loop = loop_closure_check(orbit.c2w, orbit.names, pairs, VerifyConfig(window=WINDOW))
    assert loop.passed and loop.value == 0 and loop.details["n_rotation_over_limit"] == len(pairs)


def test_verdicts(orbit):
    folded = verify_reconstruction(
        mirror_fold(orbit.c2w),
        orbit.names,
        VerifyConfig(window=WINDOW),
        is_video=True,
        points=orbit.points,
        observations=orbit.observations,
        pairs=orbit.pairs,
    )
    assert folded.verdict == "failed"
    assert [r.split(":")[0] for r in folded.reasons] == ["path_rotation", "path_position", "plane_side", "loop_closure"]
    # the true orbit with pairs that contradict it (the folded orbit's rotations, matches moved off the epipolar
    # lines): every geometric check passes, the loop check does not
    rotation, _ = model_relative_poses(mirror_fold(orbit.c2w), orbit.pairs.first, orbit.pairs.second)
    far = [np.asarray(m) + np.array([0.0, 0.0, 0.0, 0.3]) for m in orbit.pairs.matches]
    pairs = TwoViewPairs(orbit.pairs.first, orbit.pairs.second, rotation, far, orbit.pairs.focal)
    suspect = verify_reconstruction(
        orbit.c2w,
        orbit.names,
        VerifyConfig(window=WINDOW),
        is_video=True,
        points=orbit.points,
        observations=orbit.observations,
        pairs=pairs,
    )
    assert suspect.verdict == "suspect" and [c.name for c in suspect.failed_checks] == ["loop_closure"]
    refusal = r"did not verify \(verdict failed\): path_rotation \(frame_00011.png"
    with pytest.raises(PoseVerificationError, match=refusal) as caught:
        folded.require()
    assert len(caught.value.lines) == 4 and caught.value.lines[0].startswith("path_rotation: 2 jump(s)")
    assert folded.require(accept_suspect=True).verdict == "suspect" and folded.accepted
    assert folded.to_json()["accepted"] is True
    assert verdict_of([]) == ("ok", [])


def test_a_fragment_of_the_capture_is_suspect(orbit):
    # the true orbit, consistent in every other way, as the model of 3.5 times as many frames (2 / 7 < 0.4)
    checks = verify(orbit, orbit.c2w, n_images=int(3.5 * N))
    verdict, reasons = verdict_of(list(checks.values()))
    assert verdict == "suspect" and [r.split(":")[0] for r in reasons] == ["registration"]
    check = checks["registration"]
    assert check.value == pytest.approx(N / (3.5 * N)) and check.limit == 0.4
    assert f"{N} of {int(3.5 * N)} frames registered (29 %, under 40 %)" in check.message


def test_a_lens_traded_against_the_focal_length_is_suspect(orbit):
    # the true orbit with the lens the wrong walk-through model fitted (focal length ×1.85, k1 0.59)
    checks = verify(orbit, orbit.c2w, lens=_lens(N, SIZE, SIZE, 1.85 * orbit.focal, 0.588))
    verdict, reasons = verdict_of(list(checks.values()))
    assert verdict == "suspect" and [r.split(":")[0] for r in reasons] == ["lens"]
    assert checks["lens"].flagged == orbit.names


def test_registration_by_hand():
    assert registration_check(4, 10).passed and registration_check(4, 10).value == 0.4  # the bound itself passes
    assert not registration_check(3, 10).passed
    assert registration_check(3, 10, VerifyConfig(min_registered_share=0.3)).passed
    skipped = registration_check(5, None)
    assert skipped.skipped and skipped.passed and "no count of the frames" in skipped.message
    for bad in ((11, 10), (-1, 10), (0, 0)):
        with pytest.raises(InputError, match="not a count"):
            registration_check(*bad)
    with pytest.raises(InputError, match="min_registered_share"):
        VerifyConfig(min_registered_share=1.5).validate()


def test_lens_by_hand():
    names = ["a", "b"]
    # fern as SfM fits it: 504 × 378, f 420 px, k1 0.0251; the corner's normalised radius² is 0.6² + 0.45² = 0.5625
    fern = lens_check(_lens(2, 504, 378, 420.0, 0.0251), names)
    assert fern.passed and fern.value == pytest.approx(0.5625 * 0.0251) and fern.limit == 0.05
    # the wrong walk-through model: 256², f 309 px, k1 0.588 → 2 · (128 / 309)² · 0.588 = 20 % outwards
    wrong = lens_check(_lens(2, 256, 256, 309.0, 0.588), names)
    assert not wrong.passed and wrong.flagged == names and wrong.value == pytest.approx(2 * (128 / 309) ** 2 * 0.588)
    assert "+20.2 % of their radius (f = 309 px)" in wrong.message and "--focal-px" in wrong.message
    # barrel is allowed further (wide lenses): −25 % passes, −35 % does not
    assert lens_check(_lens(2, 200, 200, 100.0, -0.125), names).passed  # 2 · 1² · −0.125 = −25 %
    barrel = lens_check(_lens(2, 200, 200, 100.0, -0.175), names)
    assert not barrel.passed and barrel.value == pytest.approx(-0.35) and barrel.limit == -0.3
    # only the camera past the bound is flagged; k2 counts with r⁴
    mixed = _lens(2, 200, 200, 100.0)
    mixed.distortion[1, 1] = 0.02  # k2: 2² · 0.02 = 8 %
    assert corner_distortion(mixed) == pytest.approx([0.0, 0.08])
    assert lens_check(mixed, names).flagged == ["b"]
    assert lens_check(_lens(2, 200, 200, 100.0, 0.5, model="OPENCV_FISHEYE"), names).skipped
    assert lens_check(_lens(2, 200, 200, 100.0, model="PINHOLE"), names).value == 0.0
    with pytest.raises(InputError, match="max_pincushion"):
        VerifyConfig(max_pincushion=-0.1).validate()


# ----------------------------------------------------------------------------- values by hand
def _turning(angles_deg: list[float]) -> np.ndarray:
    """Cameras at the origin whose yaw about z is the cumulative sum of ``angles_deg`` (first at 0)."""
    yaw = np.radians(np.concatenate([[0.0], np.cumsum(angles_deg)]))
    c2w = np.tile(np.eye(4), (len(yaw), 1, 1))
    c2w[:, :3, :3] = Rotation.from_euler("z", yaw[:, None]).as_matrix()
    c2w[:, :3, 3] = np.stack([np.arange(len(yaw)), np.zeros(len(yaw)), np.zeros(len(yaw))], axis=1)  # 1 apart along x
    return c2w


def test_path_checks_by_hand():
    names = [f"f{i}" for i in range(6)]
    # steps 10, 10, 180, 10, 10 degrees: median 10, bound clip(4 × 10, 5, 30) = 30; only the half turn is over
    check = path_rotation_check(_turning([10, 10, 180, 10, 10]), names)
    assert check.flagged == ["f2", "f3"] and check.value == pytest.approx(180.0) and check.limit == pytest.approx(30.0)
    assert path_rotation_check(_turning([10, 10, 25, 10, 10]), names).passed  # 25° < 30°
    # a gap of 3 frames (positions 0 1 2 5 6 7): 30° over 3 frames is a normal 10° a frame
    gapped = path_rotation_check(_turning([10, 10, 30, 10, 10]), names, positions=np.array([0, 1, 2, 5, 6, 7]))
    assert gapped.passed and gapped.details["median_step_deg"] == pytest.approx(10.0)
    # the same cameras listed backwards: flagged in list order, or in filming order when their places are given
    backwards = _turning([10, 10, 180, 10, 10])[::-1]
    assert path_rotation_check(backwards, names[::-1]).flagged == ["f3", "f2"]
    assert path_rotation_check(backwards, names[::-1], positions=np.arange(6)[::-1]).flagged == ["f2", "f3"]
    # centre steps 1, 1, 9, 1, 1: bound 5 × median 1 = 5
    c2w = np.tile(np.eye(4), (6, 1, 1))
    c2w[:, 0, 3] = [0, 1, 2, 11, 12, 13]
    step = path_position_check(c2w, names)
    assert step.flagged == ["f2", "f3"] and step.value == pytest.approx(9.0) and step.limit == pytest.approx(5.0)


def test_cheirality_by_hand():
    # camera 0 at the origin looking down −z; camera 1 at z = −2 looking down −z as well
    c2w = np.tile(np.eye(4), (2, 1, 1))
    c2w[1, 2, 3] = -2.0
    points = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -3.0], [0.5, 0.0, -4.0]])
    # camera 1 sees point 0 (1 behind it) and points 1, 2 (in front): 2 of 3 in front; camera 0 all in front
    check = cheirality_check(c2w, ["a", "b"], points, np.array([[0, 0], [0, 1], [1, 0], [1, 1], [1, 2]]))
    assert check.passed and check.value == pytest.approx(2 / 3)
    behind = cheirality_check(c2w, ["a", "b"], points, np.array([[0, 0], [1, 0], [1, 1], [1, 0]]))
    assert not behind.passed and behind.flagged == ["b"] and behind.value == pytest.approx(1 / 3)


def test_plane_fit_and_side_by_hand():
    rng = np.random.default_rng(1)
    floor = np.concatenate([rng.uniform(-1, 1, (400, 2)), rng.normal(0, 1e-4, (400, 1))], axis=1)
    clutter = rng.uniform([-0.3, -0.3, 0.05], [0.3, 0.3, 0.5], (100, 3))
    plane = fit_plane(np.concatenate([floor, clutter]), tolerance=0.01)
    assert abs(plane.normal[2]) == pytest.approx(1.0, abs=1e-3)
    assert plane.inliers[:400].all() and not plane.inliers[400:].any()
    c2w = np.tile(np.eye(4), (5, 1, 1))
    c2w[:, :3, 3] = [[0, 0, 1], [1, 0, 1], [0, 1, 2], [1, 1, 1.5], [0.5, 0.5, -1]]
    check = plane_side_check(c2w, list("abcde"), np.concatenate([floor, clutter]))
    assert not check.passed and check.flagged == ["e"] and check.value == 1.0
    assert plane_side_check(c2w[:4], list("abcd"), np.concatenate([floor, clutter])).passed
    skipped = plane_side_check(c2w, list("abcde"), rng.uniform(-1, 1, (500, 3)))  # a cube of points: no plane
    assert skipped.passed and skipped.skipped and "no dominant plane" in skipped.message


def test_epipolar_error_by_hand():
    # pure sideways translation t = (1, 0, 0), R = I: the epipolar lines are the rows y2 = y1; the
    # Sampson distance of a match off by d in y is |d| / √2 (E x1 = (0, −1, y1), Eᵀ x2 = (0, 1, −y2))
    matches = np.array([[0.1, 0.2, -0.3, 0.2], [0.0, 0.0, 0.5, 0.3]])
    errors = epipolar_errors(np.eye(3), np.array([1.0, 0.0, 0.0]), matches)
    np.testing.assert_allclose(errors, [0.0, 0.3 / np.sqrt(2.0)], atol=1e-12)
    # no baseline: the rotation alone maps x1 to x2 (a quarter turn about the optical axis: (x, y) → (−y, x))
    quarter = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    rotated = epipolar_errors(quarter, np.zeros(3), np.array([[0.2, 0.1, -0.1, 0.2]]))
    np.testing.assert_allclose(rotated, [0.0], atol=1e-12)


def test_model_relative_poses_by_hand():
    # camera 0 at the origin (OpenGL axes = world), camera 1 one unit along world x: cam1_from_cam0 in OpenCV
    # axes has no rotation and t = −(1, 0, 0) (camera 0's centre seen from camera 1)
    c2w = np.tile(np.eye(4), (2, 1, 1))
    c2w[1, 0, 3] = 1.0
    rotation, translation = model_relative_poses(c2w, np.array([0]), np.array([1]))
    np.testing.assert_allclose(rotation[0], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(translation[0], [-1.0, 0.0, 0.0], atol=1e-12)


def test_colmap_model_observations_by_hand(tmp_path):
    from test_poses_colmap_io import write_text_model

    from nerftwin.io.colmap import read_colmap_model

    # points3D.txt: point 1 seen by image 1 (b.png) and image 2 (a.png), point 2 by both as well;
    # names sort as [a.png, b.png], so image 2 is index 0 and image 1 index 1
    model = read_colmap_model(write_text_model(tmp_path / "m"))
    assert sorted(map(tuple, model.observations.tolist())) == [(0, 0), (0, 1), (1, 0), (1, 1)]


# ------------------------------------------------------------------------- skipped and errors
def test_checks_without_data_are_skipped_and_say_why(orbit):
    result = verify_reconstruction(orbit.c2w, orbit.names, VerifyConfig(bounded=False))
    assert result.verdict == "ok"
    messages = {c.name: c.message for c in result.checks}
    assert all(c.skipped and c.passed and c.value is None for c in result.checks)
    assert messages == {
        "path_rotation": "skipped: not a video: no filming order",
        "path_position": "skipped: not a video: no filming order",
        "cheirality": "skipped: no sparse points",
        "plane_side": "skipped: not a bounded scene (preset room or endoscope)",
        "registration": "skipped: no count of the frames given (known poses, or a model without its frame list)",
        "loop_closure": "skipped: no two-view geometries (no COLMAP database)",
        "lens": "skipped: the cameras were given, not fitted",
        "precision": "skipped: no split-half adjustment (known poses, or too few sparse points)",
    }
    empty = TwoViewPairs(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3, 3)), [], np.zeros(0))
    assert "beyond the sequence window of 10" in loop_closure_check(orbit.c2w, orbit.names, empty).message
    assert path_rotation_check(orbit.c2w[:2], orbit.names[:2]).skipped


def test_bad_inputs_raise():
    c2w = np.tile(np.eye(4), (3, 1, 1))
    with pytest.raises(InputError, match="2 frame names for 3 poses"):
        path_rotation_check(c2w, ["a", "b"])
    with pytest.raises(InputError, match="share one position"):
        path_rotation_check(c2w, ["a", "b", "c"], positions=np.array([0, 1, 1]))
    with pytest.raises(InputError, match="out of range"):
        cheirality_check(c2w, ["a", "b", "c"], np.zeros((2, 3)), np.array([[3, 0]]))
    with pytest.raises(InputError, match="must have shape"):
        path_rotation_check(np.zeros((3, 3)), ["a", "b", "c"])
    with pytest.raises(InputError, match="loop_max_share must be between 0 and 1"):
        verify_reconstruction(c2w, ["a", "b", "c"], VerifyConfig(loop_max_share=2.0))
    with pytest.raises(InputError, match="window must be at least 1"):
        VerifyConfig(window=0).validate()


# ------------------------------------------------------------------- `nerftwin poses` and the report
def _write_colmap_text_model(folder: Path, orbit: Orbit, c2w: np.ndarray) -> Path:
    """A COLMAP text model of these cameras (OpenCV world-to-camera) seeing the orbit's points."""
    folder.mkdir(parents=True)
    (folder / "cameras.txt").write_text(f"1 PINHOLE {SIZE} {SIZE} {orbit.focal} {orbit.focal} {SIZE / 2} {SIZE / 2}\n")
    per_image: dict[int, list[int]] = {i: [] for i in range(N)}
    for i, p in orbit.observations:
        per_image[int(i)].append(int(p))
    tracks: dict[int, list[str]] = {}
    lines = []
    for i in range(N):
        w2c = np.linalg.inv(c2w[i] @ np.diag([1.0, -1.0, -1.0, 1.0]))
        x, y, z, w = Rotation.from_matrix(w2c[:3, :3]).as_quat()
        lines.append(f"{i + 1} {w} {x} {y} {z} {w2c[0, 3]} {w2c[1, 3]} {w2c[2, 3]} 1 frame_{i:05d}.png")
        lines.append(" ".join(f"{SIZE / 2} {SIZE / 2} {p + 1}" for p in per_image[i]))
        for k, p in enumerate(per_image[i]):
            tracks.setdefault(p, []).append(f"{i + 1} {k}")
    (folder / "images.txt").write_text("\n".join(lines) + "\n")
    (folder / "points3D.txt").write_text(
        "".join(
            f"{p + 1} {x} {y} {z} 128 128 128 0.5 {' '.join(tracks[p])}\n"
            for p, (x, y, z) in enumerate(orbit.points)
            if p in tracks
        )
    )
    return folder


def _video_data(root: Path) -> Path:
    data = root / "data"
    frames = []
    for i in range(N):
        write_image(data / "images" / f"frame_{i:05d}.png", np.full((8, 8, 3), 0.5))
        frames.append(
            {
                "file": f"images/frame_{i:05d}.png",
                "source": "video.mp4",
                "video_frame": i,
                "time_s": i / 12,
                "sharpness": 100.0,
                "misalignment": 0.0,
                "exposure": 0.5,
                "kept": True,
                "reason": None,
            }
        )
    (data / "frames.json").write_text(json.dumps({"source": "video.mp4", "kind": "video", "frames": frames}))
    return data


def cli(*args: object) -> CliResult:
    return run_cli(*args, columns=200)


def test_poses_refuses_a_folded_model_unless_accepted(orbit, tmp_path):
    data = _video_data(tmp_path)
    model = _write_colmap_text_model(tmp_path / "folded", orbit, mirror_fold(orbit.c2w))
    refused = cli("poses", data, "--skip-sfm", "--colmap-model", model)
    assert refused.returncode == 1, refused.stderr
    lines = refused.stderr.strip().splitlines()
    assert [line.split(":")[1].strip() for line in lines[:-1]] == ["path_rotation", "path_position", "plane_side"]
    assert "frame_00011.png → frame_00012.png" in lines[0]
    assert lines[-1].startswith("error: the reconstruction did not verify (verdict failed)")
    assert "--accept-suspect" in lines[-1]
    assert not any((data / name).exists() for name in ("transforms.json", "sparse", "sparse_pc.ply"))  # nothing written

    accepted = cli("poses", data, "--skip-sfm", "--colmap-model", model, "--accept-suspect")
    assert accepted.returncode == 0, accepted.stderr
    assert "check path_rotation: 2 jump(s)" in accepted.stderr and "suspect" in accepted.stdout
    poses = json.loads((data / "transforms.json").read_text())["nerftwin_poses"]
    assert poses["verdict"] == "suspect" and poses["accepted"] is True and len(poses["reasons"]) == 3
    checks = {c["name"]: c for c in poses["checks"]}
    assert checks["path_rotation"]["flagged"] == [orbit.names[k] for k in BOUNDARY]
    assert checks["plane_side"]["flagged"] == [orbit.names[k] for k in BLOCK]
    assert checks["loop_closure"]["skipped"]  # a model without its database: no matches to check

    from nerftwin.report.page import build_page

    cameras = next(s for s in build_page(data).sections if s.key == "cameras")
    assert "Pose verdict: <b>suspect</b>" in cameras.body and "--accept-suspect" in cameras.body
    assert "Flagged frames (10): frame_00011.png, frame_00012.png" in cameras.body and "FAILED" in cameras.body
    assert "flagged by the pose verification (red)" in cameras.body


def test_poses_accepts_the_correct_model(orbit, tmp_path):
    data = _video_data(tmp_path)
    model = _write_colmap_text_model(tmp_path / "truth", orbit, orbit.c2w)
    run = cli("poses", data, "--skip-sfm", "--colmap-model", model)
    assert run.returncode == 0, run.stderr
    assert "verdict" in run.stdout and "ok (7 of 7 checks passed, 1 without data)" in run.stdout
    poses = json.loads((data / "transforms.json").read_text())["nerftwin_poses"]
    assert poses["verdict"] == "ok" and poses["reasons"] == [] and poses["accepted"] is False
    assert [c["passed"] for c in poses["checks"]] == [True] * 8 and "verify" in poses["timings_s"]
    # the room preset leaves the plane out
    room = cli("poses", data, "--skip-sfm", "--colmap-model", model, "--preset", "room")
    assert room.returncode == 0, room.stderr
    poses = json.loads((data / "transforms.json").read_text())["nerftwin_poses"]
    assert next(c for c in poses["checks"] if c["name"] == "plane_side")["skipped"]
    assert cli("poses", data, "--skip-sfm", "--colmap-model", model, "--preset", "garden").returncode == 1
