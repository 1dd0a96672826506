"""DBSCAN clustering of point positions (scikit-learn), memory-safe on millions of points.

scikit-learn's DBSCAN keeps every point's ε-neighbourhood in memory: N × k indices, which for a
dense 1 M-point cloud (k in the hundreds at ε = 2 cm) is several GB. ``dbscan`` estimates that
cost first; when points have many neighbours (the cloud is dense: exact DBSCAN is slow there and
gains nothing) or the cost would exceed ``memory_budget``, it runs the same DBSCAN on a voxel grid
instead: each occupied voxel becomes one sample at its points' centroid, weighted by how many
points it holds (scikit-learn's ``sample_weight``), and every point takes its voxel's label. With
voxels of ε / 4 the neighbour counts, and so the core points and clusters, change only within a
voxel's width of the ε boundary. ``dbscan_reference`` is the plain scikit-learn call.
"""

from __future__ import annotations

import numpy as np

from nerftwin.errors import InputError

NOISE = -1
"""Label of points in no cluster (scikit-learn's convention)."""

EXACT_MAX_NEIGHBOURS = 64
"""Above this mean ε-neighbour count, ``dbscan`` runs on ε/4 voxels: many times faster, same clusters."""

AUTO_OBJECT_FRACTION = 0.05
"""With ``min_object_points`` 0, a cluster smaller than this share of the largest is a fragment."""

_BYTES_PER_NEIGHBOUR = 16  # measured: ~18 B per neighbour at 200 k points (indices + distance buffers)
_BYTES_PER_POINT = 200  # one numpy index array object per point in scikit-learn's neighbourhoods


def _check(xyz: np.ndarray, eps: float, min_points: int) -> np.ndarray:
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise InputError(f"points must have shape (N, 3), got {xyz.shape}")
    if not np.isfinite(xyz).all():
        raise InputError("points contain NaN or infinite coordinates; remove them before clustering")
    if not eps > 0:
        raise InputError(f"DBSCAN eps must be positive (in the cloud's units, e.g. 0.02 m), got {eps}")
    if min_points < 1:
        raise InputError(f"DBSCAN min_points must be at least 1, got {min_points}")
    return xyz


