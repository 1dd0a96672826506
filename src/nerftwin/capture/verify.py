"""Verification of a reconstruction before it is written as final, and its verdict.

Pure functions on camera-to-world poses (N, 4, 4, OpenGL axes, any similarity frame: every check
is invariant to one) and sparse points; each returns a :class:`Check`. A mirror fold of the
scene (issue 24) passes COLMAP's own figures (every frame registered, sub-pixel reprojection
error) and shows here instead:

- ``path_rotation`` / ``path_position`` (video frames, in filming order): the rotation angle and
  the centre step between consecutive frames stay within a multiple of the median step; a fold
  shows as ~180° jumps at the block's boundaries. The frames on either side of a jump are named.
- ``cheirality`` (any capture with sparse points): each camera sees most of the points it
  observes in front of it.
- ``plane_side`` (bounded scenes: tabletop, object): the cameras that see the dominant plane of
  the sparse points (the floor, the table) all lie on one side of it.
- ``registration`` (SfM): the model holds at least ``min_registered_share`` of the frames given; a
  smaller one is not the capture's model (a few look-alike views, or a fragment), whatever its
  own consistency: seen on small, barely textured captures, 13 of 69 frames registered 13° off.
- ``loop_closure`` (SfM with its database): image pairs matched beyond the sequence window
  (loop detection, exhaustive matching) have a two-view relative rotation that agrees with the
  reconstructed cameras', or inlier matches the model's relative pose explains (a rotation
  decomposed from few, nearly coplanar matches is ambiguous).

- ``precision`` (SfM): two random halves of the sparse points, each bundle-adjusted alone, put the
  cameras close to each other (:mod:`nerftwin.capture.precision`): a model that fits its matches to a
  fraction of a pixel can still leave its cameras loose by a degree.

A mirror fold turns cameras about the scene, so they still face it: cheirality cannot see one
(it catches cameras turned away from their points); the path and plane checks do.

The verdict is ``ok`` (every check passed or had no data), ``failed`` (a geometric check failed),
``suspect`` (only ``registration``, ``loop_closure``, ``lens`` or ``precision`` failed, or a failed model
accepted with ``--accept-suspect``) or ``repaired`` (the first model did not verify, a repair attempt's did:
:mod:`nerftwin.capture.repair`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.capture.pose_math import _as_poses, rotation_angle_deg
from nerftwin.errors import InputError, PoseVerificationError
from nerftwin.scene.rays import distort

VERDICTS = ("ok", "repaired", "suspect", "failed")
CHECK_NAMES = (
    "path_rotation",
    "path_position",
    "cheirality",
    "plane_side",
    "registration",
    "loop_closure",
    "lens",
    "precision",
    "global_fallback",
)
"""Every check a verification may hold; ``global_fallback`` is the repair's (:mod:`nerftwin.capture.repair`)."""
GEOMETRIC_CHECKS = ("path_rotation", "path_position", "cheirality", "plane_side")
"""Checks whose failure means the model contradicts itself (verdict ``failed``); the others make it ``suspect``."""
BOUNDED_PRESETS = ("tabletop", "object")
"""Presets whose cameras look at a bounded scene below or around them (the plane check applies)."""
_OPENCV = np.diag([1.0, -1.0, -1.0])
"""OpenGL ↔ OpenCV camera axes (its own inverse)."""
_SHOWN = 4
"""Most items named in a check's one-line message."""


