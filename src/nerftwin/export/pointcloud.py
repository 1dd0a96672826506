"""Dense coloured point clouds from rendered depth, with crops and outlier removal that work.

Points come from the median depth of each pixel of the chosen cameras where the rendered
accumulation is at least ``min_accumulation``, coloured by the rendered colour, in world units.
The filters are pure functions returning masks, composed by ``cloud_from_views``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.errors import InputError
from nerftwin.io.ply import PointCloud
from nerftwin.scene.rays import camera_rays, pixel_centres

OUTLIER_METHODS = ("std", "radius", "none")


@dataclass
class CloudConfig:
    """Options of ``nerftwin export cloud``."""

    num_points: int = 1_000_000
    """At most this many points (a seeded random subset when more survive)."""
    min_accumulation: float = 0.5
    """Keep pixels whose rendered opacity is at least this (rejects background and haze). A ray that
    meets a surface of a well-trained field is opaque; one whose colour the field paints with a
    semi-transparent haze (the world beyond a bounded scene's box, seen past its edge) is not quite:
    on the tabletop at 200², 5000 steps, 0.98 takes the points within 2 cm from 96.8 to 99.4 %. Not
    the default: fields trained briefly, or with a black background (the room), are nowhere that
    opaque (the room after 500 steps: median accumulation 0.67); ``spread_ratio`` drops the haze by
    its depth spread instead."""
    spread_ratio: float = 6.0
    """Drop points whose ray's depth spread (``depth_spread``: the interquartile range of its
    termination distance, in pixel footprints: distance / focal length) exceeds this many times the
    cloud's median spread (taken as at least one footprint); 0 keeps all. A ray that meets a
    surface ends within a few footprints; one that the field paints with a haze smears its weight
    far along it. Relative, so a briefly trained, blurrier field is judged against its own
    sharpness (the room after 500 steps loses 0.7 % of its points). Tabletop at 200², 5000 steps:
    points within 2 cm 96.8 → 99.4 %, F@5 mm 0.852 → 0.854."""
    depth: str = "median"
    """"median" (robust to floaters in front of a surface) or "expected" depth."""
    outliers: str = "std"
    """std (statistical: mean neighbour distance above mean + ratio·std), radius, or none."""
    neighbours: int = 16
    """Neighbours for the statistical filter and normal estimation."""
    std_ratio: float = 2.0
    """Statistical filter: a point is an outlier above mean + ``std_ratio``·std (nerfstudio uses 10)."""
    std_per_footprint: bool = True
    """Statistical filter: measure each point's mean neighbour distance in its pixel footprints
    (distance to the camera that saw it / focal length), so the sparser far surfaces are not taken
    for outliers; False: in world units. Tabletop at 200², 5000 steps: F@5 mm 0.808 (world units)
    → 0.852, 96.9 / 96.8 % within 2 cm. It drops a few more of near parts' points, so
    ``nerftwin run``'s cloud stage, whose isolation was tuned on it, keeps the world-unit filter
    (the demo's box: F 0.811 against 0.788)."""
    radius: float | None = None
    """Radius filter: neighbourhood radius (default: the median distance to the 2·min_neighbours-th neighbour)."""
    min_neighbours: int = 8
    """Radius filter: fewer neighbours within ``radius`` makes a point an outlier."""
    seed: int = 0
    """Seed of the subsampling."""
    face_inset: float = 0.01
    """Bounded scenes: leave out this fraction of the box's longest side along each face of the scene
    box, where a fixed background makes the field paint the world beyond the box (0 keeps it)."""
    max_candidates: int = 0
    """Most back-projected pixels held at once (memory limit); beyond it each view's opaque pixels are
    randomly thinned to fit, with a warning. 0 = no limit."""

    def __post_init__(self) -> None:
        if self.spread_ratio < 0:
            raise InputError(f"--spread-ratio must be 0 (off) or positive, got {self.spread_ratio}")
        if not 0.0 <= self.face_inset < 0.5:
            raise InputError(f"face_inset must be in [0, 0.5), got {self.face_inset}")
        if self.max_candidates < 0:
            raise InputError(f"max_candidates must be 0 (no limit) or positive, got {self.max_candidates}")
        if self.num_points < 1:
            raise InputError(f"--num-points must be at least 1, got {self.num_points}")
        if not 0.0 <= self.min_accumulation <= 1.0:
            raise InputError(f"--min-accumulation must be in [0, 1], got {self.min_accumulation}")
        if self.depth not in ("median", "expected"):
            raise InputError(f"depth must be median or expected, got {self.depth!r}")
        if self.outliers not in OUTLIER_METHODS:
            raise InputError(f"--outliers must be one of {', '.join(OUTLIER_METHODS)}, got {self.outliers!r}")


def bbox_mask(xyz: np.ndarray, bbox_min: np.ndarray, bbox_max: np.ndarray) -> np.ndarray:
    """(N,) True inside the axis-aligned box (inclusive)."""
    bbox_min, bbox_max = np.asarray(bbox_min, float), np.asarray(bbox_max, float)
    if not (bbox_min < bbox_max).all():
        raise InputError(f"bbox min {bbox_min.tolist()} must be below max {bbox_max.tolist()} on every axis")
    return ((xyz >= bbox_min) & (xyz <= bbox_max)).all(axis=1)


def obb_mask(xyz: np.ndarray, center: np.ndarray, rpy_deg: np.ndarray, size: np.ndarray) -> np.ndarray:
    """(N,) True inside an oriented box: centre, roll-pitch-yaw in degrees (extrinsic x, y, z), full size."""
    from scipy.spatial.transform import Rotation

    size = np.asarray(size, float)
    if not (size > 0).all():
        raise InputError(f"oriented box size must be positive, got {size.tolist()}")
    rotation = Rotation.from_euler("xyz", rpy_deg, degrees=True).as_matrix()
    local = (np.asarray(xyz, float) - np.asarray(center, float)) @ rotation
    return (np.abs(local) <= size / 2.0).all(axis=1)


def statistical_inliers(
    xyz: np.ndarray, neighbours: int = 16, std_ratio: float = 2.0, footprint: np.ndarray | None = None
) -> np.ndarray:
    """(N,) True for points whose mean distance to their neighbours is ≤ mean + std_ratio · std.

    Args:
        xyz: (N, 3) points.
        footprint: (N,) each point's pixel footprint (world units); when given, the mean distances
            are measured in footprints, so a surface sampled sparsely because it is far stays in.
    """
    from scipy.spatial import cKDTree

    if len(xyz) <= neighbours:
        return np.ones(len(xyz), dtype=bool)
    dist, _ = cKDTree(xyz).query(xyz, k=neighbours + 1, workers=-1)
    mean = dist[:, 1:].mean(axis=1)
    if footprint is not None:
        mean = mean / np.maximum(np.asarray(footprint, dtype=np.float64), 1e-12)
    return mean <= mean.mean() + std_ratio * mean.std()


def radius_inliers(xyz: np.ndarray, radius: float | None = None, min_neighbours: int = 8) -> np.ndarray:
    """(N,) True for points with at least ``min_neighbours`` others within ``radius``.

    ``radius`` defaults to the median distance to the (2 · min_neighbours)-th neighbour, so a typical
    point has twice the neighbours it needs and a point half as dense as usual is an outlier.
    """
    from scipy.spatial import cKDTree

    if len(xyz) == 0:
        return np.zeros(0, dtype=bool)
    tree = cKDTree(xyz)
    if radius is None:
        k = min(2 * min_neighbours + 1, len(xyz))
        radius = float(np.median(tree.query(xyz, k=k, workers=-1)[0][:, -1]))
    if radius <= 0:
        raise InputError(f"outlier radius must be positive, got {radius}")
    counts = tree.query_ball_point(xyz, r=radius, return_length=True, workers=-1) - 1
    return counts >= min_neighbours


def estimate_normals(xyz: np.ndarray, viewpoints: np.ndarray, neighbours: int = 16) -> np.ndarray:
    """(N, 3) unit normals by PCA of each point's neighbourhood, flipped towards ``viewpoints`` (N, 3)."""
    from scipy.spatial import cKDTree

    k = min(neighbours, len(xyz))
    _, index = cKDTree(xyz).query(xyz, k=k, workers=-1)
    nbrs = xyz[index] - xyz[index].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nbrs, nbrs)
    normals = np.linalg.eigh(cov)[1][:, :, 0]
    flip = np.einsum("ij,ij->i", normals, viewpoints - xyz) < 0
    normals[flip] *= -1
    return normals


