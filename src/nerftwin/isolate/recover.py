"""Bring back object points that the colour filter or the clustering dropped (the paper's §4.2.3).

The paper's rule (``recover_radius``): every point within τ of a kept object point is re-added.
Where an object stands on the green floor or leans on the green wall, that rule also re-adds a
τ-wide ring of floor and wall. The default (``recover_off_planes``) first fits the backdrop's
planes to the backdrop-coloured points by RANSAC (scikit-image), and never re-adds a point lying on
one of them: a green stripe on an object is recovered, the floor it stands on is not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerftwin.errors import InputError
from nerftwin.isolate.cluster import NOISE, neighbour_distance


@dataclass(frozen=True)
class Plane:
    """A backdrop plane ``normal · x + offset = 0``.

    Attributes:
        normal: (3,) unit normal.
        offset: signed offset.
        band: half-thickness: points closer than this lie on the plane.
        n_inliers: sample points that supported it.
    """

    normal: tuple[float, float, float]
    offset: float
    band: float
    n_inliers: int
    sigma: float = 0.0
    """Robust standard deviation of the inliers' distances (the backdrop's own noise)."""

    def distance(self, xyz: np.ndarray) -> np.ndarray:
        """(N,) unsigned distance of points (N, 3) to the plane."""
        return np.abs(np.asarray(xyz, dtype=np.float64) @ np.asarray(self.normal) + self.offset)

    def to_json(self) -> dict:
        return {
            "normal": list(self.normal),
            "offset": self.offset,
            "band": self.band,
            "sigma": self.sigma,
            "n_inliers": self.n_inliers,
        }


class _PlaneModel:
    """A plane for ``skimage.measure.ransac``: least-squares fit by SVD, residual = distance."""

    def __init__(self, normal: np.ndarray | None = None, offset: float = 0.0) -> None:
        self.normal = normal
        self.offset = offset

    @classmethod
    def from_estimate(cls, data: np.ndarray) -> "_PlaneModel":
        model = cls()
        model.estimate(data)
        return model

    def estimate(self, data: np.ndarray) -> bool:
        centre = data.mean(axis=0)
        _, sing, vt = np.linalg.svd(data - centre, full_matrices=False)
        if len(sing) < 2 or sing[1] <= 1e-9 * max(sing[0], 1e-300):  # collinear sample
            self.normal = None
            return False
        self.normal = vt[-1]
        self.offset = float(-self.normal @ centre)
        return True

    def __bool__(self) -> bool:
        return self.normal is not None

    def residuals(self, data: np.ndarray) -> np.ndarray:
        return np.abs(data @ self.normal + self.offset)


LAYER_COS = float(np.cos(np.deg2rad(10.0)))
"""Two planes whose normals are within 10° are parallel (a layer test)."""
LAYER_SPREAD = 0.5
"""A layer covers at least this share of the earlier plane's extent."""
LAYER_GAP = 3.0
"""A parallel plane within this many RANSAC thresholds of an earlier one is a layer of it."""


