"""Aligning a cloud to a reference: point-to-point ICP, rigid or with scale, principal-axes start.

Each ICP iteration matches every (subsampled) source point to its nearest reference point, drops
the worst ``trim`` fraction of the pairs, and solves the best rigid or similarity transform of the
*original* source points onto their matches in closed form (trimesh's Procrustes, no reflection).
It stops when the transform moves no point of the source's bounding box by more than
``tolerance`` × the reference's size.

When the two clouds are in different frames (a scan in camera units against a CAD model in
millimetres), identity is a poor start: ``init="pca"`` starts from each of the four proper
rotations that map the source's principal axes onto the reference's (and, with scale, the ratio
of their RMS radii); ``init="auto"`` also tries identity and keeps the start whose short ICP run
ends with the smallest symmetric mean distance (identity wins ties within 10 %).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerftwin.capture.pose_math import rotation_angle_deg, transform_points
from nerftwin.errors import InputError
from nerftwin.evaluate.clouds import NearestIndex

ALIGN_METHODS = ("none", "icp", "sim3")
ALIGN_INITS = ("auto", "identity", "pca")


@dataclass
class AlignResult:
    """A transform taking the source cloud onto the reference: ``x_ref ≈ matrix @ [x_src, 1]``."""

    matrix: np.ndarray
    """(4, 4) similarity (rotation × scale, translation)."""
    scale: float
    """Uniform scale (1 for rigid ICP)."""
    rmse: float
    """RMS distance of the kept (inlier) pairs at the end, in reference units."""
    iterations: int
    """ICP iterations of the final run."""
    converged: bool
    """Whether the tolerance was reached before ``max_iterations``."""
    init: str
    """The start the final run began from: ``identity`` or ``pca``."""

    def apply(self, xyz: np.ndarray) -> np.ndarray:
        """(N, 3) points mapped into the reference frame."""
        return transform_points(self.matrix, xyz)

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation part."""
        return self.matrix[:3, :3] / self.scale

    def as_dict(self) -> dict:
        """JSON form."""
        return {
            "matrix": self.matrix.tolist(),
            "scale": self.scale,
            "rmse": self.rmse,
            "iterations": self.iterations,
            "converged": self.converged,
            "init": self.init,
            "rotation_deg": float(rotation_angle_deg(self.rotation[None], np.eye(3)[None])[0]),
            "translation": self.matrix[:3, 3].tolist(),
        }


