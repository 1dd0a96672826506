"""Coloured point clouds of synthetic scenes as a NeRF export would give them, with per-point truth.

A radiance-field export is not the clean albedo of ``Scene.sample_surfaces``: colours carry the
capture's shading and a slow brightness drift, every colour and position is a little noisy, and
"floaters" (points the field put in empty air) appear with arbitrary colours, some scattered, some
in small clumps. ``tabletop_cloud`` builds such a cloud of the green-screen tabletop (texture on)
and keeps, for every point, which scene object it came from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerftwin.errors import InputError
from nerftwin.io.ply import PointCloud
from nerftwin.synthetic.scene import Scene, ValueNoise
from nerftwin.synthetic.scenes import build_scene, repaint_backdrop

FLOATER = 0
"""Ground-truth label of floaters (scene objects are labelled by index + 1, as in ``gt/points.ply``)."""

KIND_FLOATER, KIND_BACKDROP, KIND_OBJECT = 0, 1, 2


@dataclass
class SyntheticCloud:
    """A synthetic NeRF-like cloud and its truth.

    Attributes:
        cloud: the points: ``xyz`` (N, 3), ``rgb`` (N, 3) uint8, ``normals`` (N, 3) and an extra
            ``label`` (N,) int32: object index + 1, or ``FLOATER`` (0) for points in the air.
        scene: the scene it was sampled from.
        kind: (N,) int8, ``KIND_FLOATER``, ``KIND_BACKDROP`` or ``KIND_OBJECT`` per point.
        surface: see below.
    """

    cloud: PointCloud
    scene: Scene
    kind: np.ndarray
    surface: np.ndarray | None = None
    """(N, 3) each point's position before the position noise (on its true surface; floaters as drawn)."""

    @property
    def label(self) -> np.ndarray:
        """(N,) int32 ground-truth label per point."""
        return self.cloud.extra["label"]

    @property
    def object_labels(self) -> list[int]:
        """Labels of the scene objects of category ``object`` (what isolation must find)."""
        return [k + 1 for k, obj in enumerate(self.scene.objects) if obj.category == "object"]

    def name(self, label: int) -> str:
        """Name of the object with ``label`` (``floater`` for 0)."""
        return "floater" if label == FLOATER else self.scene.objects[label - 1].name


def _surface_area(scene: Scene) -> float:
    return float(sum(p.area for obj in scene.objects for p in obj.primitives))


def _away_from_objects(points: np.ndarray, scene: Scene, margin: float) -> np.ndarray:
    """(M,) bool: the point is farther than ``margin`` from every object's bounding box."""
    ok = np.ones(len(points), dtype=bool)
    for obj in scene.objects:
        lo, hi = obj.bounds
        gap = np.maximum(np.maximum(lo - points, points - hi), 0.0)
        ok &= np.linalg.norm(gap, axis=1) > margin
    return ok


def orbit_directions(elevations_deg: tuple[float, ...] = (20.0, 37.5, 55.0), n_azimuths: int = 12) -> np.ndarray:
    """(len(elevations) × n_azimuths, 3) unit directions towards cameras on a full orbit (z up)."""
    elevation = np.radians(np.repeat(np.asarray(elevations_deg, dtype=np.float64), n_azimuths))
    azimuth = np.tile(np.arange(n_azimuths) * 2.0 * np.pi / n_azimuths, len(elevations_deg))
    return np.stack(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)], axis=1
    )