def fit_backdrop_planes(
    xyz: np.ndarray,
    threshold: float,
    max_planes: int = 4,
    min_fraction: float = 0.05,
    max_samples: int = 50_000,
    seed: int = 0,
) -> list[Plane]:
    """Fit the backdrop's planes (floor, walls) to backdrop-coloured points, largest first.

    Sequential RANSAC on a random sample of at most ``max_samples`` points: fit the plane with the
    most inliers within ``threshold``, refit it by least squares to them, take them out, repeat
    while a plane still holds ``min_fraction`` of the sample. A plane parallel to an earlier one
    (normals within 10°) and within ``LAYER_GAP`` thresholds of it is another layer of the same
    surface (a reconstructed floor is thicker than the threshold): its inliers join the earlier
    plane's, which is refitted, instead of adding a band above the first. A plane's ``band`` is 4
    robust standard deviations (1.4826 × MAD) of its inliers' distances, at most ``threshold``.

    Args:
        xyz: (N, 3) positions of the backdrop-coloured points.
        threshold: RANSAC inlier distance.
        max_planes: most planes to fit.
        min_fraction: smallest share of the points a plane must hold.
        max_samples: sample size for the fit.
        seed: random seed.

    Returns:
        The planes (possibly none: a curved or absent backdrop).
    """
    from skimage.measure import ransac

    if not threshold > 0:
        raise InputError(f"the plane threshold must be positive, got {threshold}")
    xyz = np.asarray(xyz, dtype=np.float64)
    rng = np.random.default_rng(seed)
    if len(xyz) > max_samples:
        xyz = xyz[rng.choice(len(xyz), size=max_samples, replace=False)]
    need = max(3, int(np.ceil(min_fraction * len(xyz))))
    members: list[np.ndarray] = []  # inlier points per plane
    fits: list[_PlaneModel] = []
    rest = xyz
    for _ in range(4 * max_planes):  # layers merged into earlier planes do not count against max_planes
        if len(fits) >= max_planes or len(rest) < need:
            break
        model, inliers = ransac(
            rest,
            _PlaneModel,
            min_samples=3,
            residual_threshold=threshold,
            max_trials=500,
            stop_probability=0.999,
            rng=rng,
        )
        if not model or inliers is None or inliers.sum() < need:
            break
        refit = _PlaneModel()
        if not refit.estimate(rest[inliers]):
            break
        layer_of = _layer_of(refit, rest[inliers], fits, threshold, members)
        if layer_of is None:
            members.append(rest[inliers])
            fits.append(refit)
        else:
            members[layer_of] = np.concatenate([members[layer_of], rest[inliers]])
            fits[layer_of].estimate(members[layer_of])
        rest = rest[~inliers]
    planes = []
    for fit, points in zip(fits, members):
        signed = points @ fit.normal + fit.offset
        sigma = 1.4826 * float(np.median(np.abs(signed - np.median(signed))))
        band = float(min(threshold, 4.0 * sigma))
        planes.append(Plane(tuple(float(x) for x in fit.normal), fit.offset, band, int(len(points)), sigma))  # type: ignore[arg-type]
    return sorted(planes, key=lambda plane: -plane.n_inliers)  # merged layers can make a later plane the largest


def _layer_of(
    plane: "_PlaneModel", inliers: np.ndarray, earlier: list["_PlaneModel"], threshold: float, members: list[np.ndarray]
) -> int | None:
    """Index of the earlier plane that ``plane`` (fitted to ``inliers`` (K, 3)) is a parallel layer of, or None.

    A layer is parallel, near, and spread as widely as the earlier plane's points ``members``: the
    upper skin of a thick reconstructed floor is, a turntable's top 2 cm above the floor is not.
    """
    for k, other in enumerate(earlier):
        if (
            abs(float(plane.normal @ other.normal)) >= LAYER_COS
            and float(np.median(other.residuals(inliers))) <= LAYER_GAP * threshold
        ):
            if _spread(inliers, other.normal) >= LAYER_SPREAD * _spread(members[k], other.normal):
                return k
    return None


def _spread(points: np.ndarray, normal: np.ndarray) -> float:
    """Area of the 2–98 % extent of ``points`` (K, 3) along a plane with ``normal``."""
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    along = points @ np.stack([u, np.cross(normal, u)], axis=1)
    lo, hi = np.percentile(along, [2.0, 98.0], axis=0)
    return float(np.prod(hi - lo))


def on_planes(xyz: np.ndarray, planes: list[Plane]) -> np.ndarray:
    """(N,) bool: the point lies within the band of at least one plane."""
    out = np.zeros(len(xyz), dtype=bool)
    for plane in planes:
        out |= plane.distance(xyz) <= plane.band
    return out