def _principal_axes(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centroid (3,), principal axes (3, 3) as columns (largest variance first), RMS radius."""
    center = xyz.mean(axis=0)
    centred = xyz - center
    values, vectors = np.linalg.eigh(centred.T @ centred / len(xyz))
    vectors = vectors[:, ::-1]
    if np.linalg.det(vectors) < 0:
        vectors[:, 2] *= -1.0
    return center, vectors, float(np.sqrt(values.sum()))


def principal_axes_starts(source: np.ndarray, target: np.ndarray, scale: bool) -> list[np.ndarray]:
    """The four (4, 4) transforms that put the source's centroid and principal axes on the target's.

    Principal axes are defined up to sign; the four sign choices with determinant +1 are the
    candidate rotations. With ``scale`` the RMS radii are matched too.

    Args:
        source: (N, 3) points.
        target: (M, 3) points.
    """
    c_s, axes_s, r_s = _principal_axes(source)
    c_t, axes_t, r_t = _principal_axes(target)
    k = r_t / r_s if scale and r_s > 0 else 1.0
    starts = []
    for signs in ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)):
        rotation = axes_t @ np.diag(signs) @ axes_s.T
        matrix = np.eye(4)
        matrix[:3, :3] = k * rotation
        matrix[:3, 3] = c_t - k * rotation @ c_s
        starts.append(matrix)
    return starts


def _procrustes(source: np.ndarray, target: np.ndarray, scale: bool) -> np.ndarray:
    """Best (4, 4) rigid or similarity transform of ``source`` onto corresponding ``target`` points."""
    from trimesh.registration import procrustes

    return procrustes(source, target, reflection=False, translation=True, scale=scale, return_cost=False)


def _icp_run(
    source: np.ndarray,
    index: NearestIndex,
    start: np.ndarray,
    scale: bool,
    max_iterations: int,
    tolerance: float,
    trim: float,
    size: float,
) -> tuple[np.ndarray, float, int, bool]:
    """One ICP run from ``start``; returns (matrix, rmse, iterations, converged)."""
    lo, hi = source.min(axis=0), source.max(axis=0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    matrix = start
    rmse = np.inf
    for iteration in range(1, max_iterations + 1):
        dist, match = index.query(transform_points(matrix, source))
        keep = np.ones(len(source), dtype=bool)
        if trim > 0:
            keep = dist <= np.quantile(dist, 1.0 - trim)
        rmse = float(np.sqrt(np.mean(np.square(dist[keep]))))
        new = _procrustes(source[keep], index.ref[match[keep]], scale)
        moved = float(
            np.max(np.linalg.norm(transform_points(new, corners) - transform_points(matrix, corners), axis=1))
        )
        matrix = new
        if moved <= tolerance * size:
            dist, _ = index.query(transform_points(matrix, source))
            if trim > 0:
                dist = dist[dist <= np.quantile(dist, 1.0 - trim)]
            return matrix, float(np.sqrt(np.mean(np.square(dist)))), iteration, True
    return matrix, rmse, max_iterations, False


def _symmetric_mean_distance(
    source: np.ndarray, index: NearestIndex, target_sample: np.ndarray, matrix: np.ndarray
) -> float:
    """Chamfer-style score of a candidate: mean source→target plus mean target→source distance."""
    moved = transform_points(matrix, source)
    there = index.query(moved)[0].mean()
    back = NearestIndex(moved, workers=1).query(target_sample)[0].mean()
    return float(there + back)


def icp(
    source: np.ndarray,
    target: np.ndarray,
    scale: bool = False,
    init: str = "auto",
    max_iterations: int = 60,
    tolerance: float = 1e-6,
    max_points: int = 20_000,
    trim: float = 0.0,
    seed: int = 0,
    workers: int = -1,
) -> AlignResult:
    """Align ``source`` to ``target`` by point-to-point ICP.

    Args:
        source: (N, 3) points to move (the scan, the reconstruction).
        target: (M, 3) reference points (the CAD model, the ground truth).
        scale: also estimate a uniform scale (similarity ICP, ``sim3``).
        init: ``identity``, ``pca`` (principal axes, for different frames) or ``auto`` (best of both).
        max_iterations: iterations of the final run.
        tolerance: stop when no corner of the source's box moves more than this × the target's size.
        max_points: random subsample of the source used for matching (the transform applies to all).
        trim: fraction of the worst pairs ignored each iteration (partial overlap, outliers), in [0, 0.9].
        seed: seed of the subsamples.
        workers: nearest-neighbour threads (-1: all cores).

    Raises:
        InputError: fewer than 3 points, an unknown ``init`` or an out-of-range ``trim``.
    """
    if init not in ALIGN_INITS:
        raise InputError(f"unknown ICP start {init!r}; choose one of {', '.join(ALIGN_INITS)}")
    if not 0.0 <= trim <= 0.9:
        raise InputError(f"ICP trim must be in [0, 0.9], got {trim}")
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if len(source) < 3 or len(target) < 3:
        raise InputError(f"ICP needs at least 3 points in each cloud, got {len(source)} and {len(target)}")
    rng = np.random.default_rng(seed)
    if len(source) > max_points:
        source = source[rng.choice(len(source), max_points, replace=False)]
    index = NearestIndex(target, workers)
    size = float(np.linalg.norm(target.max(axis=0) - target.min(axis=0))) or 1.0

    starts: list[tuple[str, np.ndarray]] = []
    if init in ("auto", "identity"):
        starts.append(("identity", np.eye(4)))
    if init in ("auto", "pca"):
        starts += [("pca", m) for m in principal_axes_starts(source, target, scale)]
    if len(starts) > 1:
        # Short runs on small subsamples pick the start; the final run refines the winner.
        probe = source[rng.choice(len(source), min(len(source), 2000), replace=False)]
        target_probe = target[rng.choice(len(target), min(len(target), 2000), replace=False)]
        scored = []
        for name, start in starts:
            matrix, _, _, _ = _icp_run(probe, index, start, scale, 20, tolerance * 10, trim, size)
            scored.append((_symmetric_mean_distance(probe, index, target_probe, matrix), name, matrix))
        best, name, start = min(scored, key=lambda item: item[0])
        if scored[0][1] == "identity" and scored[0][0] <= 1.1 * best:
            # Prefer the given frame unless a principal-axes start is clearly better: on a
            # symmetric part several starts fit equally well, and only identity is the intended one.
            _, name, start = scored[0]
        starts = [(name, start)]
    name, start = starts[0]
    matrix, rmse, iterations, converged = _icp_run(source, index, start, scale, max_iterations, tolerance, trim, size)
    k = float(np.cbrt(np.linalg.det(matrix[:3, :3]))) if scale else 1.0
    return AlignResult(matrix=matrix, scale=k, rmse=rmse, iterations=iterations, converged=converged, init=name)