@dataclass
class VerifyConfig:
    """Thresholds of the verification of a reconstruction."""

    bounded: bool = True
    """The cameras look at a bounded scene (tabletop, object): check the side of the dominant plane."""
    rotation_factor: float = 4.0
    """A step between consecutive frames may rotate up to this many times the median step ..."""
    rotation_floor_deg: float = 5.0
    """... but never less than this (a camera that hardly turns) ..."""
    rotation_ceiling_deg: float = 30.0
    """... and never more than this between neighbours (a fold is ~180°); across a gap of unregistered
    frames the ceiling grows to 1.5 × the median step × the gap."""
    position_factor: float = 5.0
    """A step between consecutive frames may move the camera up to this many times the median step."""
    min_front_share: float = 0.5
    """A camera with a smaller share of its observed points in front of it is flagged."""
    plane_tolerance: float = 0.01
    """Plane inlier distance, as a share of the sparse points' extent (2nd–98th percentile box diagonal)."""
    plane_min_share: float = 0.2
    """The plane is dominant when it holds at least this share of the sparse points ..."""
    plane_min_span: float = 0.5
    """... and spans at least this share of the points' extent along both of its axes (not one face of one part)."""
    min_registered_share: float = 0.4
    """A model registering a smaller share of the frames given is ``suspect`` (check ``registration``)."""
    window: int = 10
    """Sequence window: pairs of frames further apart than this in filming order are non-sequential."""
    loop_max_deg: float = 10.0
    """A non-sequential pair disagrees when its two-view rotation differs from the model's by more than this ..."""
    loop_max_px: float = 4.0
    """... and the model's relative pose leaves its inlier matches off their epipolar lines by more than this
    (median Sampson distance, pixels; COLMAP's own verification allows 4)."""
    loop_max_share: float = 0.1
    """``loop_closure`` fails when more than this share of the non-sequential pairs disagree (and at least 2)."""
    max_pincushion: float = 0.05
    """``lens``: the fitted distortion may push the farthest image corner outwards by at most this share of its
    distance from the principal point ..."""
    max_barrel: float = 0.3
    """... and pull it inwards by at most this share (wide lenses bend inwards; sceaux's fits 5.9 %)."""
    precision_max_deg: float = 1.5
    """``precision``: two halves of the sparse points, each bundle-adjusted alone, may put the cameras at most this
    far apart (median rotation, degrees; about twice the model's own error: :mod:`nerftwin.capture.precision`;
    1° also flagged 128-pixel models 0.23° from the truth in one run of three) ..."""
    precision_max_centre: float = 0.03
    """... and their centres at most this share of the cameras' radius apart."""
    seed: int = 0
    """Seed of the plane fit's RANSAC."""

    def validate(self) -> None:
        """Raise InputError for out-of-range thresholds."""
        positive = (
            "rotation_factor",
            "rotation_floor_deg",
            "rotation_ceiling_deg",
            "position_factor",
            "plane_tolerance",
            "loop_max_deg",
            "loop_max_px",
            "precision_max_deg",
            "precision_max_centre",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise InputError(f"verification threshold {name} must be positive, got {getattr(self, name)}")
        names = (
            "min_front_share",
            "plane_min_share",
            "plane_min_span",
            "loop_max_share",
            "min_registered_share",
            "max_pincushion",
            "max_barrel",
        )
        for name in names:
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(f"verification threshold {name} must be between 0 and 1, got {getattr(self, name)}")
        if self.window < 1:
            raise InputError(f"the sequence window must be at least 1, got {self.window}")


@dataclass
class SplitHalf:
    """How far apart two halves of the sparse points put the cameras (medians over the splits of
    :mod:`nerftwin.capture.precision`).

    Attributes:
        rotation_deg: median over cameras of the rotation between the halves' cameras, in degrees.
        centre_rel: median over cameras of the distance between the halves' camera centres, as a share of the
            cameras' radius (the largest distance of a camera centre from their mean).
        splits: (S, 2) each split's rotation_deg and centre_rel.
        n_points: sparse points split.
        seconds: time taken.
    """

    rotation_deg: float
    centre_rel: float
    splits: np.ndarray
    n_points: int
    seconds: float


@dataclass
class Check:
    """The outcome of one verification check.

    Attributes:
        name: one of ``CHECK_NAMES``.
        passed: False when the check found a contradiction (True when skipped).
        value: the measured figure compared with ``limit`` (None when skipped).
        limit: the bound it must stay within.
        flagged: frames (file paths as in transforms.json) the check blames.
        message: one line for humans.
        skipped: the check had no data (the message says why).
        details: further figures (medians, counts).
        pairs: image pairs by outcome, by frame name (``loop_closure``: "agree", "disagree"; every pair,
            not only the first 50 of ``details``); not written to transforms.json.
    """

    name: str
    passed: bool
    value: float | None
    limit: float | None
    flagged: list[str]
    message: str
    skipped: bool = False
    details: dict[str, Any] = field(default_factory=dict)
    pairs: dict[str, list[tuple[str, str]]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The record written into ``transforms.json`` (``nerftwin_poses.checks``)."""
        return {
            "name": self.name,
            "passed": self.passed,
            "skipped": self.skipped,
            "value": _num(self.value),
            "limit": _num(self.limit),
            "flagged": list(self.flagged),
            "message": self.message,
            "details": self.details,
        }

    def line(self) -> str:
        """``name: message`` for one line of output."""
        return f"{self.name}: {self.message}"


def _num(value: float | None) -> float | None:
    return None if value is None or not np.isfinite(value) else round(float(value), 6)


def _skip(name: str, why: str) -> Check:
    return Check(name, True, None, None, [], f"skipped: {why}", skipped=True)


def _short(name: str) -> str:
    return Path(name).name


def _listed(items: list[str]) -> str:
    return ", ".join(items[:_SHOWN]) + (f" and {len(items) - _SHOWN} more" if len(items) > _SHOWN else "")


def _check_names(c2w: np.ndarray, names: list[str]) -> None:
    if len(names) != len(c2w):
        raise InputError(f"{len(names)} frame names for {len(c2w)} poses")


# --------------------------------------------------------------------------------- the camera path
def _path_order(n: int, positions: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the frames in filming order and the (n − 1,) gaps (in frames) between consecutive ones."""
    if positions is None:
        return np.arange(n), np.ones(max(n - 1, 0))
    positions = np.asarray(positions, dtype=np.int64)
    if positions.shape != (n,):
        raise InputError(f"positions must have shape ({n},), got {positions.shape}")
    order = np.argsort(positions, kind="stable")
    gaps = np.diff(positions[order]).astype(np.float64)
    if (gaps <= 0).any():
        raise InputError("two frames share one position in the filming order")
    return order, gaps


def _jumps(
    name: str,
    steps: np.ndarray,
    allowed: np.ndarray,
    order: np.ndarray,
    names: list[str],
    unit: str,
    what: str,
    details: dict[str, Any],
) -> Check:
    """A path check from per-step values and bounds (both (n − 1,), in filming order)."""
    bad = np.flatnonzero(steps > allowed)
    flagged = [names[order[k]] for k in sorted({int(k) for b in bad for k in (b, b + 1)})]  # in filming order
    worst = int(np.argmax(steps / allowed))
    value, limit = float(steps[worst]), float(allowed[worst])
    if not len(bad):
        return Check(
            name,
            True,
            value,
            limit,
            [],
            f"every {what} between consecutive frames within its bound "
            f"(largest {value:.3g}{unit} of {limit:.3g}{unit} allowed)",
            details=details,
        )
    shown = [f"{_short(names[order[b]])} → {_short(names[order[b + 1]])} {steps[b]:.3g}{unit}" for b in bad]
    return Check(
        name,
        False,
        value,
        limit,
        flagged,
        f"{len(bad)} jump(s) in {what} between consecutive frames: "
        f"{_listed(shown)} (allowed {limit:.3g}{unit} at the worst)",
        details=details,
    )


def path_rotation_check(
    c2w: np.ndarray, names: list[str], positions: np.ndarray | None = None, config: VerifyConfig | None = None
) -> Check:
    """Rotation between consecutive video frames within ``rotation_factor`` × the median step.

    Args:
        c2w: (N, 4, 4) camera-to-world poses.
        names: (N) frame names.
        positions: (N,) places of the frames in filming order (gaps mark unregistered frames);
            None when ``c2w`` is in filming order without gaps.

    Returns:
        ``path_rotation``: value the worst step in degrees, limit its bound; the frames on both
        sides of each jump are flagged.
    """
    config = config or VerifyConfig()
    c2w = _as_poses(c2w, "c2w")
    _check_names(c2w, names)
    if len(c2w) < 3:
        return _skip("path_rotation", f"{len(c2w)} frame(s): too few for a path")
    order, gaps = _path_order(len(c2w), positions)
    rot = c2w[order, :3, :3]
    steps = rotation_angle_deg(rot[:-1], rot[1:])
    median = float(np.median(steps / gaps))
    ceiling = np.maximum(config.rotation_ceiling_deg, 1.5 * median * gaps)
    allowed = np.clip(config.rotation_factor * median * gaps, config.rotation_floor_deg, ceiling)
    details = {"median_step_deg": round(median, 4)}
    return _jumps("path_rotation", steps, allowed, order, names, "°", "rotation", details)


def path_position_check(
    c2w: np.ndarray, names: list[str], positions: np.ndarray | None = None, config: VerifyConfig | None = None
) -> Check:
    """Centre step between consecutive video frames within ``position_factor`` × the median step.

    Args:
        c2w: (N, 4, 4) camera-to-world poses.
        names: (N) frame names.
        positions: (N,) places of the frames in filming order, or None (see :func:`path_rotation_check`).

    Returns:
        ``path_position``: value the worst step (world units), limit its bound.
    """
    config = config or VerifyConfig()
    c2w = _as_poses(c2w, "c2w")
    _check_names(c2w, names)
    if len(c2w) < 3:
        return _skip("path_position", f"{len(c2w)} frame(s): too few for a path")
    order, gaps = _path_order(len(c2w), positions)
    centres = c2w[order, :3, 3]
    steps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    median = float(np.median(steps / gaps))
    spread = float(np.linalg.norm(centres - np.median(centres, axis=0), axis=1).max())
    allowed = np.maximum(config.position_factor * median * gaps, 1e-3 * spread + 1e-12)
    return _jumps("path_position", steps, allowed, order, names, "", "position", {"median_step": round(median, 6)})


# ------------------------------------------------------------------------------------ cheirality
def point_depths(c2w: np.ndarray, points: np.ndarray, observations: np.ndarray) -> np.ndarray:
    """Depth of each observed point along its camera's viewing direction (−z, OpenGL).

    Args:
        c2w: (N, 4, 4) camera-to-world poses.
        points: (P, 3) sparse points.
        observations: (K, 2) int rows (camera index, point index).

    Returns:
        (K,) depths; positive in front of the camera.
    """
    cam, pt = observations[:, 0], observations[:, 1]
    forward = -c2w[cam, :3, 2]
    return np.einsum("kj,kj->k", points[pt] - c2w[cam, :3, 3], forward)


def _observations(observations: np.ndarray | None, n_cameras: int, n_points: int) -> np.ndarray | None:
    if observations is None:
        return None
    obs = np.asarray(observations, dtype=np.int64).reshape(-1, 2)
    if len(obs) and (obs.min() < 0 or obs[:, 0].max() >= n_cameras or obs[:, 1].max() >= n_points):
        raise InputError(f"observations index {n_cameras} cameras and {n_points} points; some rows are out of range")
    return obs


def cheirality_check(
    c2w: np.ndarray,
    names: list[str],
    points: np.ndarray | None,
    observations: np.ndarray | None,
    config: VerifyConfig | None = None,
) -> Check:
    """Every camera sees most of the points it observes in front of it.

    Args:
        c2w: (N, 4, 4) camera-to-world poses.
        names: (N) frame names.
        points: (P, 3) sparse points, or None (known poses: skipped).
        observations: (K, 2) rows (camera index, point index), or None (skipped).

    Returns:
        ``cheirality``: value the lowest share of observed points in front of a camera, limit
        ``min_front_share``; the cameras below it are flagged.
    """
    config = config or VerifyConfig()
    c2w = _as_poses(c2w, "c2w")
    _check_names(c2w, names)
    if points is None or len(points) == 0:
        return _skip("cheirality", "no sparse points")
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    obs = _observations(observations, len(c2w), len(points))
    if obs is None or len(obs) == 0:
        return _skip("cheirality", "no observations of the sparse points")
    front = point_depths(c2w, points, obs) > 0
    seen = np.bincount(obs[:, 0], minlength=len(c2w))
    share = np.bincount(obs[:, 0], weights=front, minlength=len(c2w)) / np.maximum(seen, 1)
    share[seen == 0] = np.nan
    bad = np.flatnonzero(share < config.min_front_share)
    value = float(np.nanmin(share))
    details = {
        "cameras_without_points": int((seen == 0).sum()),
        "median_front_share": round(float(np.nanmedian(share)), 4),
    }
    if not len(bad):
        return Check(
            "cheirality",
            True,
            value,
            config.min_front_share,
            [],
            f"every camera sees its points in front of it (lowest share {100 * value:.0f} %)",
            details=details,
        )
    shown = [f"{_short(names[k])} ({100 * share[k]:.0f} % in front)" for k in bad]
    return Check(
        "cheirality",
        False,
        value,
        config.min_front_share,
        [names[k] for k in bad],
        f"{len(bad)} camera(s) see most of their points behind them: {_listed(shown)}",
        details=details,
    )


# ------------------------------------------------------------------------------ the dominant plane
@dataclass
class Plane:
    """A plane ``normal · x = offset`` fitted to sparse points.

    Attributes:
        normal: (3,) unit normal.
        offset: its distance from the origin along ``normal``.
        inliers: (P,) bool, the points within ``tolerance`` of it.
        tolerance: the inlier distance used.
    """

    normal: np.ndarray
    offset: float
    inliers: np.ndarray
    tolerance: float

    def distance(self, x: np.ndarray) -> np.ndarray:
        """(M,) signed distances of (M, 3) points."""
        return np.asarray(x, dtype=np.float64) @ self.normal - self.offset


def fit_plane(
    points: np.ndarray, tolerance: float, iterations: int = 256, seed: int = 0, max_sample: int = 20_000
) -> Plane:
    """The plane holding the most points within ``tolerance`` (RANSAC on three points, refined by SVD on its inliers).

    Args:
        points: (P, 3) points, P ≥ 3.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) < 3:
        raise InputError(f"a plane needs at least 3 points, got {len(points)}")
    rng = np.random.default_rng(seed)
    sample = points if len(points) <= max_sample else points[rng.choice(len(points), max_sample, replace=False)]
    triples = sample[rng.integers(0, len(sample), size=(iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    length = np.linalg.norm(normals, axis=1)
    keep = length > 1e-12
    best_count, best = -1, (np.array([0.0, 0.0, 1.0]), 0.0)
    for n, p in zip(normals[keep] / length[keep, None], triples[keep, 0]):
        count = int((np.abs(sample @ n - n @ p) < tolerance).sum())
        if count > best_count:
            best_count, best = count, (n, float(n @ p))
    normal, offset = best
    for _ in range(2):  # least squares on the inliers, then the inliers again
        inliers = np.abs(points @ normal - offset) < tolerance
        if inliers.sum() < 3:
            break
        centre = points[inliers].mean(axis=0)
        normal = np.linalg.svd(points[inliers] - centre, full_matrices=False)[2][2]
        offset = float(normal @ centre)
    return Plane(normal, offset, np.abs(points @ normal - offset) < tolerance, tolerance)


def _robust_extent(points: np.ndarray) -> float:
    lo, hi = np.percentile(points, 2.0, axis=0), np.percentile(points, 98.0, axis=0)
    return float(np.linalg.norm(hi - lo))


def plane_side_check(
    c2w: np.ndarray,
    names: list[str],
    points: np.ndarray | None,
    observations: np.ndarray | None = None,
    config: VerifyConfig | None = None,
) -> Check:
    """The cameras that see the dominant plane of a bounded scene all lie on one side of it.

    An opaque floor or table is seen from one side only; a camera on the other side of it (the
    mirror image of a fold) is flagged. The side of the majority of the cameras that see it is
    taken as the right one; cameras within a small distance of the plane are not judged.

    Args:
        c2w: (N, 4, 4) camera-to-world poses.
        names: (N) frame names.
        points: (P, 3) sparse points, or None (skipped).
        observations: (K, 2) rows (camera index, point index), or None: then every camera counts
            as seeing the plane.

    Returns:
        ``plane_side``: value the number of cameras on the wrong side, limit 0. Skipped when the
        scene is not bounded, or no plane holds ``plane_min_share`` of the points across
        ``plane_min_span`` of their extent.
    """
    config = config or VerifyConfig()
    c2w = _as_poses(c2w, "c2w")
    _check_names(c2w, names)
    if not config.bounded:
        return _skip("plane_side", "not a bounded scene (preset room or endoscope)")
    if points is None or len(points) < 50:
        return _skip("plane_side", f"{0 if points is None else len(points)} sparse points: too few for a plane")
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    obs = _observations(observations, len(c2w), len(points))
    plane = fit_plane(points, config.plane_tolerance * _robust_extent(points), seed=config.seed)
    share = float(plane.inliers.mean())
    axes = np.linalg.svd(np.eye(3) - np.outer(plane.normal, plane.normal))[0][:, :2]
    span_all = np.ptp(np.percentile(points @ axes, [5.0, 95.0], axis=0), axis=0)
    span_in = np.ptp(np.percentile(points[plane.inliers] @ axes, [5.0, 95.0], axis=0), axis=0)
    span = float(np.min(span_in / np.maximum(span_all, 1e-12)))
    details: dict[str, Any] = {
        "plane_share": round(share, 4),
        "plane_span": round(span, 4),
        "normal": np.round(plane.normal, 6).tolist(),
    }
    if share < config.plane_min_share or span < config.plane_min_span:
        text = (
            f"skipped: no dominant plane (the largest holds {100 * share:.0f} % of the points across "
            f"{100 * span:.0f} % of their extent)"
        )
        return Check("plane_side", True, None, None, [], text, skipped=True, details=details)
    if obs is not None and len(obs):
        on_plane = plane.inliers[obs[:, 1]]
        seen = np.bincount(obs[:, 0], weights=on_plane, minlength=len(c2w))
        total = np.bincount(obs[:, 0], minlength=len(c2w))
        sees = (seen >= 5) & (seen >= 0.1 * total)
    else:
        sees = np.ones(len(c2w), dtype=bool)
    distance = plane.distance(c2w[:, :3, 3])
    margin = max(plane.tolerance, 0.05 * float(np.median(np.abs(distance[sees])))) if sees.any() else plane.tolerance
    above, below = sees & (distance > margin), sees & (distance < -margin)
    if above.sum() != below.sum():
        wrong = below if above.sum() > below.sum() else above
    else:  # a tie: the parts stand on the floor, so the right side is where the points off the plane are
        off = plane.distance(points[~plane.inliers])
        wrong = below if np.sum(np.sign(off)) >= 0 else above
    bad = np.flatnonzero(wrong)
    details.update(
        {"cameras_seeing_plane": int(sees.sum()), "cameras_above": int(above.sum()), "cameras_below": int(below.sum())}
    )
    where = f"the dominant plane (it holds {100 * share:.0f} % of the sparse points)"
    if not len(bad):
        return Check(
            "plane_side",
            True,
            0.0,
            0.0,
            [],
            f"the {int(sees.sum())} cameras that see {where} lie on one side of it",
            details=details,
        )
    return Check(
        "plane_side",
        False,
        float(len(bad)),
        0.0,
        [names[k] for k in bad],
        f"{len(bad)} of {int(sees.sum())} camera(s) lie on the wrong side of {where}: "
        f"{_listed([_short(names[k]) for k in bad])}",
        details=details,
    )


# ------------------------------------------------------------------------------------ loop pairs
@dataclass
class TwoViewPairs:
    """Image pairs with their own two-view geometry (owed nothing to the model's poses).

    Attributes:
        first, second: (M,) camera indices of each pair.
        rotation: (M, 3, 3) rotation ``cam_second_from_cam_first`` in OpenCV camera axes, decomposed
            from the pair's F / E / H (COLMAP's ``cam2_from_cam1``).
        matches: M arrays (K, 4) of the pair's inlier matches as normalised image coordinates
            (x1, y1, x2, y2): undistorted, (u − cx) / fx in OpenCV axes.
        focal: (M,) focal length in pixels of the pair's cameras (to express errors in pixels).
    """

    first: np.ndarray
    second: np.ndarray
    rotation: np.ndarray
    matches: list[np.ndarray]
    focal: np.ndarray

    def __len__(self) -> int:
        return len(self.first)


def model_relative_poses(c2w: np.ndarray, first: np.ndarray, second: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (M, 3, 3) and translations (M, 3) ``cam_second_from_cam_first`` (OpenCV axes) of the model's cameras.

    Args:
        c2w: (N, 4, 4) camera-to-world poses, OpenGL camera axes.
        first, second: (M,) camera indices.
    """
    r1 = c2w[first, :3, :3] @ _OPENCV
    r2 = c2w[second, :3, :3] @ _OPENCV
    rotation = np.transpose(r2, (0, 2, 1)) @ r1
    translation = np.einsum("mji,mj->mi", r2, c2w[first, :3, 3] - c2w[second, :3, 3])
    return rotation, translation


def epipolar_errors(rotation: np.ndarray, translation: np.ndarray, matches: np.ndarray) -> np.ndarray:
    """Sampson distances of normalised matches under a relative pose (its rotation alone when it has no baseline).

    Args:
        rotation: (3, 3) and translation (3,): ``cam2_from_cam1``.
        matches: (K, 4) normalised (x1, y1, x2, y2).

    Returns:
        (K,) distances in normalised image units (× focal for pixels).
    """
    x1 = np.concatenate([matches[:, :2], np.ones((len(matches), 1))], axis=1)
    x2 = np.concatenate([matches[:, 2:], np.ones((len(matches), 1))], axis=1)
    norm = float(np.linalg.norm(translation))
    if norm < 1e-12:  # no baseline: the rotation alone maps the rays
        mapped = x1 @ rotation.T
        return np.linalg.norm(mapped[:, :2] / mapped[:, 2:3] - x2[:, :2], axis=1)
    t = translation / norm
    essential = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]) @ rotation
    ex1, etx2 = x1 @ essential.T, x2 @ essential
    residual = np.einsum("kj,kj->k", x2, ex1)
    return np.abs(residual) / np.sqrt(ex1[:, 0] ** 2 + ex1[:, 1] ** 2 + etx2[:, 0] ** 2 + etx2[:, 1] ** 2 + 1e-300)


