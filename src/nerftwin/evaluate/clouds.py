"""Distances between point clouds: nearest neighbours, Chamfer, F-score, and 001's preprocessing.

Definitions (001, Section 3.1; Tanks and Temples for the F-score), with ``A`` the cloud under
test (a reconstruction, a scan) and ``B`` the reference (the emptied room, the CAD model):

- ``chamfer``: ``mean_a min_b |a - b| + mean_b min_a |b - a|`` (Euclidean, not squared), as 001.
- ``chamfer_squared``: the same with squared distances (the common loss-function variant).
- ``precision`` at τ: the fraction of A within τ of B (accuracy); ``recall``: the fraction of B
  within τ of A (completeness); ``f``: their harmonic mean.

Nearest neighbours use scikit-learn's KD-tree, whose nodes are bounded by their points: on surface
clouds queried from empty space (a furnished room against the emptied one) it is ~10× faster than
SciPy's cKDTree, whose sliding-midpoint cells are mostly empty there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerftwin.errors import InputError

NORMALIZE_MODES = ("none", "center", "unit")


def check_points(xyz: np.ndarray, name: str = "points", drop_nonfinite: bool = False) -> np.ndarray:
    """Validate a cloud: shape (N, 3), at least one point, finite coordinates.

    Args:
        xyz: (N, 3) positions.
        name: how error messages call the cloud.
        drop_nonfinite: drop points with NaN or infinite coordinates instead of failing.

    Returns:
        (M, 3) float64 positions.

    Raises:
        InputError: wrong shape, empty, or non-finite coordinates (without ``drop_nonfinite``).
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise InputError(f"{name} must have shape (N, 3), got {xyz.shape}")
    finite = np.isfinite(xyz).all(axis=1)
    if not finite.all():
        if not drop_nonfinite:
            raise InputError(
                f"{name} has {int((~finite).sum())} points with NaN or infinite coordinates; "
                "clean the file or pass --drop-nonfinite"
            )
        xyz = xyz[finite]
    if len(xyz) == 0:
        raise InputError(f"{name} has no points; check the file (a mesh needs faces, a cloud needs vertices)")
    return xyz