def recover_radius(
    xyz: np.ndarray,
    objects: np.ndarray,
    tau: float,
    candidates: np.ndarray | None = None,
    steps: int = 1,
    frontier: np.ndarray | None = None,
    spreads: np.ndarray | None = None,
) -> np.ndarray:
    """The paper's KD-tree rule: re-add points within τ of an object, to the nearest object.

    Args:
        xyz: (N, 3) positions of the whole cloud.
        objects: (N,) object index per point, ``NOISE`` (-1) for points in none.
        tau: recovery radius τ (the paper: 0.02 m).
        candidates: (N,) bool, the points that may be re-added (default: every point in no object).
        steps: rounds; each round also grows from the points the last one re-added (0: until none is).
        frontier: (M,) int indices of the object points to grow from first (default: all of them).
        spreads: (N,) bool, which re-added points the next round grows from (default: all).

    Returns:
        (N,) int64 object index per point, with recovered points assigned.
    """
    from scipy.spatial import cKDTree

    if not tau > 0:
        raise InputError(f"the recovery radius tau must be positive, got {tau}")
    if steps < 0:
        raise InputError(f"recovery steps must be 0 (until nothing changes) or positive, got {steps}")
    xyz = np.asarray(xyz, dtype=np.float64)
    out = np.asarray(objects, dtype=np.int64).copy()
    free = out == NOISE if candidates is None else (np.asarray(candidates, dtype=bool) & (out == NOISE))
    frontier = np.flatnonzero(out != NOISE) if frontier is None else np.asarray(frontier, dtype=np.int64)
    frontier = frontier[out[frontier] != NOISE]
    done = 0
    while len(frontier) and free.any() and (steps == 0 or done < steps):
        seeds = xyz[frontier]
        lo, hi = seeds.min(axis=0) - tau, seeds.max(axis=0) + tau
        near_box = np.flatnonzero(free & np.all((xyz >= lo) & (xyz <= hi), axis=1))
        if len(near_box) == 0:
            break
        dist, nearest = cKDTree(seeds).query(xyz[near_box], k=1, distance_upper_bound=tau)
        hit = np.isfinite(dist)
        added = near_box[hit]
        out[added] = out[frontier[nearest[hit]]]
        free[added] = False
        frontier = added if spreads is None else added[np.asarray(spreads, dtype=bool)[added]]
        done += 1
    return out


OUTLIER_REACH_SPACINGS = 2.0
"""A local outlier comes back to an object only within this many point spacings of its clustered points."""


def recover_outliers(xyz: np.ndarray, objects: np.ndarray, outliers: np.ndarray, tau: float) -> np.ndarray:
    """Re-add the local outliers (kept out of DBSCAN by the LOF test) that lie on an object's surface.

    The radius rule would re-add every one within τ: most are floaters in the air beside a part (on
    seeds 9000–9029 of ``isolate_quality.py``, 792 of 869 recovered outliers were floaters). A part's own
    outliers (a thin rod's tip, an edge of a sparse cloud) lie within a point spacing or two of its
    other points, floaters rarely do: an outlier comes back only within ``OUTLIER_REACH_SPACINGS``
    spacings (median nearest-neighbour distance of the objects' points), at most τ, of an object's
    point that is no outlier.

    Args:
        xyz: (N, 3) positions.
        objects: (N,) object index per point, ``NOISE`` for none.
        outliers: (N,) bool, the candidates (local outliers that may come back).
        tau: recovery radius τ, the reach's upper bound.

    Returns:
        (N,) int64 object index per point.
    """
    out = np.asarray(objects, dtype=np.int64).copy()
    outliers = np.asarray(outliers, dtype=bool)
    owned = np.flatnonzero((out != NOISE) & ~outliers)
    if len(owned) < 2 or not (outliers & (out == NOISE)).any():
        return out
    xyz = np.asarray(xyz, dtype=np.float64)
    reach = min(tau, OUTLIER_REACH_SPACINGS * neighbour_distance(xyz[owned], 2))
    return recover_radius(xyz, out, reach, candidates=outliers, steps=1, frontier=owned)


def recover_off_planes(
    xyz: np.ndarray, objects: np.ndarray, tau: float, planes: list[Plane], steps: int = 1
) -> np.ndarray:
    """Recovery that spares the backdrop: the radius rule, but no point on a backdrop plane.

    Args:
        xyz: (N, 3) positions of the whole cloud.
        objects: (N,) object index per point, ``NOISE`` for points in none.
        tau: recovery radius τ.
        planes: the backdrop's planes (``fit_backdrop_planes``).
        steps: rounds of growth (0: until nothing is added).

    Returns:
        (N,) int64 object index per point, with recovered points assigned.
    """
    return recover_radius(xyz, objects, tau, candidates=~on_planes(xyz, planes), steps=steps)


@dataclass(frozen=True)
class Rejoin:
    """Clusters found to be one object: connected through recovered backdrop-coloured points.

    Attributes:
        clusters: the clusters' indices (their order by size, largest first, before the join).
        n_points: points of each cluster, in the same order (recovered points included).
        n_linking: recovered points in the dense chains that connect them.
        object: see below.
    """

    clusters: tuple[int, ...]
    n_points: tuple[int, ...]
    n_linking: int
    object: int | None = None
    """The object it became (``select_objects``' final numbering); None while unknown or when it is none."""

    def to_json(self) -> dict:
        return {
            "clusters": list(self.clusters),
            "n_points": list(self.n_points),
            "n_linking": self.n_linking,
            "object": self.object,
        }


