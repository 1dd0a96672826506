"""Earth Mover's distance between point clouds: exact, and approximations for ~1 M points.

EMD here is the Wasserstein-1 distance between the clouds' uniform distributions with Euclidean
ground cost, i.e. the *mean* distance a point travels under the optimal transport plan. With equal
sizes the optimal plan is a bijection (Birkhoff), so this is 001's ``min_φ Σ |x − φ(x)|`` divided by
the number of points (the per-point value, comparable across cloud sizes, as 001's Table 3 reports).

Methods (``EMD_METHODS``):

- ``exact``: POT's network simplex on the full (N, M) cost matrix (a few thousand points).
- ``grid``: both clouds are binned on one shared voxel grid with at most ``cells`` occupied cells
  each; every cell becomes its centroid carrying its share of the mass, and the exact EMD between
  those weighted centroids is solved. Moving each point to its cell centroid is a transport plan,
  so ``|EMD(A, B) − EMD(Ã, B̃)| ≤ mean|a − ã| + mean|b − b̃|``: a guaranteed error bound that is
  computed and reported (the measured error is far below it; see ``benchmarks/emd_accuracy.py``).
- ``sinkhorn``: the same weighted centroids (2048 cells by default), entropic OT (POT's Sinkhorn)
  with regularisation ``reg`` × the mean centroid distance; the transport cost of the entropic plan
  is reported. It overestimates (the entropic plan is blurred) and, on a CPU, is slower than
  ``grid`` for the same cells; it is here for comparison and for users who expect it.
- ``sliced``: sliced Wasserstein-1: mean over random directions of the 1-D EMD of the
  projections. A different, smaller quantity (for a pure translation it is half the EMD in 3-D);
  cheap, for ranking only.

Measured error against the exact EMD (``benchmarks/emd_accuracy.py``, 2 shared cores): on four
random 10 k vs 10 k pairs ``grid`` (4096 cells) is +0.2 % to +3.7 % high, ``sinkhorn`` (2048 cells,
reg 0.01) +3.7 % to +12 %, ``sliced`` −56 % to −78 %; on 1 M-point rooms moved by a known transform
``grid`` is +2.2 % for a translation (EMD ≈ 1.3 cells) and +16 % for a dilation (EMD ≈ 0.8
cell). The ``grid`` error grows once the EMD falls below about one cell size (nearly identical
clouds); the reported bound always holds; raise ``cells`` or compare subsets exactly then.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nerftwin.errors import InputError

EMD_METHODS = ("auto", "exact", "grid", "sinkhorn", "sliced")


@dataclass
class EmdResult:
    """An Earth Mover's distance and how it was obtained."""

    emd: float
    """Mean transport distance per point (Wasserstein-1, uniform weights, Euclidean cost)."""
    method: str
    """``exact``, ``grid``, ``sinkhorn`` or ``sliced``."""
    error_bound: float | None = None
    """Guaranteed bound on |emd − exact EMD| (``exact``: 0, ``grid``: the quantisation bound), else None."""
    details: dict = field(default_factory=dict)
    """Method parameters (cells, cell size, iterations, projections, ...)."""

    def as_dict(self) -> dict:
        """JSON form (``emd``, ``emd_method``, ``emd_error_bound``, ``emd_details``)."""
        return {
            "emd": self.emd,
            "emd_method": self.method,
            "emd_error_bound": self.error_bound,
            "emd_details": self.details,
        }


def _uniform(n: int) -> np.ndarray:
    return np.full(n, 1.0 / n)


def _cost_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    from scipy.spatial.distance import cdist

    return cdist(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))


def _emd_weighted(wa: np.ndarray, wb: np.ndarray, cost: np.ndarray) -> float:
    """Exact OT cost between weighted point sets (POT network simplex)."""
    import ot

    wa = wa / wa.sum()
    wb = wb / wb.sum()
    value, log = ot.emd2(wa, wb, cost, numItermax=max(100_000, 50 * cost.size), log=True)
    if log.get("warning"):
        raise InputError(f"the exact EMD solver did not converge ({log['warning']}); use --emd grid")
    return float(value)