def seen_from(scene: Scene, xyz: np.ndarray, normal: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(N,) bool: the surface point faces some direction and no object's solid hides it there.

    Args:
        scene: the scene; its ``object``-category primitives are the occluders (the backdrop is open).
        xyz: (N, 3) surface points.
        normal: (N, 3) their outward normals.
        directions: (D, 3) unit directions towards the cameras (orthographic: cameras far away).
    """
    occluders = [prim for obj in scene.objects if obj.category == "object" for prim in obj.primitives]
    xyz = np.asarray(xyz, dtype=np.float64)
    normal = np.asarray(normal, dtype=np.float64)
    origins = xyz + 1e-6 * normal
    seen = np.zeros(len(xyz), dtype=bool)
    for direction in np.asarray(directions, dtype=np.float64):
        todo = np.flatnonzero(~seen & (normal @ direction > 0.0))
        rays = np.broadcast_to(direction, (len(todo), 3))
        hidden = np.zeros(len(todo), dtype=bool)
        for prim in occluders:
            hidden |= np.isfinite(prim.intersect(origins[todo], rays)[0])
        seen[todo[~hidden]] = True
    return seen


def tabletop_cloud(
    n_points: int = 100_000, backdrop_colour: tuple[float, float, float] | None = None, seed: int = 0, **effects
) -> SyntheticCloud:
    """A NeRF-export-like cloud of the textured ``tabletop`` scene (``export_like_cloud``).

    Args:
        n_points: approximate number of surface points.
        backdrop_colour: repaint the floor, the wall and the blue cylinder's backdrop-coloured
            stripe in this albedo (a blue, red or grey screen); None keeps the green.
        seed: random seed (the whole cloud is a function of the arguments).
        effects: ``export_like_cloud``'s capture effects (noise, floaters, shadows, light).

    Returns:
        The cloud and its truth.
    """
    if n_points < 1000:
        raise InputError(f"n_points must be at least 1000, got {n_points}")
    scene = build_scene("tabletop", texture=True)
    if backdrop_colour is not None:
        scene = repaint_backdrop(scene, tuple(float(c) for c in backdrop_colour))  # type: ignore[arg-type]
    return export_like_cloud(scene, n_points / _surface_area(scene), seed=seed, **effects)


def export_like_cloud(
    scene: Scene,
    density: float,
    floater_fraction: float = 0.01,
    n_clumps: int = 8,
    clump_points: tuple[int, int] = (15, 40),
    position_noise: float = 0.0015,
    colour_noise: float = 0.02,
    brightness_drift: float = 0.1,
    contact_shadow: float = 0.4,
    contact_bleed: float = 0.2,
    shadow_length: float = 0.01,
    light_ratio: float = 1.0,
    light_axis: tuple[float, float, float] = (1.0, 0.0, 0.0),
    clump_box: tuple[tuple[float, float, float], tuple[float, float, float]] = ((-0.4, -0.4, 0.08), (0.4, 0.4, 0.45)),
    view_directions: np.ndarray | None = None,
    seed: int = 0,
) -> SyntheticCloud:
    """A NeRF-export-like cloud of any synthetic scene with a backdrop.

    Surface points come from ``scene.sample_surfaces`` (area-uniform, hidden faces dropped), are
    shaded with the scene's own light (ambient + Lambert), multiplied by a slow brightness drift
    and by an uneven illumination, given Gaussian colour and position noise, and joined by
    floaters: ``floater_fraction`` of the points scattered uniformly in the air above the floor
    with uniform random colours, plus ``n_clumps`` tight clumps (σ = 5 mm) of random colour placed
    at least 6 cm from every object.

    Args:
        scene: the scene (its ``scene_box`` bounds the floaters).
        density: surface points per square world unit.
        floater_fraction: scattered floaters as a fraction of the nominal surface points (density × area).
        n_clumps: number of floater clumps.
        clump_points: (min, max) points per clump per 100 000 nominal surface points.
        position_noise: standard deviation of the position noise in metres.
        colour_noise: standard deviation of the per-channel colour noise (colours in [0, 1]).
        brightness_drift: amplitude of the slow multiplicative brightness variation.
        contact_shadow: darkening of the backdrop next to objects (ambient occlusion, soft shadows),
            falling off as exp(-d / ``shadow_length``) with the distance d to the nearest object.
        contact_bleed: share of backdrop colour blended into object points at the backdrop
            (colour bleeding), falling off as exp(-d / 1 cm).
        shadow_length: fall-off distance of the contact shadow.
        light_ratio: brightest / darkest illumination across the scene (1 = even): a linear ramp
            along ``light_axis`` over the scene box, from 1 / sqrt(ratio) to sqrt(ratio).
        light_axis: (3,) direction of that ramp.
        clump_box: (min, max) corners of the region where clump centres are drawn.
        view_directions: (D, 3) unit directions towards the cameras (``orbit_directions``): surface
            points that face away from every one, or that an object hides from every one, are
            dropped — an export rendered from those cameras has none (the floor under a sphere, the
            sphere's underside). None keeps every point outside the solids.
        seed: random seed (the whole cloud is a function of the arguments).

    Returns:
        The cloud and its truth.
    """
    if not density > 0:
        raise InputError(f"density must be positive, got {density}")
    if not 0.0 <= floater_fraction < 1.0:
        raise InputError(f"floater_fraction must be in [0, 1), got {floater_fraction}")
    if not light_ratio >= 1.0:
        raise InputError(f"light_ratio must be at least 1, got {light_ratio}")
    rng = np.random.default_rng(seed)
    samples = scene.sample_surfaces(density, rng, min_points=50)
    xyz, normal, albedo, label = samples["xyz"], samples["normal"], samples["rgb"], samples["label"]
    if view_directions is not None:
        seen = seen_from(scene, xyz, normal, view_directions)
        xyz, normal, albedo, label = xyz[seen], normal[seen], albedo[seen], label[seen]
    n_points = density * _surface_area(scene)  # nominal: before hidden points are dropped

    light = np.asarray(scene.light_direction, dtype=np.float64)
    light /= np.linalg.norm(light)
    shade = scene.ambient + (1.0 - scene.ambient) * np.clip(normal @ light, 0.0, 1.0)
    drift = 1.0 + brightness_drift * (2.0 * ValueNoise(0.25, seed + 1)(xyz) - 1.0)
    axis = np.asarray(light_axis, dtype=np.float64) / np.linalg.norm(light_axis)
    span = np.abs(scene.scene_box[1] - scene.scene_box[0]) @ np.abs(axis)
    ramp = np.clip((xyz @ axis - (scene.scene_box.mean(axis=0) @ axis - span / 2.0)) / max(span, 1e-9), 0.0, 1.0)
    illumination = light_ratio ** (ramp - 0.5)
    rgb = albedo * (shade * drift * illumination)[:, None]
    backdrop = np.array([scene.objects[k - 1].category == "backdrop" for k in label])
    if backdrop.any() and (~backdrop).any() and (contact_shadow > 0 or contact_bleed > 0):
        from scipy.spatial import cKDTree

        to_object = np.exp(-cKDTree(xyz[~backdrop]).query(xyz[backdrop], k=1)[0] / shadow_length)
        rgb[backdrop] *= (1.0 - contact_shadow * to_object)[:, None]
        near, to_backdrop = cKDTree(xyz[backdrop]).query(xyz[~backdrop], k=1)
        bleed = (contact_bleed * np.exp(-near / 0.01))[:, None]
        rgb[~backdrop] = (1.0 - bleed) * rgb[~backdrop] + bleed * rgb[backdrop][to_backdrop]
    rgb = rgb + rng.normal(0.0, colour_noise, size=albedo.shape)
    surface = xyz
    xyz = xyz + rng.normal(0.0, position_noise, size=xyz.shape)

    lo, hi = scene.scene_box[0].copy(), scene.scene_box[1].copy()
    lo[2] = 0.02
    n_scattered = int(round(floater_fraction * n_points))
    air = [rng.uniform(lo, hi, size=(n_scattered, 3))]
    clump_lo, clump_hi = np.asarray(clump_box, dtype=np.float64)
    for _ in range(n_clumps):
        for _ in range(1000):
            centre = rng.uniform(clump_lo, clump_hi)
            if _away_from_objects(centre[None], scene, 0.06)[0]:
                break
        else:
            continue  # no free air for a clump in this scene
        lo_n, hi_n = (max(5, int(round(c * n_points / 100_000))) for c in clump_points)
        air.append(centre + rng.normal(0.0, 0.005, size=(int(rng.integers(lo_n, hi_n + 1)), 3)))
    floaters = np.concatenate(air)
    floater_rgb = np.concatenate(
        [rng.uniform(size=(n_scattered, 3))] + [np.broadcast_to(rng.uniform(size=3), (len(a), 3)) for a in air[1:]]
    )
    floater_rgb = floater_rgb + rng.normal(0.0, colour_noise, size=floater_rgb.shape)

    categories = np.array(["floater"] + [obj.category for obj in scene.objects])
    all_label = np.concatenate([label, np.full(len(floaters), FLOATER)]).astype(np.int32)
    kind = np.where(
        categories[all_label] == "floater",
        KIND_FLOATER,
        np.where(categories[all_label] == "backdrop", KIND_BACKDROP, KIND_OBJECT),
    ).astype(np.int8)
    cloud = PointCloud(
        xyz=np.concatenate([xyz, floaters]),
        rgb=np.clip(np.concatenate([rgb, floater_rgb]), 0.0, 1.0),
        normals=np.concatenate([normal, np.zeros_like(floaters)]),
        extra={"label": all_label},
    )
    order = rng.permutation(len(cloud))  # a real export has no meaningful order
    return SyntheticCloud(
        cloud=cloud.subset(order), scene=scene, kind=kind[order], surface=np.concatenate([surface, floaters])[order]
    )
