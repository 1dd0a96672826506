"""The focal length to start structure from motion with, from the matched image pairs themselves.

Without a focal length in the images' EXIF (a video's frames never carry one), COLMAP starts from 1.2 × the
longest image side, a 45° field of view. A wide lens is far from that: a 75° view of a room walked through
(small steps, walls metres away) then settles in a consistent wrong model (the focal length and k1 trade against
the structure; 16 of 43 frames left out, rotations 20° off) that fits the matches worse than the truth.

The fundamental matrices COLMAP verified fix the focal length where the views allow it (Mendonça and Cipolla:
``E = Kᵀ F K`` is an essential matrix, two equal singular values, only at the right ``K``). Each pair gives
the focal length that makes its ``E`` most essential; their agreement is the test. Where the optical axes meet
(an orbit around an object, a tabletop) or the scene is nearly planar, the problem is degenerate and the pairs
scatter over the whole range: then COLMAP's own start is kept. Only the start changes: bundle adjustment still
refines the focal length.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from nerftwin.cameras import focal_from_fov
from nerftwin.errors import InputError

FOCAL_RANGE = (0.25, 4.0)
"""The focal lengths searched, as multiples of the image's longest side (a 127° to a 14° field of view)."""
GRID_SIZE = 400
"""Focal lengths tried, log-spaced over ``FOCAL_RANGE`` (0.7 % apart)."""
MIN_PAIRS = 5
"""Fewer fundamental matrices than this say nothing."""
MIN_INLIERS = 15
"""A pair's fundamental matrix counts with at least this many inlier matches."""
MAX_SPREAD = 0.5
"""The pairs agree when the interquartile range of their focal lengths is at most this share of the median. Measured:
0.01–0.27 where the pairs fix it (room walk-throughs and photo rings, fern), 0.9–5.9 where they cannot (orbits
around a tabletop or an object, temple's ring)."""
MAX_DISAGREEMENT = 0.1
"""... and the focal length of the lowest median cost lies within this share of the pairs' median."""
MIN_SHARPNESS = 3.0
"""... and the median cost 25 % either side of the best focal length is at least this many times the lowest. Measured:
6–60 for room walk-throughs and photo rings, 1.2–1.8 for fern, tabletop and object orbits and temple (a shallow
minimum: noise, not the lens)."""
FUNDAMENTAL_CONFIGS = ("UNCALIBRATED", "CALIBRATED")
"""COLMAP's two-view configurations whose stored fundamental matrix is a general (non-planar) one."""
HOMOGRAPHY_CONFIGS = ("PLANAR_OR_PANORAMIC", "PANORAMIC", "PLANAR")
"""COLMAP's two-view configurations of pairs a homography explains (a plane, or a camera turning in place)."""
COLMAP_FOCAL_RATIO = 1.2
"""COLMAP's start without EXIF: this many times the longest image side."""


@dataclass
class FocalStart:
    """The focal length structure from motion starts from, and how it was found.

    Attributes:
        focal_px: the focal length in pixels of the cameras of ``size`` (None: COLMAP's own start kept).
        source: "two-view geometry" (the fundamental matrices), "homographies" (a repair's start only), "given"
            (``--focal-px`` / ``--fov-deg``), "exif" (the images' own), or "colmap default".
        n_pairs: fundamental matrices used.
        spread: interquartile range of the pairs' focal lengths over their median (None: too few pairs).
        size: (width, height) of the cameras it applies to.
        reason: why COLMAP's start was kept (None when replaced or from EXIF).
        sharpness: how many times the median cost rises 25 % either side of its minimum (None: too few pairs).
    """

    focal_px: float | None
    source: str
    n_pairs: int
    spread: float | None
    size: tuple[int, int] | None = None
    reason: str | None = None
    sharpness: float | None = None

    def to_json(self) -> dict[str, object]:
        return {
            "focal_px": None if self.focal_px is None else round(self.focal_px, 2),
            "source": self.source,
            "n_pairs": self.n_pairs,
            "spread": None if self.spread is None else round(self.spread, 4),
            "sharpness": None if self.sharpness is None else round(self.sharpness, 2),
            "reason": self.reason,
        }

    def phrase(self) -> str:
        if self.source == "two-view geometry":
            return f"{self.focal_px:.1f} px, from {self.n_pairs} image pairs (spread {100 * self.spread:.0f} %)"
        if self.source == "homographies":
            return f"{self.focal_px:.1f} px, from {self.n_pairs} homographies"
        if self.source == "given":
            return f"{self.focal_px:.1f} px, as given"
        if self.source == "exif":
            return "the images' EXIF"
        return f"COLMAP's default (1.2 × the longest side): {self.reason}"


