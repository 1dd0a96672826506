"""The isolate stage: HSV backdrop removal → DBSCAN → objects → recovery, on numpy arrays.

``isolate_objects`` composes the pure steps of ``colour``, ``cluster`` and ``recover`` with one
flat ``IsolateConfig``; ``nerftwin isolate`` (cli.py) reads the cloud, calls it and writes the
outputs with ``nerftwin.isolate.outputs``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Callable

import numpy as np

from nerftwin.errors import InputError
from nerftwin.isolate.cluster import (
    NOISE,
    dbscan,
    local_outliers,
    neighbour_distance,
    object_threshold,
    select_objects,
    smooth_positions,
)
from nerftwin.isolate.colour import (
    HSVRange,
    auto_hsv_range,
    backdrop_kind,
    closer_to_backdrop,
    hsv_mask,
    rgb_to_hsv,
    shading_mask,
)
from nerftwin.isolate.recover import (
    Plane,
    Rejoin,
    absorb_painted,
    chain_recover,
    fit_backdrop_planes,
    on_planes,
    painted_anchors,
    recover_feet,
    recover_outliers,
    recover_radius,
    rejoin_objects,
)

RECOVER_METHODS = ("plane", "radius", "none")


@dataclass
class IsolateConfig:
    """Settings of ``nerftwin isolate`` (same names as its options and summary.json)."""

    hsv_lower: tuple[int, int, int] | None = None
    """Lower H,S,V bound of the backdrop colour in OpenCV's 8-bit scale (H 0–179, S and V 0–255), e.g. 66,24,141;
    None (with hsv_upper None) = found from the histograms."""
    hsv_upper: tuple[int, int, int] | None = None
    """Upper H,S,V bound of the backdrop colour, e.g. 101,67,206; an H lower than hsv_lower's wraps (red)."""
    eps: float = 0.02
    """DBSCAN neighbourhood radius ε in the cloud's units (the paper: 0.02 m)."""
    min_points: int = 10
    """DBSCAN MinPts, the point itself included (the paper: 10)."""
    eps_density: float = 0.0
    """When positive, DBSCAN's ε is this many times the median distance from a point to its
    ``min_points``-th neighbour (among the points clustered), at most ``eps``: a dense NeRF export
    (a million points over a table) links neighbouring parts through the fuzz at their surfaces at
    the paper's 2 cm, which suits sparser clouds. 0 = ``eps`` as given. Recovery keeps its τ."""
    outlier_factor: float = 2.0
    """Points whose Local Outlier Factor exceeds this are kept out of DBSCAN (lone floaters that would bridge two
    objects); 0 = off."""
    outlier_neighbours: int = 10
    """k of the Local Outlier Factor."""
    smooth_neighbours: int = 16
    """DBSCAN (and the rejoin) cluster each point at the mean of its k nearest points off the backdrop
    planes: noise then no longer brings parts a gap wider than ε within ε of each other; 0 = off."""
    voxel: float = 0.0
    """Voxel edge for fast, memory-safe DBSCAN; 0 = exact DBSCAN on sparse clouds that fit in memory, else ε/4."""
    objects: str = "all"
    """Which clusters are objects: 'all' (every one above min_object_points), 'largest' (the paper) or a number N."""
    min_object_points: int = 0
    """Smallest cluster that counts as an object; 0 = 5 % of the largest cluster."""
    recover: str = "plane"
    """Recovery: 'plane' (radius rule, but never points on the backdrop's RANSAC planes), 'radius' (the paper's rule)
    or 'none'."""
    recover_radius: float = 0.02
    """Recovery radius τ: a point this close to an object is re-added to it (the paper: 0.02 m)."""
    recover_steps: int = 1
    """Recovery rounds, each growing from the points the last re-added (1 = the paper; 0 = until none is added)."""
    rejoin: bool = True
    """With ``recover="plane"``: grow the recovery on through backdrop-coloured points off the planes
    (stripes wider than 2τ) and make one object of the clusters the recovered points connect (a part
    cut by a stripe comes back whole; parts with a real gap wider than ε stay apart)."""
    plane_threshold: float = 0.0
    """RANSAC inlier distance for the backdrop planes; 0 = ε / 2."""
    max_planes: int = 4
    """Most backdrop planes to fit (floor, back wall, side walls)."""
    drop_shading: bool = True
    """Count as backdrop the points on a backdrop plane that have the backdrop's hue and saturation
    but a value outside its range: shadows under and beside the parts, a brighter lit corner."""
    drop_on_planes: bool = False
    """Also keep out of DBSCAN every point within a backdrop plane's band whatever its colour: shadows,
    a marker or off-colour texture on the floor, which otherwise bridge the objects standing on it."""
    seed: int = 0
    """Random seed (RANSAC sampling)."""

    def validate(self) -> None:
        """Raise ``InputError`` with what to change when a setting is out of range."""
        if (self.hsv_lower is None) != (self.hsv_upper is None):
            raise InputError("give both --hsv-lower and --hsv-upper (H,S,V each), or neither for --hsv auto")
        if self.hsv_lower is not None:
            HSVRange.from_bounds(self.hsv_lower, self.hsv_upper)  # type: ignore[arg-type]
        if not self.eps > 0:
            raise InputError(f"--eps must be positive (in the cloud's units, e.g. 0.02 for 2 cm), got {self.eps}")
        if self.eps_density < 0:
            raise InputError(f"--eps-density must be positive, or 0 for --eps as given, got {self.eps_density}")
        if self.min_points < 1:
            raise InputError(f"--min-points must be at least 1, got {self.min_points}")
        if self.outlier_factor < 0:
            raise InputError(
                f"--outlier-factor must be positive, or 0 to switch the test off, got {self.outlier_factor}"
            )
        if self.smooth_neighbours < 0:
            raise InputError(f"--smooth-neighbours must be 0 (off) or positive, got {self.smooth_neighbours}")
        if self.outlier_neighbours < 1:
            raise InputError(f"--outlier-neighbours must be at least 1, got {self.outlier_neighbours}")
        if self.voxel < 0:
            raise InputError(f"--voxel must be positive, or 0 to choose it, got {self.voxel}")
        if self.recover not in RECOVER_METHODS:
            raise InputError(f"--recover must be one of {', '.join(RECOVER_METHODS)}, got {self.recover!r}")
        if self.recover != "none" and not self.recover_radius > 0:
            raise InputError(f"--recover-radius must be positive, got {self.recover_radius}")
        if self.recover_steps < 0:
            raise InputError(
                f"--recover-steps must be 0 (until nothing is added) or positive, got {self.recover_steps}"
            )
        if self.plane_threshold < 0:
            raise InputError(f"--plane-threshold must be positive, or 0 for eps / 2, got {self.plane_threshold}")
        if self.max_planes < 0:
            raise InputError(f"--max-planes must be 0 or more, got {self.max_planes}")
        if self.min_object_points < 0:
            raise InputError(f"--min-object-points must be 0 (automatic) or positive, got {self.min_object_points}")
        select_objects(np.zeros(0, dtype=np.int64), objects=self.objects)  # validates 'objects'

    def to_json(self) -> dict:
        """All settings by name (summary.json's ``config``)."""
        return asdict(self)