def emd_exact(a: np.ndarray, b: np.ndarray, max_points: int = 5000) -> EmdResult:
    """Exact EMD (POT network simplex on all pairwise distances).

    Args:
        a: (N, 3) points.
        b: (M, 3) points.
        max_points: refuse clouds larger than this (memory and time grow as N·M).
    """
    if max(len(a), len(b)) > max_points:
        raise InputError(
            f"exact EMD of {len(a)} × {len(b)} points is too large (limit {max_points} each); "
            "use --emd grid (or sinkhorn / sliced), or subsample"
        )
    value = _emd_weighted(_uniform(len(a)), _uniform(len(b)), _cost_matrix(a, b))
    return EmdResult(value, "exact", 0.0, {})


def emd_assignment(a: np.ndarray, b: np.ndarray) -> float:
    """Reference for equal sizes: the optimal bijection by SciPy's linear_sum_assignment, mean cost.

    Args:
        a: (N, 3) points.
        b: (N, 3) points.
    """
    from scipy.optimize import linear_sum_assignment

    if len(a) != len(b):
        raise InputError(f"an assignment needs clouds of equal size, got {len(a)} and {len(b)}")
    cost = _cost_matrix(a, b)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())


@dataclass
class Quantized:
    """A cloud binned on a voxel grid: one weighted centroid per occupied cell."""

    centroids: np.ndarray
    """(K, 3) mean position of the points of each occupied cell."""
    weights: np.ndarray
    """(K,) fraction of the points in each cell (sums to 1)."""
    mean_error: float
    """Mean distance from a point to its cell's centroid (bounds the EMD to the original)."""


def _cell_keys(xyz: np.ndarray, origin: np.ndarray, cell: float) -> np.ndarray:
    """(N,) int64 key of each point's voxel."""
    ijk = np.floor((xyz - origin) / cell).astype(np.int64)
    ijk -= ijk.min(axis=0)
    dims = ijk.max(axis=0) + 1
    return (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]