RenderFn = Callable[[int, "np.ndarray | None"], dict[str, np.ndarray]]
"""Renders pixels of camera i: ``pixels`` (M,) row-major pixel numbers, or None for all of them →
"rgb" (M, 3), "depth" / "depth_median" / "depth_spread" (M,) world distances along unit rays,
"accumulation" (M,)."""

PROBE_RAYS = 8192
"""Rays rendered first, spread over the views, to estimate how many pixels survive the filters."""
OVERSAMPLE = 1.3
"""Render this many times the pixels the probe predicts ``num_points`` needs (crops and outliers lose some)."""


def _view_pixels(cameras: Cameras, indices: np.ndarray) -> np.ndarray:
    return np.array([int(cameras.width[int(i)]) * int(cameras.height[int(i)]) for i in indices], dtype=np.int64)


def pixel_footprints(cameras: Cameras, xyz: np.ndarray, view: np.ndarray) -> np.ndarray:
    """(N,) world size of one pixel at each point (N, 3) seen from its camera ``view`` (N,): distance / focal length."""
    return np.linalg.norm(np.asarray(xyz, dtype=np.float64) - cameras.c2w[view, :3, 3], axis=1) / cameras.fx[view]


def _survivors(
    out: dict[str, np.ndarray], origins: np.ndarray, directions: np.ndarray, key: str, config: CloudConfig
) -> tuple[np.ndarray, np.ndarray]:
    """(M,) mask of rendered pixels that are opaque enough, and their back-projected points (M, 3)."""
    acc, depth = out["accumulation"].reshape(-1), out[key].reshape(-1)
    keep = (acc >= config.min_accumulation) & np.isfinite(depth)
    xyz = origins + directions * np.where(keep, depth, 0.0)[:, None]
    return keep, xyz