@dataclass
class IsolateResult:
    """What ``isolate_objects`` found, per point of the input cloud.

    Attributes:
        objects: (N,) int64 object index (0 = the largest), ``NOISE`` (-1) for points in no object.
        background: (N,) bool, the point has the backdrop colour (removed by the HSV filter).
        outliers: (N,) bool, passed the colour filter but kept out of DBSCAN as local outliers.
        clusters: (N,) int64 DBSCAN label of the points clustered, ``NOISE`` otherwise.
        recovered: (N,) bool, put back into an object by the recovery.
        hsv: (N, 3) uint8 HSV colours (OpenCV scale).
        thresholds: the backdrop ranges used.
        planes: backdrop planes (``recover="plane"`` only).
    """

    objects: np.ndarray
    background: np.ndarray
    outliers: np.ndarray
    clusters: np.ndarray
    recovered: np.ndarray
    hsv: np.ndarray
    thresholds: HSVRange
    planes: list[Plane] = field(default_factory=list)
    on_plane: np.ndarray | None = None
    """(N,) bool, not backdrop-coloured but on a backdrop plane, kept out (``drop_on_planes``); None when off."""
    eps: float | None = None
    """DBSCAN's ε as used (``eps``, or the one ``eps_density`` chose)."""
    shaded: np.ndarray | None = None
    """(N,) bool, in ``background`` as the backdrop under other light (``drop_shading``); None when off."""
    rejoins: list[Rejoin] = field(default_factory=list)
    """Clusters made one object through recovered points (``rejoin``)."""

    @property
    def backdrop_kind(self) -> str:
        """``white``, ``grey``, ``black`` or the backdrop's hue name (``colour.backdrop_kind``)."""
        return backdrop_kind(self.thresholds)

    @property
    def n_objects(self) -> int:
        return int(self.objects.max(initial=-1)) + 1

    def counts(self) -> dict[str, int]:
        """Points in no object: ``background`` backdrop-coloured (``shaded`` of them: the backdrop under
        other light), ``on_plane`` other points on a backdrop plane, ``noise`` the rest."""
        out = self.objects == NOISE
        flat = np.zeros_like(out) if self.on_plane is None else self.on_plane
        shaded = np.zeros_like(out) if self.shaded is None else self.shaded
        return {
            "background": int((out & self.background).sum()),
            "shaded": int((out & shaded).sum()),
            "on_plane": int((out & flat).sum()),
            "noise": int((out & ~self.background & ~flat).sum()),
        }