def dbscan_reference(
    xyz: np.ndarray, eps: float, min_points: int, sample_weight: np.ndarray | None = None
) -> np.ndarray:
    """Plain scikit-learn DBSCAN (the reference; memory grows with N × neighbours).

    Args:
        xyz: (N, 3) positions.
        eps: neighbourhood radius ε.
        min_points: MinPts, counting the point itself (scikit-learn's ``min_samples``).
        sample_weight: (N,) optional weights (a point counts as that many points).

    Returns:
        (N,) int64 labels 0..K-1, ``NOISE`` (-1) for noise.
    """
    from sklearn.cluster import DBSCAN

    xyz = _check(xyz, eps, min_points)
    if len(xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    return (
        DBSCAN(eps=eps, min_samples=min_points, n_jobs=-1)
        .fit_predict(xyz, sample_weight=sample_weight)
        .astype(np.int64)
    )


def mean_neighbours(xyz: np.ndarray, radius: float, n_sample: int = 2000, seed: int = 0, tree=None) -> float:
    """Mean number of points within ``radius`` of a point (itself included), from a random sample."""
    from scipy.spatial import cKDTree

    if len(xyz) == 0:
        return 0.0
    tree = cKDTree(xyz) if tree is None else tree
    rng = np.random.default_rng(seed)
    sample = xyz[rng.choice(len(xyz), size=min(n_sample, len(xyz)), replace=False)]
    return float(np.mean(tree.query_ball_point(sample, radius, return_length=True)))


def voxel_downsample(xyz: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Group points by voxel.

    Args:
        xyz: (N, 3) positions.
        voxel: voxel edge length.

    Returns:
        centroids (V, 3), counts (V,) int64 and inverse (N,) int64 (voxel of each point).
    """
    cell = np.floor((xyz - xyz.min(axis=0)) / voxel).astype(np.int64)
    extent = cell.max(axis=0) + 1
    if np.all(extent < (1 << 21)):
        key = (cell[:, 0] << 42) | (cell[:, 1] << 21) | cell[:, 2]
        _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(cell, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    centroids = (
        np.stack([np.bincount(inverse, weights=xyz[:, i], minlength=len(counts)) for i in range(3)], axis=1)
        / counts[:, None]
    )
    return centroids, counts, inverse


def dbscan(
    xyz: np.ndarray, eps: float, min_points: int, voxel: float = 0.0, memory_budget: float = 5.0e8
) -> np.ndarray:
    """DBSCAN that stays fast and within a memory budget on dense clouds.

    Args:
        xyz: (N, 3) positions.
        eps: neighbourhood radius ε (the paper: 0.02 m).
        min_points: MinPts, the point itself included (the paper: 10).
        voxel: voxel edge for the downsampled run; 0 picks: exact scikit-learn DBSCAN when points
            have at most ``EXACT_MAX_NEIGHBOURS`` ε-neighbours on average and their neighbourhoods
            fit in ``memory_budget``, else voxels of ε/4 (coarser while still over the budget).
        memory_budget: bytes the neighbourhoods may take.

    Returns:
        (N,) int64 labels 0..K-1, ``NOISE`` (-1) for noise.
    """
    from scipy.spatial import cKDTree

    xyz = _check(xyz, eps, min_points)
    if voxel < 0:
        raise InputError(f"voxel must be positive, or 0 to choose it, got {voxel}")
    if len(xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    if voxel == 0:
        k = mean_neighbours(xyz, eps)
        if k <= EXACT_MAX_NEIGHBOURS and _neighbourhood_bytes(len(xyz), k) <= memory_budget:
            return dbscan_reference(xyz, eps, min_points)
        for ratio in (4.0, 3.0, 2.0, 1.5, 1.0):
            centroids, counts, inverse = voxel_downsample(xyz, eps / ratio)
            if (
                _neighbourhood_bytes(len(centroids), mean_neighbours(centroids, eps, tree=cKDTree(centroids)))
                <= memory_budget
            ):
                break
    else:
        centroids, counts, inverse = voxel_downsample(xyz, voxel)
    return dbscan_reference(centroids, eps, min_points, sample_weight=counts)[inverse]


def smooth_positions(xyz: np.ndarray, neighbours: int) -> np.ndarray:
    """Each point moved to the mean of its ``neighbours`` nearest points (itself included).

    Surface noise σ brings two surfaces a gap g apart to within about g − 7σ of each other
    somewhere along them (the tails of thousands of points), and one pair of core points nearer than
    ε joins two parts in DBSCAN. The mean of k neighbours has about σ / √k of noise across the
    surface, and pulls curved surfaces and edges slightly inwards: gaps only widen.

    Args:
        xyz: (N, 3) positions.
        neighbours: k; 1 or less returns the positions unchanged.

    Returns:
        (N, 3) float64 smoothed positions.
    """
    from scipy.spatial import cKDTree

    xyz = np.asarray(xyz, dtype=np.float64)
    k = int(min(neighbours, len(xyz)))
    if k <= 1:
        return xyz.copy()
    _, index = cKDTree(xyz).query(xyz, k=k, workers=-1)
    return xyz[index].mean(axis=1)


def _neighbourhood_bytes(n: int, mean_k: float) -> float:
    return n * (_BYTES_PER_POINT + _BYTES_PER_NEIGHBOUR * mean_k)


def local_outliers(xyz: np.ndarray, neighbours: int = 10, factor: float = 2.0) -> np.ndarray:
    """Isolated points next to dense surfaces: the bridges that make DBSCAN merge two objects.

    A lone floater in the gap between two objects has MinPts neighbours within ε on both sides,
    so DBSCAN makes it a core point and joins the objects through it. Its Local Outlier Factor
    (scikit-learn: its k-neighbourhood is far sparser than its neighbours' own) is high, while
    points on a surface, its edges included, stay near 1.

    Args:
        xyz: (N, 3) positions.
        neighbours: k of the Local Outlier Factor.
        factor: LOF above which a point is an outlier; 0 disables the test.

    Returns:
        (N,) bool, True for outliers.
    """
    from sklearn.neighbors import LocalOutlierFactor

    xyz = np.asarray(xyz, dtype=np.float64)
    if neighbours < 1:
        raise InputError(f"the outlier test needs at least 1 neighbour, got {neighbours}")
    if factor < 0:
        raise InputError(f"the outlier factor must be positive, or 0 to disable the test, got {factor}")
    if factor == 0 or len(xyz) <= neighbours:
        return np.zeros(len(xyz), dtype=bool)
    lof = LocalOutlierFactor(n_neighbors=neighbours, n_jobs=-1).fit(xyz)
    return -lof.negative_outlier_factor_ > factor


def cluster_sizes(labels: np.ndarray) -> np.ndarray:
    """(K,) number of points of each cluster 0..K-1 (noise not counted)."""
    labels = np.asarray(labels)
    return np.bincount(labels[labels >= 0], minlength=int(labels.max(initial=-1)) + 1)


def object_threshold(sizes: np.ndarray, min_object_points: int = 0) -> int:
    """Smallest cluster size that is an object: ``min_object_points``, or 5 % of the largest when 0."""
    if min_object_points > 0:
        return int(min_object_points)
    return max(1, int(np.ceil(AUTO_OBJECT_FRACTION * sizes.max()))) if len(sizes) else 1


def select_objects(labels: np.ndarray, min_object_points: int = 0, objects: str | int = "all") -> np.ndarray:
    """Turn clusters into objects: drop small fragments, order by size, keep some or all.

    Args:
        labels: (N,) cluster labels, ``NOISE`` for noise.
        min_object_points: smallest cluster that is an object; 0 means 5 % of the largest cluster.
        objects: ``"all"`` (every cluster big enough), ``"largest"`` (the paper's rule: one object)
            or a number N (the N largest).

    Returns:
        (N,) int64 object index per point, 0 the largest object, ``NOISE`` for everything else.
    """
    if min_object_points < 0:
        raise InputError(f"min_object_points must be 0 (automatic) or positive, got {min_object_points}")
    count = _object_count(objects)
    sizes = cluster_sizes(labels)
    out = np.full(len(labels), NOISE, dtype=np.int64)
    if len(sizes) == 0:
        return out
    threshold = object_threshold(sizes, min_object_points)
    order = [int(k) for k in np.argsort(-sizes, kind="stable") if sizes[k] >= threshold]
    if count is not None:
        order = order[:count]
    remap = np.full(len(sizes), NOISE, dtype=np.int64)
    remap[order] = np.arange(len(order))
    inside = labels >= 0
    out[inside] = remap[labels[inside]]
    return out


def _object_count(objects: str | int) -> int | None:
    if isinstance(objects, str):
        text = objects.strip().lower()
        if text == "all":
            return None
        if text == "largest":
            return 1
        if not text.isdigit():
            raise InputError(f"objects must be 'all', 'largest' or a positive number, got {objects!r}")
        objects = int(text)
    if int(objects) < 1:
        raise InputError(f"objects must be 'all', 'largest' or a positive number, got {objects!r}")
    return int(objects)


def neighbour_distance(xyz: np.ndarray, k: int, max_samples: int = 20_000, seed: int = 0) -> float:
    """Median radius within which a point of ``xyz`` (N, 3) has ``k`` points, itself included (as
    DBSCAN's MinPts counts it), over a random sample of at most ``max_samples`` points."""
    from scipy.spatial import cKDTree

    xyz = np.asarray(xyz, dtype=np.float64)
    rng = np.random.default_rng(seed)
    sample = xyz if len(xyz) <= max_samples else xyz[rng.choice(len(xyz), size=max_samples, replace=False)]
    k = int(min(max(k, 2), len(xyz)))
    distances, _ = cKDTree(xyz).query(sample, k=k, workers=-1)
    return float(np.median(distances[:, k - 1]))