class NearestIndex:
    """Nearest-neighbour queries against a fixed cloud (scikit-learn KD-tree, threaded queries).

    Args:
        ref: (M, 3) reference points.
        workers: threads for queries (-1: all cores).
    """

    def __init__(self, ref: np.ndarray, workers: int = -1) -> None:
        from sklearn.neighbors import NearestNeighbors

        self.ref = np.ascontiguousarray(ref, dtype=np.float64)
        self._nn = NearestNeighbors(n_neighbors=1, algorithm="kd_tree", leaf_size=8, n_jobs=workers).fit(self.ref)

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance to and index of the nearest reference point.

        Args:
            points: (N, 3) query points.

        Returns:
            ``(distance, index)``: (N,) float64 and (N,) int64.
        """
        points = np.ascontiguousarray(points, dtype=np.float64)
        if len(points) == 0:
            return np.zeros(0), np.zeros(0, dtype=np.int64)
        dist, idx = self._nn.kneighbors(points, return_distance=True)
        return dist[:, 0], idx[:, 0].astype(np.int64)


def nearest_distances(query: np.ndarray, ref: np.ndarray, workers: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """Distance from every query point to its nearest reference point, and that point's index.

    Args:
        query: (N, 3) points.
        ref: (M, 3) points, M ≥ 1.
        workers: threads (-1: all cores).

    Returns:
        ``(distance, index)``: (N,) float64 and (N,) int64.
    """
    return NearestIndex(ref, workers).query(query)


def nearest_distances_brute(query: np.ndarray, ref: np.ndarray, chunk: int = 2048) -> tuple[np.ndarray, np.ndarray]:
    """Reference for :func:`nearest_distances`: all pairwise distances, in chunks (small clouds only)."""
    from scipy.spatial.distance import cdist

    query = np.asarray(query, dtype=np.float64)
    dist = np.empty(len(query))
    idx = np.empty(len(query), dtype=np.int64)
    for start in range(0, len(query), chunk):
        d = cdist(query[start : start + chunk], ref)
        idx[start : start + chunk] = d.argmin(axis=1)
        dist[start : start + chunk] = d[np.arange(len(d)), idx[start : start + chunk]]
    return dist, idx


@dataclass
class ChamferResult:
    """Chamfer distances (001's definition and the squared variant) from the two directions."""

    chamfer: float
    """mean_a min_b |a − b| + mean_b min_a |b − a| (Euclidean; 001's definition)."""
    chamfer_squared: float
    """The same sum with squared distances."""
    a_to_b: float
    """mean_a min_b |a − b|: how far A lies from B (accuracy side)."""
    b_to_a: float
    """mean_b min_a |b − a|: how far B lies from A (completeness side)."""


def chamfer_from_distances(d_ab: np.ndarray, d_ba: np.ndarray) -> ChamferResult:
    """Chamfer distances from the two nearest-neighbour distance arrays.

    Args:
        d_ab: (N,) distance of each point of A to B.
        d_ba: (M,) distance of each point of B to A.
    """
    a_to_b, b_to_a = float(np.mean(d_ab)), float(np.mean(d_ba))
    squared = float(np.mean(np.square(d_ab)) + np.mean(np.square(d_ba)))
    return ChamferResult(chamfer=a_to_b + b_to_a, chamfer_squared=squared, a_to_b=a_to_b, b_to_a=b_to_a)


def chamfer(a: np.ndarray, b: np.ndarray, workers: int = -1) -> ChamferResult:
    """Chamfer distance between two clouds as 001 defines it, plus the squared variant.

    Args:
        a: (N, 3) points.
        b: (M, 3) points.
        workers: threads (-1: all cores).
    """
    a, b = check_points(a, "A"), check_points(b, "B")
    return chamfer_from_distances(nearest_distances(a, b, workers)[0], nearest_distances(b, a, workers)[0])


@dataclass
class FScore:
    """F-score at a distance threshold τ."""

    tau: float
    """Distance threshold, in the clouds' units."""
    f: float
    """Harmonic mean of precision and recall (0 when both are 0)."""
    precision: float
    """Fraction of A within τ of B (accuracy)."""
    recall: float
    """Fraction of B within τ of A (completeness)."""

    def as_dict(self) -> dict[str, float]:
        """The JSON form ``{"tau", "f", "precision", "recall"}``."""
        return {"tau": self.tau, "f": self.f, "precision": self.precision, "recall": self.recall}


def fscore_from_distances(d_ab: np.ndarray, d_ba: np.ndarray, tau: float) -> FScore:
    """F-score, precision and recall at ``tau`` from nearest-neighbour distances.

    A point exactly at distance τ counts as matched.

    Args:
        d_ab: (N,) distance of each point of A to B.
        d_ba: (M,) distance of each point of B to A.
        tau: threshold > 0.
    """
    if not tau > 0 or not np.isfinite(tau):
        raise InputError(f"F-score threshold tau must be a positive number, got {tau}")
    precision = float(np.mean(d_ab <= tau))
    recall = float(np.mean(d_ba <= tau))
    f = 0.0 if precision + recall == 0 else 2.0 * precision * recall / (precision + recall)
    return FScore(tau=float(tau), f=f, precision=precision, recall=recall)


def fscore(a: np.ndarray, b: np.ndarray, tau: float, workers: int = -1) -> FScore:
    """F-score of cloud ``a`` against reference ``b`` at threshold ``tau``.

    Args:
        a: (N, 3) points under test.
        b: (M, 3) reference points.
        tau: threshold > 0, in the clouds' units.
    """
    a, b = check_points(a, "A"), check_points(b, "B")
    return fscore_from_distances(nearest_distances(a, b, workers)[0], nearest_distances(b, a, workers)[0], tau)


@dataclass
class Normalization:
    """The similarity ``x ↦ (x − center) / scale`` a cloud was normalised with."""

    mode: str
    center: np.ndarray
    """(3,) subtracted first."""
    scale: float
    """Divided by after centring."""

    def apply(self, xyz: np.ndarray) -> np.ndarray:
        """(N, 3) points in the normalised frame."""
        return (np.asarray(xyz, dtype=np.float64) - self.center) / self.scale

    def as_dict(self) -> dict:
        """JSON form."""
        return {"mode": self.mode, "center": [float(v) for v in self.center], "scale": float(self.scale)}


def normalization(xyz: np.ndarray, mode: str) -> Normalization:
    """The normalisation of one cloud (001 normalises each cloud before comparing).

    Args:
        xyz: (N, 3) points.
        mode: ``none`` (identity), ``center`` (subtract the centroid) or ``unit`` (subtract the
            centroid, then divide by the largest distance from it, so the cloud fits the unit sphere).
    """
    if mode not in NORMALIZE_MODES:
        raise InputError(f"unknown normalisation {mode!r}; choose one of {', '.join(NORMALIZE_MODES)}")
    xyz = np.asarray(xyz, dtype=np.float64)
    if mode == "none":
        return Normalization(mode, np.zeros(3), 1.0)
    center = xyz.mean(axis=0)
    if mode == "center":
        return Normalization(mode, center, 1.0)
    radius = float(np.sqrt(np.max(np.sum(np.square(xyz - center), axis=1))))
    if radius <= 0:
        raise InputError("cannot normalise a cloud whose points all coincide; use --normalize none or center")
    return Normalization(mode, center, radius)


def trim_farthest(xyz: np.ndarray, n_keep: int) -> np.ndarray:
    """Indices of the ``n_keep`` points closest to the origin, in their original order (001's trimming).

    Args:
        xyz: (N, 3) points (in the normalised frame, where the origin is the centroid).
        n_keep: how many to keep, 0 ≤ n_keep ≤ N.

    Returns:
        (n_keep,) int64 indices, ascending. Ties at the cut are broken by index.
    """
    n = len(xyz)
    if not 0 <= n_keep <= n:
        raise InputError(f"cannot keep {n_keep} of {n} points")
    if n_keep == n:
        return np.arange(n, dtype=np.int64)
    radius2 = np.sum(np.square(np.asarray(xyz, dtype=np.float64)), axis=1)
    order = np.lexsort((np.arange(n), radius2))  # by radius, then by index
    return np.sort(order[:n_keep]).astype(np.int64)


def trim_to_equal(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Trim the larger cloud's farthest-from-origin points so both have the same size (001).

    Args:
        a: (N, 3) points.
        b: (M, 3) points.

    Returns:
        ``(index_a, index_b)``: the kept indices of each, min(N, M) long.
    """
    n = min(len(a), len(b))
    return trim_farthest(a, n), trim_farthest(b, n)