def behind_plane(xyz: np.ndarray, plane: Plane, candidates: np.ndarray) -> np.ndarray:
    """(N,) bool: beyond ``plane``'s band on its far side — the side holding fewer of the ``candidates`` (N,) bool.

    Nothing can be seen through an opaque backdrop; points behind the floor come from pixels where
    the field's floor is thin and the depth runs on past it.
    """
    signed = np.asarray(xyz, dtype=np.float64) @ np.asarray(plane.normal) + plane.offset
    front = 1.0 if (signed[candidates] > plane.band).sum() >= (signed[candidates] < -plane.band).sum() else -1.0
    return front * signed < -plane.band


def _final_index(objects: np.ndarray, members: np.ndarray) -> int | None:
    """The object index the points ``members`` (N,) bool ended in, None when in none."""
    labels = objects[members]
    return int(labels[0]) if len(labels) and labels[0] != NOISE else None


def isolate_objects(
    xyz: np.ndarray,
    rgb: np.ndarray | None,
    config: IsolateConfig | None = None,
    on_step: Callable[[str], None] | None = None,
) -> IsolateResult:
    """Find every object in a coloured cloud.

    Args:
        xyz: (N, 3) positions.
        rgb: (N, 3) uint8 colours.
        config: settings (defaults: the paper's numbers, auto HSV ranges, plane-aware recovery).
        on_step: called with the name of each step as it starts (progress display).

    Returns:
        The per-point result.

    Raises:
        InputError: empty cloud, no colours, bad settings, everything filtered away, no cluster.
    """
    config = config or IsolateConfig()
    config.validate()
    step = on_step or (lambda name: None)
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise InputError(f"points must have shape (N, 3), got {xyz.shape}")
    if len(xyz) == 0:
        raise InputError("the point cloud is empty; nothing to isolate")
    if rgb is None:
        raise InputError("the point cloud has no colours (red, green, blue); HSV isolation needs a coloured cloud")
    if len(rgb) != len(xyz):
        raise InputError(f"{len(rgb)} colours for {len(xyz)} points")
    if not np.isfinite(xyz).all():
        raise InputError("the point cloud has NaN or infinite coordinates; remove those points first")

    step("HSV analysis")
    hsv = rgb_to_hsv(rgb)
    if config.hsv_lower is None:
        thresholds = auto_hsv_range(rgb)
    else:
        thresholds = HSVRange.from_bounds(config.hsv_lower, config.hsv_upper)  # type: ignore[arg-type]
    background = hsv_mask(hsv, thresholds)
    kept = np.flatnonzero(~background)
    if len(kept) == 0:
        raise InputError(
            f"the HSV ranges H {list(thresholds.h)}, S {list(thresholds.s)}, V {list(thresholds.v)} "
            f"remove all {len(xyz)} points; "
            "narrow them (--hsv-lower/--hsv-upper) or check that the cloud is not only backdrop"
        )

    planes: list[Plane] = []
    if (
        (config.recover == "plane" or config.drop_on_planes or config.drop_shading)
        and background.any()
        and config.max_planes > 0
    ):
        threshold = config.plane_threshold or config.eps / 2.0
        planes = fit_backdrop_planes(xyz[background], threshold, max_planes=config.max_planes, seed=config.seed)
    in_band = on_planes(xyz, planes)  # all False without planes
    shaded = np.zeros(len(xyz), dtype=bool)
    if config.drop_shading and planes:
        shaded = shading_mask(hsv, thresholds) & in_band & ~background
        parts = ~background & ~shaded & ~in_band
        shaded |= closer_to_backdrop(
            xyz, rgb, in_band & ~background & ~shaded, background, parts, config.recover_radius
        )
        background = background | shaded
        kept = np.flatnonzero(~background)
    behind = behind_plane(xyz, planes[0], ~background) if planes else np.zeros(len(xyz), dtype=bool)
    flat = np.zeros(len(xyz), dtype=bool)
    if config.drop_on_planes and planes:
        flat = (in_band | behind) & ~background

    step("DBSCAN")
    outliers = np.zeros(len(xyz), dtype=bool)
    outliers[kept] = local_outliers(xyz[kept], config.outlier_neighbours, config.outlier_factor)
    clustered = np.flatnonzero(~background & ~outliers & ~flat)
    clusters = np.full(len(xyz), NOISE, dtype=np.int64)
    eps = config.eps
    if config.eps_density > 0 and len(clustered) > config.min_points:
        eps = min(
            config.eps, config.eps_density * neighbour_distance(xyz[clustered], config.min_points, seed=config.seed)
        )
    place = xyz  # where each point is clustered
    if config.smooth_neighbours > 1:
        movable = np.flatnonzero(~(background & in_band))  # the parts and their stripes, not the backdrop
        place = xyz.copy()
        place[movable] = smooth_positions(xyz[movable], config.smooth_neighbours)
    clusters[clustered] = dbscan(place[clustered], eps, config.min_points, voxel=config.voxel)
    # Clusters of at least min_object_points (5 % of the largest) are objects, and only they grow by
    # recovery: a fragment beside a patch of backdrop off the fitted planes (a thick floor's upper
    # layer, an unfitted wall) would crawl over it. Fragments take part in the rejoin, which joins
    # them to an object through a stripe, never into an object of their own.
    labels = select_objects(clusters, min_object_points=1)  # every cluster, largest first
    sizes = np.bincount(labels[labels != NOISE])
    smallest_object = object_threshold(sizes, config.min_object_points)
    anchors = sizes >= smallest_object
    if config.recover == "plane" and config.rejoin and planes:
        anchors = painted_anchors(
            xyz,
            labels,
            anchors,
            background & ~in_band & ~behind,
            eps,
            config.min_points,
            config.recover_radius,
            smallest_object,
        )
    if not anchors.any():
        raise InputError(
            f"DBSCAN (eps {eps:.4g}, min points {config.min_points}) found no cluster among the {len(clustered)} "
            "points left after the HSV filter; "
            "raise --eps (the cloud's units) or lower --min-points"
        )
    objects = np.where((labels != NOISE) & anchors[np.maximum(labels, 0)], labels, NOISE)
    before = objects
    rejoins: list[Rejoin] = []
    if config.recover != "none":
        step("recovery")
        candidates = np.ones(len(xyz), dtype=bool)
        stray = np.zeros(len(xyz), dtype=bool)  # local outliers that may come back, on a surface only
        if config.recover == "plane" and planes:  # never the backdrop, nor what lies behind it
            candidates = ~in_band & ~behind
            stray = outliers & candidates
            candidates &= ~outliers
        objects = recover_radius(xyz, objects, config.recover_radius, candidates=candidates, steps=config.recover_steps)
        if config.recover == "plane" and config.rejoin:
            objects = chain_recover(
                xyz,
                objects,
                config.recover_radius,
                candidates,
                candidates & background,
                (objects != NOISE) & (before == NOISE),
            )
            objects = absorb_painted(xyz, objects, candidates & background, eps, config.min_points)
            grown = (objects != NOISE) & (before == NOISE)
            objects = np.where((labels != NOISE) & (objects == NOISE), labels, objects)  # the fragments, as themselves
            objects, rejoins = rejoin_objects(
                xyz,
                objects,
                grown & background,
                labels != NOISE,
                eps,
                config.min_points,
                config.outlier_neighbours,
                config.outlier_factor,
                place=place,
                anchors=anchors,
            )
            objects = recover_feet(xyz, objects, planes, in_band & background, config.recover_radius, background)
        objects = recover_outliers(xyz, objects, stray, config.recover_radius)  # none without the planes
    joined = objects
    objects = select_objects(objects, config.min_object_points, config.objects)  # 0 is the largest object
    rejoins = [replace(join, object=_final_index(objects, joined == join.clusters[0])) for join in rejoins]
    recovered = (objects != NOISE) & (before == NOISE)
    return IsolateResult(
        objects=objects,
        background=background,
        outliers=outliers,
        clusters=clusters,
        recovered=recovered,
        hsv=hsv,
        thresholds=thresholds,
        planes=planes,
        on_plane=flat,
        eps=eps,
        shaded=shaded,
        rejoins=rejoins,
    )