def registration_check(n_registered: int, n_images: int | None, config: VerifyConfig | None = None) -> Check:
    """The model holds at least ``min_registered_share`` of the ``n_images`` frames given to SfM.

    Returns:
        ``registration``: value the registered share, limit ``min_registered_share``; skipped when
        ``n_images`` is None (known poses, or a model read without the frame list it was made from).
    """
    config = config or VerifyConfig()
    if n_images is None:
        return _skip("registration", "no count of the frames given (known poses, or a model without its frame list)")
    if n_images < 1 or not 0 <= n_registered <= n_images:
        raise InputError(f"{n_registered} of {n_images} frames registered: not a count of frames")
    share = n_registered / n_images
    text = f"{n_registered} of {n_images} frames registered ({100 * share:.0f} %"
    passed = share >= config.min_registered_share
    text += ")" if passed else f", under {100 * config.min_registered_share:.0f} %): a fragment of the capture"
    details = {"n_registered": int(n_registered), "n_images": int(n_images)}
    return Check("registration", passed, share, config.min_registered_share, [], text, details=details)


def corner_distortion(lens: Cameras) -> np.ndarray:
    """(N,) how far each camera's distortion (``scene.rays.distort``) moves its farthest image corner from the
    principal point, as a share of that distance: > 0 outwards (pincushion), < 0 inwards (barrel); 0 for PINHOLE.
    Evaluated at the corner's normalised position (the distortion's own effect there is second order)."""
    corner = np.stack(
        [np.maximum(lens.cx, lens.width - lens.cx) / lens.fx, np.maximum(lens.cy, lens.height - lens.cy) / lens.fy],
        axis=1,
    )
    bent = distort(corner, lens.distortion, lens.camera_model)
    return np.linalg.norm(bent, axis=1) / np.linalg.norm(corner, axis=1) - 1.0