def quantize(xyz: np.ndarray, origin: np.ndarray, cell: float) -> Quantized:
    """Bin ``xyz`` into cubic voxels of side ``cell`` anchored at ``origin``.

    Args:
        xyz: (N, 3) points.
        origin: (3,) grid corner (shared by both clouds, so identical clouds bin identically).
        cell: voxel side > 0.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    _, inverse, counts = np.unique(_cell_keys(xyz, origin, cell), return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    centroids = np.stack([np.bincount(inverse, weights=xyz[:, k], minlength=len(counts)) for k in range(3)], axis=1)
    centroids /= counts[:, None]
    mean_error = float(np.mean(np.linalg.norm(xyz - centroids[inverse], axis=1)))
    return Quantized(centroids, counts / counts.sum(), mean_error)


def _n_cells(xyz: np.ndarray, origin: np.ndarray, cell: float) -> int:
    return len(np.unique(_cell_keys(xyz, origin, cell)))


def grid_cell_size(a: np.ndarray, b: np.ndarray, cells: int, seed: int = 0) -> tuple[np.ndarray, float]:
    """The shared grid (origin, cell side) on which neither cloud occupies more than ``cells`` voxels.

    The cell side is found by bisection in log scale on subsamples, then grown until the full clouds
    fit. Finer is better: the side returned is within ~3 % of the smallest that fits.

    Args:
        a: (N, 3) points.
        b: (M, 3) points.
        cells: most occupied voxels per cloud (≥ 1).
    """
    if cells < 1:
        raise InputError(f"the EMD grid needs at least 1 cell, got {cells}")
    origin = np.minimum(a.min(axis=0), b.min(axis=0))
    extent = float(np.max(np.maximum(a.max(axis=0), b.max(axis=0)) - origin))
    if extent == 0:
        return origin, 1.0
    rng = np.random.default_rng(seed)
    sub = [x if len(x) <= 200_000 else x[rng.choice(len(x), 200_000, replace=False)] for x in (a, b)]

    def fits(x_list: list[np.ndarray], cell: float) -> bool:
        return max(_n_cells(x, origin, cell) for x in x_list) <= cells

    lo, hi = extent * 1e-6, extent * 1.01  # hi always fits (one cell per axis)
    for _ in range(40):
        if hi / lo < 1.03:
            break
        mid = float(np.sqrt(lo * hi))
        lo, hi = (lo, mid) if fits(sub, mid) else (mid, hi)
    while not fits([a, b], hi):
        hi *= 1.05
    return origin, hi


def _quantized_pair(a: np.ndarray, b: np.ndarray, cells: int, seed: int) -> tuple[Quantized, Quantized, float]:
    if len(a) <= cells and len(b) <= cells:
        # Already small: every point is its own "cell" (no quantisation error).
        return (
            Quantized(np.asarray(a, float), _uniform(len(a)), 0.0),
            Quantized(np.asarray(b, float), _uniform(len(b)), 0.0),
            0.0,
        )
    origin, cell = grid_cell_size(a, b, cells, seed)
    return quantize(a, origin, cell), quantize(b, origin, cell), cell


def emd_grid(a: np.ndarray, b: np.ndarray, cells: int = 4096, seed: int = 0) -> EmdResult:
    """EMD approximated by exact OT between shared-grid cell centroids, with a guaranteed bound.

    Args:
        a: (N, 3) points.
        b: (M, 3) points.
        cells: most occupied cells per cloud; time grows roughly as cells² to cells³.
        seed: seed of the subsamples used to pick the cell size.
    """
    qa, qb, cell = _quantized_pair(a, b, cells, seed)
    value = _emd_weighted(qa.weights, qb.weights, _cost_matrix(qa.centroids, qb.centroids))
    bound = qa.mean_error + qb.mean_error
    return EmdResult(value, "grid", bound, {"cells_a": len(qa.weights), "cells_b": len(qb.weights), "cell_size": cell})


def emd_sinkhorn(
    a: np.ndarray, b: np.ndarray, cells: int = 2048, reg: float = 0.01, max_iter: int = 5000, seed: int = 0
) -> EmdResult:
    """EMD approximated by entropic OT (POT, log-domain Sinkhorn) between shared-grid cell centroids.

    Args:
        a: (N, 3) points.
        b: (M, 3) points.
        cells: most occupied cells per cloud.
        reg: entropic regularisation as a fraction of the mean centroid-to-centroid distance;
            smaller is closer to exact but needs more iterations.
        max_iter: Sinkhorn iterations at most.
        seed: seed of the subsamples used to pick the cell size.

    The reported value is the transport cost of the entropic plan, which approaches the exact OT
    of the centroids from above as ``reg`` → 0. No error bound is claimed (the entropic bias is not
    bounded here); ``details["quantization_bound"]`` is the quantisation part alone.
    """
    import warnings

    import ot

    if not reg > 0:
        raise InputError(f"Sinkhorn regularisation must be > 0, got {reg}")
    qa, qb, cell = _quantized_pair(a, b, cells, seed)
    cost = _cost_matrix(qa.centroids, qb.centroids)
    epsilon = reg * float(cost.mean())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # The plain (kernel) iteration is ~8x faster than the log-domain one; it is safe while
        # exp(-cost / epsilon) stays far from float64 underflow.
        solver = "sinkhorn" if float(cost.max()) / epsilon < 600 else "sinkhorn_log"
        plan, log = ot.sinkhorn(
            qa.weights, qb.weights, cost, epsilon, method=solver, numItermax=max_iter, stopThr=1e-6, log=True
        )
    value = float(np.sum(plan * cost) / np.sum(plan))
    details = {
        "cells_a": len(qa.weights),
        "cells_b": len(qb.weights),
        "cell_size": cell,
        "reg": reg,
        "epsilon": epsilon,
        "solver": solver,
        "iterations": int(log.get("niter", max_iter)),
        "converged": not any("converge" in str(w.message).lower() for w in caught),
    }
    details["quantization_bound"] = qa.mean_error + qb.mean_error
    return EmdResult(value, "sinkhorn", None, details)


def sliced_projected(a: np.ndarray, b: np.ndarray, directions: np.ndarray) -> float:
    """Mean over ``directions`` of the 1-D EMD between equal-size projected clouds.

    With equal sizes and uniform weights the 1-D optimal plan matches the sorted projections in
    order, so each direction costs two sorts (POT's general quantile routine is the reference).

    Args:
        a: (N, 3) points.
        b: (N, 3) points.
        directions: (3, P) unit vectors.
    """
    total = 0.0
    for start in range(0, directions.shape[1], 16):  # bounded memory: (N, 16) projections at a time
        batch = directions[:, start : start + 16]
        total += float(np.abs(np.sort(a @ batch, axis=0) - np.sort(b @ batch, axis=0)).mean(axis=0).sum())
    return total / directions.shape[1]


def emd_sliced(
    a: np.ndarray, b: np.ndarray, projections: int = 200, max_points: int = 200_000, seed: int = 0
) -> EmdResult:
    """Sliced Wasserstein-1: mean 1-D EMD of the clouds projected on random directions.

    Not an estimate of the EMD (it is smaller: half of it for a pure translation in 3-D); use it to
    rank, not to report distances. Both clouds are randomly subsampled to the same size,
    min(N, M, ``max_points``).

    Args:
        a: (N, 3) points.
        b: (M, 3) points.
        projections: random directions.
        max_points: subsample each cloud to at most this many points.
        seed: seed of the directions and of the subsamples.
    """
    if projections < 1:
        raise InputError(f"sliced Wasserstein needs at least one projection, got {projections}")
    rng = np.random.default_rng(seed)
    n = min(len(a), len(b), max_points)
    a, b = (np.asarray(x if len(x) == n else x[rng.choice(len(x), n, replace=False)], dtype=np.float64) for x in (a, b))
    directions = rng.normal(size=(3, projections))
    directions /= np.linalg.norm(directions, axis=0, keepdims=True)
    value = sliced_projected(a, b, directions)
    return EmdResult(value, "sliced", None, {"projections": projections, "points": n})


def earth_movers_distance(
    a: np.ndarray,
    b: np.ndarray,
    method: str = "auto",
    exact_max_points: int = 3000,
    cells: int = 4096,
    sinkhorn_cells: int = 2048,
    sinkhorn_reg: float = 0.01,
    sinkhorn_max_iter: int = 5000,
    sliced_projections: int = 200,
    seed: int = 0,
) -> EmdResult:
    """EMD by the chosen method; ``auto`` is ``exact`` up to ``exact_max_points`` per cloud, else ``grid``.

    Args:
        a: (N, 3) points.
        b: (M, 3) points.
        method: one of ``EMD_METHODS``.
        exact_max_points: largest cloud ``auto`` solves exactly (``exact`` itself allows more).
        cells: most occupied grid cells per cloud for ``grid``.
        sinkhorn_cells, sinkhorn_reg, sinkhorn_max_iter: ``sinkhorn``'s cells, regularisation, iterations.
        sliced_projections: directions for ``sliced``.
        seed: seed of the subsamples and directions.
    """
    if method not in EMD_METHODS:
        raise InputError(f"unknown EMD method {method!r}; choose one of {', '.join(EMD_METHODS)}")
    if method == "auto":
        method = "exact" if max(len(a), len(b)) <= exact_max_points else "grid"
    if method == "exact":
        return emd_exact(a, b, max_points=max(exact_max_points, 5000))
    if method == "grid":
        return emd_grid(a, b, cells, seed)
    if method == "sinkhorn":
        return emd_sinkhorn(a, b, sinkhorn_cells, sinkhorn_reg, sinkhorn_max_iter, seed)
    return emd_sliced(a, b, sliced_projections, seed=seed)