CHAIN_STEPS = 3
"""Rounds the recovery goes on across a stripe (τ each): a stripe crossed from one side may be 4τ
wide, 8τ from both; a backdrop surface off the fitted planes (an unfitted wall, a thick floor's
upper layer) is never crawled over further."""


def chain_recover(
    xyz: np.ndarray, objects: np.ndarray, tau: float, candidates: np.ndarray, chain: np.ndarray, recovered: np.ndarray
) -> np.ndarray:
    """Grow the recovery on across backdrop-coloured bands wider than 2τ.

    From the recovered points of the ``chain`` kind (backdrop-coloured, off the planes), for
    ``CHAIN_STEPS`` rounds: every candidate point within τ is re-added to the nearest object, and
    the chain goes on only from the re-added ``chain`` points. A stripe is crossed, and the part's
    own colour beyond it is reached; nothing grows on from a point of the part's own colour (the
    one τ step of the paper stays the only step there).

    Args:
        xyz: (N, 3) positions.
        objects: (N,) object index per point after the first recovery, ``NOISE`` for none.
        tau: recovery radius τ.
        candidates: (N,) bool, points that may be re-added (off the backdrop planes).
        chain: (N,) bool, points the growth may continue from (backdrop-coloured candidates).
        recovered: (N,) bool, points the first recovery re-added.

    Returns:
        (N,) int64 object index per point.
    """
    start = np.flatnonzero(recovered & chain & (np.asarray(objects) != NOISE))
    if len(start) == 0:
        return np.asarray(objects, dtype=np.int64).copy()
    return recover_radius(xyz, objects, tau, candidates=candidates, steps=CHAIN_STEPS, frontier=start, spreads=chain)


def painted_anchors(
    xyz: np.ndarray,
    labels: np.ndarray,
    anchors: np.ndarray,
    painted: np.ndarray,
    eps: float,
    min_points: int,
    tau: float,
    threshold: int,
) -> np.ndarray:
    """Make objects of the fragments of a part painted mostly in the backdrop's colour.

    Stripes over most of a part leave only fragments of its own colour, each smaller than the
    object threshold (5 % of the largest cluster), which then never grow by recovery. DBSCAN (ε,
    MinPts) over the backdrop-coloured points off the planes (``painted``) finds the part's painted
    surface whole. Fragments within τ of one such surface that no object touches are anchors when
    the surface and they hold at least ``threshold`` points together and the surface holds no more
    points than the largest cluster (an unfitted wall or a thick floor's upper layer outweighs any
    part).

    Args:
        xyz: (N, 3) positions.
        labels: (N,) cluster per point, ``NOISE`` for none.
        anchors: (K,) bool per cluster, the clusters that are objects already.
        painted: (N,) bool, backdrop-coloured points off the planes.
        eps: DBSCAN ε as used.
        min_points: DBSCAN MinPts.
        tau: recovery radius τ.
        threshold: smallest object.

    Returns:
        (K,) bool, the anchors with the promoted fragments added.
    """
    from scipy.spatial import cKDTree

    from nerftwin.isolate.cluster import dbscan

    anchors = np.asarray(anchors, dtype=bool).copy()
    labels = np.asarray(labels)
    idx = np.flatnonzero(np.asarray(painted, dtype=bool) & (labels == NOISE))
    clustered = np.flatnonzero(labels != NOISE)
    if len(idx) < min_points or anchors.all() or len(clustered) == 0:
        return anchors
    xyz = np.asarray(xyz, dtype=np.float64)
    surfaces = dbscan(xyz[idx], eps, min_points)
    sizes = np.bincount(labels[clustered], minlength=len(anchors))
    # every (surface, cluster) pair within τ of each other
    near = cKDTree(xyz[clustered]).query_ball_point(xyz[idx[surfaces != NOISE]], r=tau)
    touching: dict[int, set[int]] = {}
    for surface, hits in zip(surfaces[surfaces != NOISE], near):
        if hits:
            touching.setdefault(int(surface), set()).update(int(c) for c in np.unique(labels[clustered[hits]]))
    surface_sizes = np.bincount(surfaces[surfaces != NOISE])
    for surface, clusters in touching.items():
        members = np.array(sorted(clusters))
        if anchors[members].any() or surface_sizes[surface] > sizes.max():
            continue
        if surface_sizes[surface] + sizes[members].sum() >= threshold:
            anchors[members] = True
    return anchors