def focal_grid(width: int, height: int) -> np.ndarray:
    """(GRID_SIZE,) focal lengths in pixels, log-spaced over ``FOCAL_RANGE`` times the longest side."""
    return float(max(width, height)) * np.exp(np.linspace(np.log(FOCAL_RANGE[0]), np.log(FOCAL_RANGE[1]), GRID_SIZE))


def _intrinsics(focal_px: np.ndarray, principal: tuple[float, float]) -> np.ndarray:
    """(G, 3, 3) pinhole matrices K of focal lengths ``focal_px`` (G,) and one principal point (pixels)."""
    focal_px = np.asarray(focal_px, dtype=np.float64).reshape(-1)
    k = np.zeros((len(focal_px), 3, 3))
    k[:, 0, 0] = k[:, 1, 1] = focal_px
    k[:, 0, 2], k[:, 1, 2], k[:, 2, 2] = principal[0], principal[1], 1.0
    return k


def lowest_cost_focal(costs: np.ndarray, grid: np.ndarray) -> float | None:
    """The focal length of ``grid`` (G,) with the lowest median of ``costs`` (G, P) over the pairs, or None when it
    is the first or last of the range (a minimum the range does not hold)."""
    best = int(np.argmin(np.median(costs, axis=1)))
    return float(grid[best]) if 0 < best < len(grid) - 1 else None


def essential_costs(fundamentals: np.ndarray, focal_px: np.ndarray, principal: tuple[float, float]) -> np.ndarray:
    """How far ``Kᵀ F K`` is from an essential matrix, for each focal length and pair.

    Args:
        fundamentals: (P, 3, 3) fundamental matrices between pixel coordinates of two views of one camera.
        focal_px: (G,) focal lengths to try.
        principal: (cx, cy) principal point in pixels.

    Returns:
        (G, P) costs ``(σ₁ − σ₂) / (σ₁ + σ₂)`` of the two largest singular values: 0 for an essential matrix.
    """
    fundamentals = np.asarray(fundamentals, dtype=np.float64).reshape(-1, 3, 3)
    k = _intrinsics(focal_px, principal)
    essential = np.einsum("gji,pjk,gkl->gpil", k, fundamentals, k)
    sigma = np.linalg.svd(essential, compute_uv=False)  # (G, P, 3), descending
    return (sigma[..., 0] - sigma[..., 1]) / np.maximum(sigma[..., 0] + sigma[..., 1], 1e-300)


def focal_from_fundamentals(
    fundamentals: np.ndarray, width: int, height: int, principal: tuple[float, float] | None = None
) -> FocalStart:
    """The focal length the pairs agree on, or a ``FocalStart`` without one saying why not.

    Args:
        fundamentals: (P, 3, 3) fundamental matrices of image pairs of one camera (pixels).
        width, height: the images' size.
        principal: principal point (default: the image centre).
    """
    n = len(fundamentals)
    size = (int(width), int(height))
    if n < MIN_PAIRS:
        return FocalStart(None, "colmap default", n, None, size, f"{n} general image pair(s), {MIN_PAIRS} needed")
    grid = focal_grid(width, height)
    principal = principal or (width / 2.0, height / 2.0)
    costs = essential_costs(fundamentals, grid, principal)
    per_pair = grid[np.argmin(costs, axis=0)]
    q25, median, q75 = np.percentile(per_pair, [25, 50, 75])
    spread = float((q75 - q25) / median)
    median_cost = np.median(costs, axis=1)
    best = float(grid[np.argmin(median_cost)])
    beside = np.median(essential_costs(fundamentals, np.array([best / 1.25, best * 1.25]), principal), axis=1)
    sharpness = float(beside.min() / max(float(median_cost.min()), 1e-12))
    if spread > MAX_SPREAD:
        reason = f"the image pairs disagree (spread {100 * spread:.0f} % of the median focal length)"
    elif abs(best - median) > MAX_DISAGREEMENT * median:
        reason = f"the pairs' median {median:.0f} px and the lowest cost's {best:.0f} px disagree"
    elif sharpness < MIN_SHARPNESS:
        reason = f"the pairs' cost is nearly flat about {best:.0f} px (it rises {sharpness:.1f}× 25 % away)"
    elif not grid[1] < best < grid[-2]:
        reason = f"the best focal length {best:.0f} px lies at the end of the range searched"
    else:
        return FocalStart(best, "two-view geometry", n, spread, size, sharpness=sharpness)
    return FocalStart(None, "colmap default", n, spread, size, reason, sharpness)