def lens_check(lens: Cameras | None, names: list[str], config: VerifyConfig | None = None) -> Check:
    """The distortion SfM fitted is one a lens can have: the farthest corner moves outwards by at most
    ``max_pincushion`` and inwards by at most ``max_barrel`` of its radius.

    A mapper that settles in a wrong model trades the focal length against the distortion: a room walk-through
    (true pinhole, 167 px) came out at 309 px with k1 = 0.59, its corners pushed out 20 %, and 4° off after the
    best rotation; another at 135 px for 104 px, 16 %. Correct models of the same family fit under 1 %; fern,
    fox, temple and sceaux fit +1.4 %, +0.2 %, −0.5 % and −5.9 %. Fisheye lenses are not judged.

    Returns:
        ``lens``: value the largest outward share (or inward, when that is further past its limit), limit the
        matching bound; flagged the frames whose camera is past it; skipped for known cameras (``lens`` None).
    """
    config = config or VerifyConfig()
    if lens is None:
        return _skip("lens", "the cameras were given, not fitted")
    if lens.camera_model == "OPENCV_FISHEYE":
        return _skip("lens", "a fisheye lens: its distortion is its design")
    share = corner_distortion(lens)
    if len(share) != len(names):
        raise InputError(f"{len(share)} fitted cameras for {len(names)} frames")
    outward, inward = float(share.max(initial=0.0)), float(-share.min(initial=0.0))
    bad = (share > config.max_pincushion) | (share < -config.max_barrel)
    over_out, over_in = outward / max(config.max_pincushion, 1e-12), inward / max(config.max_barrel, 1e-12)
    value, limit = (outward, config.max_pincushion) if over_out >= over_in else (-inward, -config.max_barrel)
    flagged = [names[i] for i in np.flatnonzero(bad)]
    k = int(np.argmax(np.abs(share))) if len(share) else 0
    focal = float(lens.fx[k]) if len(share) else float("nan")
    if not bad.any():
        text = f"the fitted lens moves the image corners by {100 * value:+.1f} % of their radius"
    else:
        text = (
            f"the fitted lens moves the image corners by {100 * float(share[k]):+.1f} % of their radius (f = "
            f"{focal:.0f} px), beyond what a lens bends: the focal length was traded against the distortion, and "
            "such a model is usually wrong; give the focal length (--focal-px or --fov-deg) if you know it"
        )
    details = {"largest_outward": round(outward, 6), "largest_inward": round(inward, 6), "focal_px": round(focal, 2)}
    return Check("lens", not bad.any(), value, limit, flagged, text, details=details)