def absorb_painted(
    xyz: np.ndarray, objects: np.ndarray, painted: np.ndarray, eps: float, min_points: int
) -> np.ndarray:
    """Give an object the rest of a backdrop-coloured surface that its recovery reached.

    A stripe at 45° across a thin bar, or a bar's painted end, can run further than the chain's
    ``CHAIN_STEPS`` rounds reach. DBSCAN (ε, MinPts) over the backdrop-coloured points off the
    planes (``painted``) finds each such surface whole; one that holds recovered points of exactly
    one object, and fewer points in all than that object has, is that object's. A backdrop patch
    off the fitted planes that touches several parts, or outweighs the part it touches (an
    unfitted wall, a thick floor's upper layer), is left alone.

    Args:
        xyz: (N, 3) positions.
        objects: (N,) object index per point after recovery, ``NOISE`` for none.
        painted: (N,) bool, backdrop-coloured points that may be re-added (off the planes).
        eps: DBSCAN ε as used.
        min_points: DBSCAN MinPts.

    Returns:
        (N,) int64 object index per point.
    """
    from nerftwin.isolate.cluster import dbscan

    out = np.asarray(objects, dtype=np.int64).copy()
    idx = np.flatnonzero(np.asarray(painted, dtype=bool))
    if len(idx) < min_points or not (out[idx] != NOISE).any():
        return out
    labels = dbscan(np.asarray(xyz, dtype=np.float64)[idx], eps, min_points)
    sizes = np.bincount(out[out != NOISE])
    for label in np.unique(labels[labels != NOISE]):
        members = idx[labels == label]
        owners = np.unique(out[members][out[members] != NOISE])
        if len(owners) == 1 and (out[members] == NOISE).any() and len(members) < sizes[owners[0]]:
            out[members[out[members] == NOISE]] = owners[0]
    return out


FOOT_SIGMAS = 2.0
"""A band point higher than this many of the backdrop's noise σ, beside a part, is the part's foot."""

FOOT_REACH_SIGMAS = 3.0
"""How far (in σ, or two point spacings where the cloud is sparser) a foot lies from the part above it, along the
plane."""

FOOT_NEIGHBOURS = 8
"""Band points around a foot whose mean height says whether a backdrop-coloured surface stands there."""

FOOT_RAISED_SIGMAS = 1.0
"""Mean height (in σ) of a foot's ``FOOT_NEIGHBOURS`` over which they are a surface rising from the floor."""