@dataclass
class PairMatrices:
    """The verified pairs' matrices between images of cameras of one size without a prior focal length.

    Attributes:
        size: (width, height) of those cameras.
        fundamentals: (P, 3, 3) general fundamental matrices (pixels).
        homographies: (Q, 3, 3) homographies of the pairs COLMAP found planar or panoramic (pixels).
    """

    size: tuple[int, int]
    fundamentals: np.ndarray
    homographies: np.ndarray


def read_pair_matrices(database_path: str | os.PathLike[str]) -> PairMatrices | None:
    """The pairs of the largest group of cameras of one size without a prior focal length (None: every camera has
    one); pairs with fewer than ``MIN_INLIERS`` inlier matches are left out."""
    import pycolmap

    general = {int(getattr(pycolmap.TwoViewGeometryConfiguration, c)) for c in FUNDAMENTAL_CONFIGS}
    planar = {int(getattr(pycolmap.TwoViewGeometryConfiguration, c)) for c in HOMOGRAPHY_CONFIGS}
    with pycolmap.Database.open(str(database_path)) as db:
        cameras = {camera.camera_id: camera for camera in db.read_all_cameras()}
        camera_of = {image.image_id: image.camera_id for image in db.read_all_images()}
        pair_ids, geometries = db.read_two_view_geometries()
    free = [c for c in cameras.values() if not c.has_prior_focal_length]
    if not free:
        return None
    groups: dict[tuple[int, int], tuple[list[np.ndarray], list[np.ndarray]]] = {
        (c.width, c.height): ([], []) for c in free
    }
    for pair_id, geometry in zip(pair_ids, geometries):
        if len(geometry.inlier_matches) < MIN_INLIERS:
            continue
        id1, id2 = pycolmap.pair_id_to_image_pair(pair_id)
        first, second = cameras[camera_of[id1]], cameras[camera_of[id2]]
        size = (first.width, first.height)
        if first.has_prior_focal_length or second.has_prior_focal_length or size != (second.width, second.height):
            continue
        if int(geometry.config) in general and geometry.F is not None:
            groups[size][0].append(np.asarray(geometry.F, dtype=np.float64))
        elif int(geometry.config) in planar and geometry.H is not None:
            groups[size][1].append(np.asarray(geometry.H, dtype=np.float64))
    size, (fundamentals, homographies) = max(groups.items(), key=lambda item: sum(map(len, item[1])))
    return PairMatrices(size, np.array(fundamentals).reshape(-1, 3, 3), np.array(homographies).reshape(-1, 3, 3))


def estimate_focal_start(database_path: str | os.PathLike[str]) -> FocalStart:
    """The focal length to start mapping from, for the database's cameras without a prior focal length: the one
    the general pairs' fundamental matrices agree on (``focal_from_fundamentals``), else COLMAP's."""
    pairs = read_pair_matrices(database_path)
    if pairs is None:
        return FocalStart(None, "exif", 0, None)
    if not len(pairs.fundamentals):
        return FocalStart(None, "colmap default", 0, None, pairs.size, "no general image pair")
    return focal_from_fundamentals(pairs.fundamentals, *pairs.size)


def rotation_costs(homographies: np.ndarray, focal_px: np.ndarray, principal: tuple[float, float]) -> np.ndarray:
    """How far ``K⁻¹ H K`` is from a rotation (up to scale), for each focal length and pair.

    Args:
        homographies: (Q, 3, 3) homographies between pixel coordinates of two views of one camera.
        focal_px: (G,) focal lengths to try.
        principal: (cx, cy) principal point in pixels.

    Returns:
        (G, Q) costs ``(σ₁ − σ₃) / (σ₁ + σ₃)`` of the extreme singular values: 0 for a camera turning in place.
    """
    homographies = np.asarray(homographies, dtype=np.float64).reshape(-1, 3, 3)
    k = _intrinsics(focal_px, principal)
    rotations = np.einsum("gij,qjk,gkl->gqil", np.linalg.inv(k), homographies, k)
    sigma = np.linalg.svd(rotations, compute_uv=False)
    return (sigma[..., 0] - sigma[..., 2]) / np.maximum(sigma[..., 0] + sigma[..., 2], 1e-300)


def focal_from_homographies(homographies: np.ndarray, width: int, height: int) -> float | None:
    """The focal length that makes the pairs' homographies most nearly rotations (their median cost), or None with
    fewer than ``MIN_PAIRS`` of them or a minimum at the end of the range.

    Exact for a camera turning in place; a camera that also moves (a walk-through) biases it, by about 10–20 %
    on the pose benchmark's rooms. Not a start of its own: the ``focal`` repair attempt tries it, and its model
    must verify."""
    if len(homographies) < MIN_PAIRS:
        return None
    grid = focal_grid(width, height)
    return lowest_cost_focal(rotation_costs(homographies, grid, (width / 2.0, height / 2.0)), grid)