def pixel_fraction(
    render: RenderFn,
    cameras: Cameras,
    indices: np.ndarray,
    config: CloudConfig,
    bbox: tuple[np.ndarray, np.ndarray] | None = None,
    keep_fn: Callable[[np.ndarray], np.ndarray] | None = None,
) -> float:
    """Fraction (0, 1] of each view's pixels to render so that about ``OVERSAMPLE`` · num_points survive.

    A probe of ``PROBE_RAYS`` random pixels, spread over the views, measures the share that passes
    the opacity test and the crops; 1.0 (every pixel) when the views hold too few for that.
    """
    pixels = _view_pixels(cameras, indices)
    total = int(pixels.sum())
    if total <= OVERSAMPLE * config.num_points or total <= 4 * PROBE_RAYS:
        return 1.0
    rng = np.random.default_rng(config.seed + 2)
    per_view = np.maximum(1, np.round(PROBE_RAYS * pixels / total)).astype(int)
    key = "depth_median" if config.depth == "median" else "depth"
    probed = passed = 0
    for i, n_pix, n in zip(indices, pixels, per_view):
        pick = np.sort(rng.choice(n_pix, size=min(n, n_pix), replace=False))
        origins, directions = camera_rays(
            cameras, int(i), pixel_centres(int(cameras.width[int(i)]), int(cameras.height[int(i)]), pick)
        )
        keep, xyz = _survivors(render(int(i), pick), origins, directions, key, config)
        if bbox is not None:
            keep &= bbox_mask(xyz, *bbox)
        if keep_fn is not None:
            keep &= keep_fn(xyz)
        probed += len(pick)
        passed += int(keep.sum())
    if passed == 0:
        return 1.0
    return float(min(1.0, OVERSAMPLE * config.num_points / (passed / probed * total)))