def precision_check(split: SplitHalf | None, config: VerifyConfig | None = None) -> Check:
    """The sparse points fix the cameras: two random halves of them, each bundle-adjusted alone, put the cameras
    within ``precision_max_deg`` and ``precision_max_centre`` of each other (:mod:`nerftwin.capture.precision`).

    A model can fit its matches to a fraction of a pixel and still leave its cameras loose: on 128–320 px
    captures with a few hundred points, models 0.55–1.7° from the truth passed every other check. Their
    halves disagreed by 0.6–3.8°; models within 0.2° of the truth, by 0.2–0.4°.

    Returns:
        ``precision``: value the halves' median rotation apart (degrees), limit ``precision_max_deg``; skipped
        without a split (known poses, or too few points).
    """
    config = config or VerifyConfig()
    if split is None:
        return _skip("precision", "no split-half adjustment (known poses, or too few sparse points)")
    rotation, centre = float(split.rotation_deg), float(split.centre_rel)
    passed = rotation <= config.precision_max_deg and centre <= config.precision_max_centre
    text = (
        f"two halves of the {split.n_points} sparse points, each adjusted alone, put the cameras {rotation:.2f}° and "
        f"{100 * centre:.1f} % of their radius apart"
    )
    if not passed:
        text += (
            f" (limits {config.precision_max_deg:g}° and {100 * config.precision_max_centre:g} %): the matches leave "
            "the cameras loose; more texture, larger images or more views fix them better"
        )
    details = {
        "rotation_deg": round(rotation, 4),
        "centre_rel": round(centre, 5),
        "n_points": int(split.n_points),
        "splits": [[round(float(a), 4), round(float(b), 5)] for a, b in np.asarray(split.splits)],
        "seconds": round(float(split.seconds), 3),
    }
    return Check("precision", passed, rotation, config.precision_max_deg, [], text, details=details)