def alternative_focal_start(database_path: str | os.PathLike[str], used: FocalStart | None) -> FocalStart | None:
    """Another focal length to map from when the model from ``used`` did not verify, or None.

    After a start from the pairs (``two-view geometry``): COLMAP's own (1.2 × the longest side). After COLMAP's:
    the homographies' (``focal_from_homographies``), else the fundamental matrices' lowest median cost even
    though the pairs did not agree; either only when it lies more than 15 % from COLMAP's start.
    """
    if used is not None and used.source == "given":
        return None
    pairs = read_pair_matrices(database_path)
    if pairs is None:
        return None
    width, height = pairs.size
    colmap = COLMAP_FOCAL_RATIO * max(width, height)
    if used is not None and used.source == "two-view geometry":
        return FocalStart(colmap, "colmap default", 0, None, pairs.size)
    candidates = [("homographies", len(pairs.homographies), focal_from_homographies(pairs.homographies, width, height))]
    if len(pairs.fundamentals) >= MIN_PAIRS:
        grid = focal_grid(width, height)
        found = lowest_cost_focal(essential_costs(pairs.fundamentals, grid, (width / 2.0, height / 2.0)), grid)
        candidates.append(("two-view geometry", len(pairs.fundamentals), found))
    for source, n, found in candidates:
        if found is not None and abs(found - colmap) > 0.15 * colmap:
            return FocalStart(found, source, n, None, pairs.size)
    return None


def _set_focal(camera: Any, focal_px: float) -> None:
    """Set a pycolmap camera's focal length parameter(s) (one, or fx and fy) to ``focal_px``."""
    params = np.array(camera.params, dtype=np.float64)
    params[list(camera.focal_length_idxs())] = focal_px
    camera.params = params


def check_given_focal(focal_px: float | None, fov_deg: float | None) -> None:
    """Raise ``InputError`` unless at most one of them is given, in range (before any work starts)."""
    if focal_px is not None and fov_deg is not None:
        raise InputError("give the focal length with --focal-px or --fov-deg, not both")
    if focal_px is not None and not focal_px > 0:
        raise InputError(f"--focal-px must be positive, got {focal_px}")
    if fov_deg is not None and not 0.0 < fov_deg < 180.0:
        raise InputError(f"--fov-deg must lie between 0 and 180 degrees, got {fov_deg}")


def given_focal_start(
    database_path: str | os.PathLike[str], focal_px: float | None = None, fov_deg: float | None = None
) -> FocalStart:
    """Write a focal length the user knows into every camera of the database, as a prior (the mapper starts from
    it and still refines it): ``focal_px`` in pixels of the images as given, or ``fov_deg``, the horizontal field of
    view (each camera's focal length from its width). Returns the start, its focal length that of the camera with
    the most images.

    Raises:
        InputError: neither or both given, or a value out of range.
    """
    import pycolmap

    if focal_px is None and fov_deg is None:
        raise InputError("give the focal length with --focal-px or --fov-deg (one of them)")
    check_given_focal(focal_px, fov_deg)
    with pycolmap.Database.open(str(database_path)) as db:
        counts: dict[int, int] = {}
        for image in db.read_all_images():
            counts[image.camera_id] = counts.get(image.camera_id, 0) + 1
        written: dict[int, tuple[float, tuple[int, int]]] = {}
        for camera in db.read_all_cameras():
            focal = float(focal_px) if focal_px is not None else focal_from_fov(np.deg2rad(fov_deg), camera.width)
            _set_focal(camera, focal)
            camera.has_prior_focal_length = True
            db.update_camera(camera)
            written[camera.camera_id] = (focal, (camera.width, camera.height))
    if not written:
        raise InputError(f"the database {database_path} holds no camera")
    focal, size = written[max(written, key=lambda c: counts.get(c, 0))]
    return FocalStart(focal, "given", 0, None, size)


def apply_focal_start(database_path: str | os.PathLike[str], start: FocalStart) -> int:
    """Write ``start``'s focal length into the database's cameras of its size without a prior focal length.

    Returns the number of cameras changed (0 when ``start`` has no focal length). The cameras keep
    ``has_prior_focal_length`` off: the mapper still refines it.
    """
    import pycolmap

    if start.focal_px is None or start.size is None:
        return 0
    changed = 0
    with pycolmap.Database.open(str(database_path)) as db:
        for camera in db.read_all_cameras():
            if camera.has_prior_focal_length or (camera.width, camera.height) != start.size:
                continue
            _set_focal(camera, start.focal_px)
            db.update_camera(camera)
            changed += 1
    return changed