def recover_feet(
    xyz: np.ndarray,
    objects: np.ndarray,
    planes: list[Plane],
    candidates: np.ndarray,
    tau: float,
    painted: np.ndarray | None = None,
) -> np.ndarray:
    """Bring back the foot of a part, inside a backdrop plane's band.

    Where a backdrop-coloured stripe runs down to the floor, its last few millimetres lie within
    the floor's band (4 σ of the floor's noise) and look like floor. A band point is the part's
    foot when it stands higher than ``FOOT_SIGMAS`` σ over the plane, on the part's side, and lies,
    along the plane, within ``FOOT_REACH_SIGMAS`` σ (at least two point spacings) of one of the
    part's points just above the band (within τ of it): a wall's foot stands under the wall. The
    floor's own points rarely stand that high (2.3 % of them), and only those right beside a part
    are reached. With ``painted`` given, a foot also needs a painted surface there: a recovered
    backdrop-coloured point of the same part within τ, or band neighbours (``FOOT_NEIGHBOURS``)
    standing on average more than ``FOOT_RAISED_SIGMAS`` σ high (a stripe that lies wholly in the
    band); beside a part of its own colour all over, a raised floor point is noise. What stays
    ambiguous is the part's backdrop-coloured surface within 2 σ of the floor.

    Args:
        xyz: (N, 3) positions.
        objects: (N,) object index per point, ``NOISE`` for none.
        planes: the backdrop's planes.
        candidates: (N,) bool, points in a band that may be re-added (backdrop-coloured, in no object).
        tau: recovery radius τ.
        painted: (N,) bool, backdrop-coloured points (None: no painted-surface test).

    Returns:
        (N,) int64 object index per point.
    """
    from scipy.spatial import cKDTree

    xyz = np.asarray(xyz, dtype=np.float64)
    out = np.asarray(objects, dtype=np.int64).copy()
    candidates = np.asarray(candidates, dtype=bool)
    free = candidates & (out == NOISE)
    owned = out != NOISE
    if owned.sum() < 2 or not free.any():
        return out
    spacing = neighbour_distance(xyz[owned], 2)  # median distance to the nearest other part point
    mine = np.flatnonzero(owned & painted) if painted is not None else np.zeros(0, dtype=np.int64)
    for plane in planes:
        normal = np.asarray(plane.normal, dtype=np.float64)
        height = xyz @ normal + plane.offset
        along = xyz - height[:, None] * normal  # projected onto the plane
        above = np.flatnonzero(owned & (np.abs(height) > plane.band) & (np.abs(height) <= plane.band + tau))
        feet = np.flatnonzero(free & (np.abs(height) <= plane.band) & (np.abs(height) > FOOT_SIGMAS * plane.sigma))
        if len(above) == 0 or len(feet) == 0:
            continue
        reach = min(tau, max(FOOT_REACH_SIGMAS * plane.sigma, 2.0 * spacing))
        dist, nearest = cKDTree(along[above]).query(along[feet], k=1, distance_upper_bound=reach)
        near = np.isfinite(dist)
        feet, nearest = feet[near], above[nearest[near]]
        side = np.sign(height[nearest])
        take = np.sign(height[feet]) == side
        if painted is not None and len(feet):
            take &= _painted_there(xyz, height, feet, out[nearest], side, candidates, mine, out, plane, tau)
        out[feet[take]] = out[nearest[take]]
        free[feet[take]] = False
    return out


def _painted_there(
    xyz: np.ndarray,
    height: np.ndarray,
    feet: np.ndarray,
    owner: np.ndarray,
    side: np.ndarray,
    candidates: np.ndarray,
    mine: np.ndarray,
    objects: np.ndarray,
    plane: Plane,
    tau: float,
) -> np.ndarray:
    """(F,) bool: a painted surface stands at each foot ``feet`` (F,) of part ``owner`` (F,) (see
    ``recover_feet``); ``side`` (F,) is the part's side of the plane, ``mine`` the recovered painted points."""
    from scipy.spatial import cKDTree

    there = np.zeros(len(feet), dtype=bool)
    if len(mine):
        dist, index = cKDTree(xyz[mine]).query(xyz[feet], k=1, distance_upper_bound=tau)
        hit = np.isfinite(dist)
        there[hit] = objects[mine[index[hit]]] == owner[hit]
    pool = np.flatnonzero(candidates & (np.abs(height) <= plane.band))  # the band's backdrop-coloured points
    k = min(FOOT_NEIGHBOURS, len(pool))
    _, index = cKDTree(xyz[pool]).query(xyz[feet], k=k)
    local = (height[pool][index.reshape(len(feet), k)] * side[:, None]).mean(axis=1)
    return there | (local > FOOT_RAISED_SIGMAS * plane.sigma)


REJOIN_EDGE_POINTS = 3
"""Points of a cluster within ε of a stripe that make it an edge of the cut: one or two floaters are none."""