def loop_closure_check(
    c2w: np.ndarray, names: list[str], pairs: TwoViewPairs | None, config: VerifyConfig | None = None
) -> Check:
    """Non-sequential pairs' own two-view geometry agrees with the model's cameras.

    A pair disagrees when its two-view rotation differs from the model's by more than
    ``loop_max_deg`` and the model's relative pose leaves its inlier matches unexplained (median
    Sampson distance over ``loop_max_px``): a pair of few, nearly coplanar matches decomposes into
    an ambiguous rotation (the planar ambiguity) that the model may still fit exactly.

    Args:
        c2w: (N, 4, 4) camera-to-world poses.
        names: (N) frame names.
        pairs: the image pairs matched beyond the sequence window (:class:`TwoViewPairs`), or None
            when there is no COLMAP database (skipped).

    Returns:
        ``loop_closure``: value the number of disagreeing pairs, limit the number tolerated
        (``loop_max_share`` of the pairs, at least 1); the frames of the disagreeing pairs are flagged.
    """
    config = config or VerifyConfig()
    c2w = _as_poses(c2w, "c2w")
    _check_names(c2w, names)
    if pairs is None:
        return _skip("loop_closure", "no two-view geometries (no COLMAP database)")
    if len(pairs) == 0:
        return _skip("loop_closure", f"no image pair was matched beyond the sequence window of {config.window} frames")
    first, second = np.asarray(pairs.first, dtype=np.int64), np.asarray(pairs.second, dtype=np.int64)
    if min(first.min(), second.min()) < 0 or max(first.max(), second.max()) >= len(c2w):
        raise InputError(f"two-view pairs index {len(c2w)} cameras; some are out of range")
    if len(pairs.matches) != len(first) or len(pairs.focal) != len(first):
        raise InputError(
            f"{len(first)} two-view pairs but {len(pairs.matches)} match arrays and {len(pairs.focal)} focal lengths"
        )
    rotation, translation = model_relative_poses(c2w, first, second)
    angle = rotation_angle_deg(rotation, np.asarray(pairs.rotation, dtype=np.float64))
    focal = np.asarray(pairs.focal, dtype=np.float64)
    matches = [np.asarray(m, dtype=np.float64).reshape(-1, 4) for m in pairs.matches]
    pixels = np.array(
        [
            float(np.median(epipolar_errors(r, t, m))) * f if len(m) else np.inf
            for r, t, m, f in zip(rotation, translation, matches, focal)
        ]
    )
    bad = np.flatnonzero((angle > config.loop_max_deg) & (pixels > config.loop_max_px))
    tolerated = max(1, int(np.floor(config.loop_max_share * len(pairs))))
    order = bad[np.argsort(-angle[bad])]
    details = {
        "n_pairs": len(pairs),
        "n_disagree": int(len(bad)),
        "median_rotation_error_deg": round(float(np.median(angle)), 4),
        "median_epipolar_error_px": round(float(np.median(pixels)), 4),
        "n_rotation_over_limit": int((angle > config.loop_max_deg).sum()),
        "disagreeing_pairs": [
            [names[first[b]], names[second[b]], round(float(angle[b]), 2), round(float(pixels[b]), 2)]
            for b in order[:50]
        ],
    }
    flagged = [names[k] for k in sorted({int(k) for b in bad for k in (first[b], second[b])})]
    shown = [
        f"{_short(names[first[b]])}–{_short(names[second[b]])} {angle[b]:.0f}° ({pixels[b]:.2g} px)" for b in order
    ]
    tail = f": {_listed(shown)}" if len(bad) else f"; median rotation difference {float(np.median(angle)):.2g}°"
    text = (
        f"{len(bad)} of {len(pairs)} non-sequential pair(s) disagree with the model (rotation over "
        f"{config.loop_max_deg:g}° and matches off by over {config.loop_max_px:g} px){tail}"
    )
    disagree = np.zeros(len(first), dtype=bool)
    disagree[bad] = True
    outcomes = {
        key: [(names[i], names[j]) for i, j, d in zip(first, second, disagree) if d == want]
        for key, want in (("agree", False), ("disagree", True))
    }
    return Check(
        "loop_closure",
        len(bad) <= tolerated,
        float(len(bad)),
        float(tolerated),
        flagged,
        text,
        details=details,
        pairs=outcomes,
    )