def cloud_from_views(
    render: RenderFn,
    cameras: Cameras,
    indices: np.ndarray,
    config: CloudConfig = CloudConfig(),
    bbox: tuple[np.ndarray, np.ndarray] | None = None,
    keep_fn: Callable[[np.ndarray], np.ndarray] | None = None,
    on_view: Callable[[int, int], None] | None = None,
) -> tuple[PointCloud, np.ndarray, dict[str, int]]:
    """Back-project rendered depth of cameras ``indices`` into a filtered world-space cloud.

    Only a random share of each view's pixels is rendered when fewer give ``num_points``
    (``pixel_fraction``), and at most ``max_candidates`` in all (memory).

    Args:
        render: renders pixels of one camera (see ``RenderFn``).
        bbox: optional axis-aligned crop (min, max); ``keep_fn`` any further crop mask (e.g. an OBB).

    Returns:
        the cloud, each point's camera centre (N, 3) (for orienting normals) and counts per stage.

    Raises:
        InputError: no point survives.
    """
    xyz_parts, rgb_parts, view_parts, spread_parts = [], [], [], []
    counts = {"pixels": 0, "rendered": 0, "accumulated": 0}
    key = "depth_median" if config.depth == "median" else "depth"
    pixels = _view_pixels(cameras, indices)
    total_pixels = int(pixels.sum())
    thin = (
        config.max_candidates / total_pixels if config.max_candidates and total_pixels > config.max_candidates else 1.0
    )
    if thin < 1.0:
        import warnings

        from nerftwin.errors import NerftwinWarning

        warnings.warn(
            f"{len(indices)} views of {total_pixels:,} pixels exceed the memory limit "
            f"({config.max_candidates:,} points); "
            f"keeping a random {100 * thin:.1f} % of each view's pixels (raise --max-memory or --downscale)",
            NerftwinWarning,
            stacklevel=2,
        )
    share = min(thin, pixel_fraction(render, cameras, indices, config, bbox, keep_fn))
    rng = np.random.default_rng(config.seed + 1)
    for n, (i, n_pix) in enumerate(zip(indices, pixels)):
        pick = (
            None if share >= 1.0 else np.sort(rng.choice(n_pix, size=max(1, int(round(share * n_pix))), replace=False))
        )
        out = render(int(i), pick)
        grid = None if pick is None else pixel_centres(int(cameras.width[int(i)]), int(cameras.height[int(i)]), pick)
        origins, directions = camera_rays(cameras, int(i), grid)
        keep, xyz_all = _survivors(out, origins, directions, key, config)
        counts["pixels"] += int(n_pix)
        counts["rendered"] += len(keep)
        counts["accumulated"] += int(keep.sum())
        xyz_parts.append(xyz_all[keep].astype(np.float32))
        rgb_parts.append(out["rgb"].reshape(-1, 3)[keep])
        view_parts.append(np.full(int(keep.sum()), int(i), np.int64))
        if config.spread_ratio > 0:
            spread_parts.append(out["depth_spread"].reshape(-1)[keep].astype(np.float32))
        if on_view is not None:
            on_view(n + 1, len(indices))
    xyz = np.concatenate(xyz_parts) if xyz_parts else np.zeros((0, 3), np.float32)
    rgb = np.concatenate(rgb_parts) if rgb_parts else np.zeros((0, 3), np.float32)
    view = np.concatenate(view_parts) if view_parts else np.zeros(0, np.int64)  # the camera each point came from
    mask = np.ones(len(xyz), dtype=bool)
    if bbox is not None:
        mask &= bbox_mask(xyz, *bbox)
    if keep_fn is not None:
        mask &= keep_fn(xyz)
    counts["cropped"] = int(mask.sum())
    if config.spread_ratio > 0 and mask.any():  # in pixel footprints
        spread = np.concatenate(spread_parts) / pixel_footprints(cameras, xyz, view)
        mask &= spread <= config.spread_ratio * max(float(np.median(spread[mask])), 1.0)
    counts["sharp"] = int(mask.sum())
    xyz, rgb, view = xyz[mask], rgb[mask], view[mask]
    if len(xyz) > config.num_points:
        pick = np.sort(np.random.default_rng(config.seed).choice(len(xyz), config.num_points, replace=False))
        xyz, rgb, view = xyz[pick], rgb[pick], view[pick]
    counts["sampled"] = len(xyz)
    eyes = cameras.c2w[view, :3, 3].astype(np.float32)
    if config.outliers == "std":
        footprint = pixel_footprints(cameras, xyz, view) if config.std_per_footprint else None
        inliers = statistical_inliers(xyz, config.neighbours, config.std_ratio, footprint)
    elif config.outliers == "radius":
        inliers = radius_inliers(xyz, config.radius, config.min_neighbours)
    else:
        inliers = np.ones(len(xyz), dtype=bool)
    xyz, rgb, eyes = xyz[inliers], rgb[inliers], eyes[inliers]
    counts["kept"] = len(xyz)
    if len(xyz) == 0:
        raise InputError(
            f"no point survived the filters ({counts}); lower --min-accumulation, widen --bbox or use --outliers none"
        )
    return PointCloud(xyz, rgb), eyes, counts