def rejoin_objects(
    xyz: np.ndarray,
    objects: np.ndarray,
    linking: np.ndarray,
    clustered: np.ndarray,
    eps: float,
    min_points: int,
    outlier_neighbours: int = 10,
    outlier_factor: float = 2.0,
    place: np.ndarray | None = None,
    anchors: np.ndarray | None = None,
) -> tuple[np.ndarray, list[Rejoin]]:
    """Make one object of the clusters that recovered points connect.

    A backdrop-coloured stripe cuts a part in two clusters (or more, and pieces too small to count
    alone); recovery puts the stripe back, part to each. Clusters are one when DBSCAN (same ε and
    MinPts), run on their points and the recovered stripe points together, connects them through
    the stripe: as if it had had the part's colour. DBSCAN runs only where it can change
    something, on the points within 2ε of a linking point (the core test of every point within ε
    of one is then exact). Parts with a real gap wider than ε stay apart, since no dense chain of
    points crosses it; a lone floater in the gap, which DBSCAN would make a core point from the
    surfaces on both sides, is kept out of the chain by the Local Outlier Factor test that kept
    it out of the first DBSCAN. A cluster takes part in a connection only where at least
    ``REJOIN_EDGE_POINTS`` of its points lie within ε of a linking point: a floater the first DBSCAN
    gave one part, within ε of another part's stripe, is no edge of a cut.

    Args:
        xyz: (N, 3) positions.
        objects: (N,) cluster index per point after recovery (every cluster, largest first),
            ``NOISE`` for none.
        linking: (N,) bool, recovered points that may link clusters (the backdrop-coloured ones).
        clustered: (N,) bool, the points the first DBSCAN put in a cluster (the other recovered
            points, floaters among them, take no part).
        eps: DBSCAN ε as used.
        min_points: DBSCAN MinPts.
        outlier_neighbours: k of the Local Outlier Factor.
        outlier_factor: LOF above which a linking point links nothing; 0 = off.
        place: (N, 3) where each point is clustered (the first DBSCAN's smoothed positions);
            None = ``xyz``. The outlier test always looks at ``xyz``.
        anchors: (K,) bool per cluster index, the clusters big enough to be objects: a join must
            hold one (pieces of backdrop-coloured haze linked by the backdrop itself are no object);
            None = every cluster.

    Returns:
        (N,) int64 cluster index per point (joined clusters take the smallest index among them:
        the largest) and the joins made.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    from nerftwin.isolate.cluster import dbscan, local_outliers

    objects = np.asarray(objects, dtype=np.int64)
    chain = np.flatnonzero(np.asarray(linking, dtype=bool) & (objects != NOISE))
    n_objects = int(objects.max(initial=-1)) + 1
    if len(chain) == 0 or n_objects < 2:
        return objects.copy(), []
    place = np.asarray(xyz if place is None else place, dtype=np.float64)
    others = np.flatnonzero((objects != NOISE) & np.asarray(clustered, dtype=bool) & ~np.asarray(linking, dtype=bool))
    near = cKDTree(place[chain]).query(place[others], k=1, distance_upper_bound=2.0 * eps)[0]
    zone = np.concatenate([chain, others[np.isfinite(near)]])
    lone = local_outliers(xyz[zone], outlier_neighbours, outlier_factor)
    lone[len(chain) :] = False
    chain, zone = chain[~lone[: len(chain)]], zone[~lone]
    labels = dbscan(place[zone], eps, min_points)
    # A graph over objects 0..K-1 and zone components K..: object k -- component c when a point of
    # k that is not a linking point lies in c, and c holds a linking point.
    is_chain = np.arange(len(zone)) < len(chain)
    linked = np.zeros(int(labels.max(initial=-1)) + 1, dtype=bool)
    linked[labels[is_chain & (labels != NOISE)]] = True
    members = ~is_chain & (labels != NOISE)
    members[members] = linked[labels[members]]
    # An object takes part in a component only where at least REJOIN_EDGE_POINTS of its points touch the stripe
    # (within ε of a linking point): a cut stripe meets the part's own colour along a whole edge, a floater that
    # DBSCAN gave a part does not make an edge.
    touching = np.isfinite(cKDTree(place[chain]).query(place[zone[members]], k=1, distance_upper_bound=eps)[0])
    pairs, counts = np.unique(
        np.c_[objects[zone[members]][touching], labels[members][touching]], axis=0, return_counts=True
    )
    pairs = pairs[counts >= REJOIN_EDGE_POINTS]
    rows, cols = pairs[:, 0], n_objects + pairs[:, 1]
    n_nodes = n_objects + len(linked)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_nodes, n_nodes))
    _, group = connected_components(graph, directed=False)
    sizes = np.bincount(objects[objects != NOISE], minlength=n_objects)
    target = np.arange(n_objects)
    joins: list[Rejoin] = []
    for g in np.unique(group[:n_objects]):
        ids = np.flatnonzero(group[:n_objects] == g)
        if len(ids) < 2 or (anchors is not None and not np.asarray(anchors, dtype=bool)[ids].any()):
            continue
        target[ids] = ids.min()
        in_chain = np.isin(labels[: len(chain)], np.flatnonzero(group[n_objects:] == g))
        joins.append(Rejoin(tuple(int(i) for i in ids), tuple(int(sizes[i]) for i in ids), int(in_chain.sum())))
    out = objects.copy()
    out[objects != NOISE] = target[objects[objects != NOISE]]
    return out, joins