# ----------------------------------------------------------------------------------- the verdict
@dataclass
class Verification:
    """The checks of one reconstruction and its verdict.

    Attributes:
        verdict: one of ``VERDICTS``.
        reasons: one line per failed check (empty when ok).
        checks: every check, skipped ones included.
        accepted: a model that did not verify, kept with ``--accept-suspect``.
        seconds: time the verification took.
    """

    verdict: str
    reasons: list[str]
    checks: list[Check]
    accepted: bool = False
    seconds: float = 0.0

    @property
    def failed_checks(self) -> list[Check]:
        return [c for c in self.checks if not c.passed and not c.skipped]

    @property
    def flagged(self) -> list[str]:
        """Every frame some check flagged, in first-flagged order."""
        return list(dict.fromkeys(name for c in self.checks for name in c.flagged))

    def to_json(self) -> dict[str, Any]:
        """``verdict``, ``reasons``, ``checks`` (and ``accepted``) for ``transforms.json``'s ``nerftwin_poses``."""
        return {
            "verdict": self.verdict,
            "reasons": list(self.reasons),
            "accepted": self.accepted,
            "checks": [c.to_json() for c in self.checks],
        }

    def require(self, accept_suspect: bool = False, tried: list[str] | None = None) -> "Verification":
        """Return self when ok; else mark it accepted (verdict ``suspect``) or raise.

        Args:
            tried: one phrase per reconstruction attempted (the repair's), named in the message.

        Raises:
            PoseVerificationError: the model did not verify and ``accept_suspect`` is off; the
                message names the failed checks, ``lines`` holds one line per failed check.
        """
        if self.verdict in ("ok", "repaired"):
            return self
        if accept_suspect:
            self.accepted = True
            self.verdict = "suspect"
            return self
        names = ", ".join(
            f"{c.name} ({_listed([_short(f) for f in c.flagged]) or 'no frame named'})" for c in self.failed_checks
        )
        attempts = f" after {len(tried)} attempt(s) ({'; '.join(tried)})" if tried else ""
        raise PoseVerificationError(
            f"the reconstruction did not verify{attempts} (verdict {self.verdict}): {names}; nothing was written. "
            "Look at the flagged frames (a fold, a look-alike view), or rerun with --accept-suspect to write "
            "it marked suspect",
            [c.line() for c in self.failed_checks],
        )


