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
from nerftwin.isolate.cluster import NOISE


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

    def distance(self, xyz: np.ndarray) -> np.ndarray:
        """(N,) unsigned distance of points (N, 3) to the plane."""
        return np.abs(np.asarray(xyz, dtype=np.float64) @ np.asarray(self.normal) + self.offset)

    def to_json(self) -> dict:
        return {"normal": list(self.normal), "offset": self.offset, "band": self.band, "n_inliers": self.n_inliers}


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
        model, inliers = ransac(rest, _PlaneModel, min_samples=3, residual_threshold=threshold, max_trials=500, stop_probability=0.999, rng=rng)
        if not model or inliers is None or inliers.sum() < need:
            break
        refit = _PlaneModel()
        if not refit.estimate(rest[inliers]):
            break
        layer_of = _layer_of(refit, rest[inliers], fits, threshold)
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
        planes.append(Plane(tuple(float(x) for x in fit.normal), fit.offset, band, int(len(points))))  # type: ignore[arg-type]
    return sorted(planes, key=lambda plane: -plane.n_inliers)  # merged layers can make a later plane the largest


def _layer_of(plane: "_PlaneModel", inliers: np.ndarray, earlier: list["_PlaneModel"], threshold: float) -> int | None:
    """Index of the earlier plane that ``plane`` (fitted to ``inliers`` (K, 3)) is a parallel layer of, or None."""
    for k, other in enumerate(earlier):
        if abs(float(plane.normal @ other.normal)) >= LAYER_COS and float(np.median(other.residuals(inliers))) <= LAYER_GAP * threshold:
            return k
    return None


def on_planes(xyz: np.ndarray, planes: list[Plane]) -> np.ndarray:
    """(N,) bool: the point lies within the band of at least one plane."""
    out = np.zeros(len(xyz), dtype=bool)
    for plane in planes:
        out |= plane.distance(xyz) <= plane.band
    return out


def recover_radius(xyz: np.ndarray, objects: np.ndarray, tau: float, candidates: np.ndarray | None = None, steps: int = 1) -> np.ndarray:
    """The paper's KD-tree rule: re-add points within τ of an object, to the nearest object.

    Args:
        xyz: (N, 3) positions of the whole cloud.
        objects: (N,) object index per point, ``NOISE`` (-1) for points in none.
        tau: recovery radius τ (the paper: 0.02 m).
        candidates: (N,) bool, the points that may be re-added (default: every point in no object).
        steps: rounds; each round also grows from the points the last one re-added (0: until none is).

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
    frontier = np.flatnonzero(out != NOISE)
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
        frontier = added
        done += 1
    return out


def recover_off_planes(xyz: np.ndarray, objects: np.ndarray, tau: float, planes: list[Plane], steps: int = 1) -> np.ndarray:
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