def verdict_of(checks: list[Check]) -> tuple[str, list[str]]:
    """(verdict, reasons): ``failed`` when a geometric check failed, ``suspect`` when only others did, else ``ok``."""
    failed = [c for c in checks if not c.passed and not c.skipped]
    if not failed:
        return "ok", []
    verdict = "failed" if any(c.name in GEOMETRIC_CHECKS for c in failed) else "suspect"
    return verdict, [c.line() for c in failed]


def verify_reconstruction(
    c2w: np.ndarray,
    names: list[str],
    config: VerifyConfig | None = None,
    is_video: bool = False,
    positions: np.ndarray | None = None,
    points: np.ndarray | None = None,
    observations: np.ndarray | None = None,
    pairs: TwoViewPairs | None = None,
    n_images: int | None = None,
    lens: Cameras | None = None,
    precision: SplitHalf | None = None,
) -> Verification:
    """Run every check that applies and give the verdict.

    Args:
        c2w: (N, 4, 4) camera-to-world poses (OpenGL camera axes).
        names: (N) frame names (file paths as in transforms.json).
        is_video: the frames are a video's, so ``positions`` (or the given order) is a path.
        positions: (N,) places of the frames in filming order, or None.
        points: (P, 3) sparse points in the frame of ``c2w``, or None.
        observations: (K, 2) rows (camera index, point index), or None.
        pairs: non-sequential pairs' two-view rotations, or None.
        n_images: frames given to SfM (the ``registration`` check), or None (known poses).
        lens: the cameras SfM fitted, in the order of ``c2w`` (their intrinsics: the ``lens`` check), or None
            (known cameras).
        precision: the model's split-half adjustment (the ``precision`` check), or None (known poses).
    """
    import time

    start = time.perf_counter()
    config = config or VerifyConfig()
    config.validate()
    c2w = _as_poses(c2w, "c2w")
    _check_names(c2w, names)
    if is_video:
        checks = [
            path_rotation_check(c2w, names, positions, config),
            path_position_check(c2w, names, positions, config),
        ]
    else:
        checks = [_skip(name, "not a video: no filming order") for name in ("path_rotation", "path_position")]
    checks += [
        cheirality_check(c2w, names, points, observations, config),
        plane_side_check(c2w, names, points, observations, config),
        registration_check(len(c2w), n_images, config),
        loop_closure_check(c2w, names, pairs, config),
        lens_check(lens, names, config),
        precision_check(precision, config),
    ]
    verdict, reasons = verdict_of(checks)
    return Verification(verdict, reasons, checks, seconds=time.perf_counter() - start)
