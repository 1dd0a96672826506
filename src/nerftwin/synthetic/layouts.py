"""Random layouts of parts on a backdrop, for isolation benchmarks and tests with exact truth.

``random_layout`` draws 1–6 parts (boxes, cylinders, spheres, L-brackets, thin rods) standing on
a floor in front of a back wall, every part 2.5–6 cm from its nearest neighbour (gaps wider than
the paper's ε = 2 cm), each painted with 0–3 stripes in the backdrop's colour (0.5–3 cm wide,
horizontal, vertical or at 45°), on a green, white, grey or black backdrop. ``layout_cloud``
turns it into a NeRF-export-like cloud (``export_like_cloud``) with randomised surface noise
(σ 0–3 mm), point density (×0.25–×4 of ``BASE_DENSITY``), uneven light (brightness varying by a
factor of 2 across the screen) and soft shadows under the parts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nerftwin.errors import InputError
from nerftwin.synthetic.clouds import SyntheticCloud, export_like_cloud, orbit_directions
from nerftwin.synthetic.primitives import Box, Cylinder, Primitive, Sphere
from nerftwin.synthetic.scene import ColourBand, Scene, SceneObject
from nerftwin.synthetic.scenes import BACKDROPS

PART_KINDS = ("box", "cylinder", "sphere", "bracket", "rod")

BASE_DENSITY = 100_000.0
"""Surface points per square metre at density ×1 (10 per cm²)."""

GAP_RANGE = (0.025, 0.06)
"""Distance from each part to its nearest neighbour, between their bounding circles (metres)."""


@dataclass(frozen=True)
class LayoutCloud:
    """A random layout's cloud and what was drawn for it.

    Attributes:
        truth: the cloud and its per-point labels.
        backdrop: backdrop name (a key of ``BACKDROPS``).
        n_parts: parts in the scene.
        n_stripes: backdrop-coloured stripes over all parts.
        noise: surface noise σ in metres.
        density_factor: density as a multiple of ``BASE_DENSITY``.
    """

    truth: SyntheticCloud
    backdrop: str
    n_parts: int
    n_stripes: int
    noise: float
    density_factor: float


def _part_colour(rng: np.random.Generator, backdrop: str) -> tuple[float, float, float]:
    """A saturated part colour whose hue stays 40° or more away from a chromatic backdrop's."""
    import colorsys

    backdrop_hue = colorsys.rgb_to_hsv(*BACKDROPS[backdrop])[0] if backdrop == "green" else None
    while True:
        hue = float(rng.uniform())
        if backdrop_hue is None or min(abs(hue - backdrop_hue), 1.0 - abs(hue - backdrop_hue)) >= 40.0 / 360.0:
            break
    return tuple(
        float(c) for c in colorsys.hsv_to_rgb(hue, float(rng.uniform(0.55, 0.9)), float(rng.uniform(0.6, 0.95)))
    )  # type: ignore[return-value]


def _part(kind: str, rng: np.random.Generator) -> tuple[list[Primitive], float]:
    """Primitives of one part centred on the origin of the floor, and its bounding radius in xy."""
    yaw = float(rng.uniform(0.0, np.pi))
    if kind == "box":
        half = rng.uniform([0.015, 0.015, 0.015], [0.04, 0.04, 0.04])
        return [Box((0.0, 0.0, float(half[2])), tuple(float(h) for h in half), yaw=yaw)], float(
            np.hypot(half[0], half[1])
        )  # type: ignore[arg-type]
    if kind == "cylinder":
        radius, half_height = float(rng.uniform(0.015, 0.04)), float(rng.uniform(0.02, 0.06))
        return [Cylinder((0.0, 0.0, half_height), radius, half_height)], radius
    if kind == "sphere":
        radius = float(rng.uniform(0.02, 0.045))
        return [Sphere((0.0, 0.0, radius), radius)], radius
    if kind == "bracket":
        length, width, thick, height = (
            float(v) for v in rng.uniform([0.03, 0.015, 0.006, 0.025], [0.05, 0.03, 0.01, 0.05])
        )
        base = Box((0.0, 0.0, thick), (length, width, thick), yaw=yaw)
        offset = np.array([np.cos(yaw), np.sin(yaw)]) * (length - thick)
        upright = Box((float(offset[0]), float(offset[1]), 2 * thick + height), (thick, width, height), yaw=yaw)
        return [base, upright], float(np.hypot(length, width))
    if kind == "rod":
        radius = float(rng.uniform(0.006, 0.01))
        if rng.uniform() < 0.5:  # standing
            half_height = float(rng.uniform(0.04, 0.08))
            return [Cylinder((0.0, 0.0, half_height), radius, half_height)], radius
        half_length = float(rng.uniform(0.05, 0.1))  # lying
        return [Box((0.0, 0.0, radius), (half_length, radius, radius), yaw=yaw)], float(np.hypot(half_length, radius))
    raise InputError(f"part kind must be one of {', '.join(PART_KINDS)}, got {kind!r}")


def _moved(prim: Primitive, shift: np.ndarray) -> Primitive:
    from dataclasses import replace

    return replace(prim, center=tuple(float(c) for c in np.asarray(prim.center) + shift))  # type: ignore[arg-type]


def _stripes(
    rng: np.random.Generator, bounds: np.ndarray, colour: tuple[float, float, float], count: int
) -> list[ColourBand]:
    """``count`` backdrop-coloured stripes across a part with (2, 3) ``bounds``, 0.5–3 cm wide.

    A stripe is at most 0.4 of the part's extent across it and leaves a tenth on either side in the
    part's own colour: a part painted all over in the backdrop's colour is no longer a part.
    """
    bands = []
    corners = np.array(np.meshgrid(*bounds.T)).reshape(3, -1).T
    for _ in range(count):
        way = rng.integers(3)
        azimuth = float(rng.uniform(0.0, 2.0 * np.pi))
        if way == 0:
            direction = np.array([0.0, 0.0, 1.0])  # a horizontal stripe
        elif way == 1:
            direction = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])  # vertical
        else:
            direction = np.array([np.cos(azimuth), np.sin(azimuth), 1.0]) / np.sqrt(2.0)  # at 45°
        along = corners @ direction
        lo, hi = along.min(), along.max()
        width = min(float(rng.uniform(0.005, 0.03)), 0.4 * (hi - lo))  # never the whole part
        centre = float(rng.uniform(lo + 0.3 * (hi - lo), hi - 0.3 * (hi - lo)))
        bands.append(
            ColourBand(
                axis=2,
                lo=centre - width / 2.0,
                hi=centre + width / 2.0,
                colour=colour,
                direction=tuple(float(d) for d in direction),
            )
        )  # type: ignore[arg-type]
    return bands


def random_layout(seed: int, backdrop: str = "green", n_parts: int | None = None, max_stripes: int = 3) -> Scene:
    """A random layout of parts on a backdrop (metres, z up; the floor is z = 0, the wall behind +y).

    Args:
        seed: random seed (the layout is a function of the arguments).
        backdrop: a key of ``BACKDROPS``.
        n_parts: number of parts; None draws 1–6.
        max_stripes: most backdrop-coloured stripes per part (each part draws 0..max).

    Returns:
        The scene: objects ``floor`` and ``wall`` (category ``backdrop``), then ``part_0``… (``object``).
    """
    if backdrop not in BACKDROPS:
        raise InputError(f"backdrop must be one of {', '.join(BACKDROPS)}, got {backdrop!r}")
    rng = np.random.default_rng(seed)
    count = int(rng.integers(1, 7)) if n_parts is None else int(n_parts)
    if count < 1:
        raise InputError(f"n_parts must be at least 1, got {n_parts}")
    colour = BACKDROPS[backdrop]
    placed: list[tuple[np.ndarray, float]] = []  # (centre xy, bounding radius)
    parts = []
    for index in range(count):
        kind = PART_KINDS[int(rng.integers(len(PART_KINDS)))]
        prims, radius = _part(kind, rng)
        for _ in range(10_000):
            if not placed:
                centre = np.zeros(2)
                break
            anchor, anchor_radius = placed[int(rng.integers(len(placed)))]
            angle = rng.uniform(0.0, 2.0 * np.pi)
            centre = anchor + (anchor_radius + radius + rng.uniform(*GAP_RANGE)) * np.array(
                [np.cos(angle), np.sin(angle)]
            )
            if all(np.linalg.norm(centre - c) - r - radius >= GAP_RANGE[0] for c, r in placed):
                break
        placed.append((centre, radius))
        prims = [_moved(p, np.array([centre[0], centre[1], 0.0])) for p in prims]
        obj = SceneObject(f"part_{index}", "object", _part_colour(rng, backdrop), prims)
        bands = _stripes(rng, obj.bounds, colour, int(rng.integers(0, max_stripes + 1)))
        parts.append(SceneObject(obj.name, obj.category, obj.colour, prims, bands=bands))
    lo = np.min([c - r for c, r in placed], axis=0) - 0.12
    hi = np.max([c + r for c, r in placed], axis=0) + 0.12
    centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    height = float(max(0.25, max(p.bounds[1, 2] for p in parts) + 0.1))
    floor = SceneObject(
        "floor",
        "backdrop",
        colour,
        [Box((float(centre[0]), float(centre[1]), -0.01), (float(half[0]), float(half[1]), 0.01), faces=("+z",))],
    )
    wall = SceneObject(
        "wall",
        "backdrop",
        colour,
        [
            Box(
                (float(centre[0]), float(hi[1]) + 0.01, height / 2.0),
                (float(half[0]), 0.01, height / 2.0),
                faces=("-y",),
            )
        ],
    )
    box = np.array([[lo[0], lo[1], -0.02], [hi[0], hi[1] + 0.02, height]])
    return Scene("layout", [floor, wall] + parts, background=(0.82, 0.82, 0.84), scene_box=box, texture_cell=0.02)


def layout_cloud(
    seed: int,
    backdrop: str = "green",
    n_parts: int | None = None,
    density_factor: float | None = None,
    noise: float | None = None,
    seen_only: bool = True,
) -> LayoutCloud:
    """A NeRF-export-like cloud of ``random_layout(seed, backdrop)`` with randomised capture effects.

    Args:
        seed: random seed (layout, noise, density, light and floaters).
        backdrop: a key of ``BACKDROPS``.
        n_parts: number of parts; None draws 1–6.
        density_factor: points per area as a multiple of ``BASE_DENSITY``; None draws ×0.25–×4
            (log-uniform).
        noise: surface noise σ in metres; None draws 0–3 mm.
        seen_only: keep only the surface points an orbit of cameras at 20–55° elevation sees
            (``orbit_directions``), as a field's export has them: no floor under a sphere, no
            underside; False keeps every point outside the solids.

    Returns:
        The cloud with its truth and what was drawn.
    """
    scene = random_layout(seed, backdrop, n_parts)
    rng = np.random.default_rng([seed, 1])
    factor = float(np.exp(rng.uniform(np.log(0.25), np.log(4.0)))) if density_factor is None else float(density_factor)
    sigma = float(rng.uniform(0.0, 0.003)) if noise is None else float(noise)
    azimuth = float(rng.uniform(0.0, 2.0 * np.pi))
    truth = export_like_cloud(
        scene,
        BASE_DENSITY * factor,
        position_noise=sigma,
        contact_shadow=float(rng.uniform(0.3, 0.5)),
        shadow_length=float(rng.uniform(0.01, 0.03)),
        light_ratio=2.0,
        light_axis=(np.cos(azimuth), np.sin(azimuth), 0.0),
        clump_box=(tuple(scene.scene_box[0] + [0.05, 0.05, 0.1]), tuple(scene.scene_box[1] - [0.05, 0.05, 0.05])),  # type: ignore[arg-type]
        view_directions=orbit_directions() if seen_only else None,
        seed=seed,
    )
    parts = [obj for obj in scene.objects if obj.category == "object"]
    return LayoutCloud(truth, backdrop, len(parts), sum(len(p.bands) for p in parts), sigma, factor)


def score_isolation(objects: np.ndarray, truth: SyntheticCloud, keep: np.ndarray | None = None) -> dict:
    """Per-object precision and recall of an isolation against the truth.

    Each found object is matched to the true part holding most of its points; a part matched by
    several objects is split, two parts in one object merged (the smaller one then unmatched).

    Args:
        objects: (N,) object index per point of ``truth.cloud`` (``-1`` for none).
        truth: the cloud's truth.
        keep: (N,) bool, the points to score (default all): the others count for nothing.

    Returns:
        ``n_true``, ``n_found``, ``count_ok`` (one object per part, none extra), ``objects``: per
        part name ``{"precision", "recall", "n_objects"}`` (precision and recall of the largest
        object matched to it; 0 and 0 when none is), ``worst_precision`` and ``worst_recall``.
    """
    keep = np.ones(len(truth.label), dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
    objects = np.asarray(objects)[keep]
    label = truth.label[keep]
    found: dict[int, list[tuple[float, float]]] = {k: [] for k in truth.object_labels}
    for k in range(int(objects.max(initial=-1)) + 1):
        sel = objects == k
        if not sel.any():
            continue
        values, counts = np.unique(label[sel], return_counts=True)
        major = int(values[np.argmax(counts)])
        tp = int(counts.max())
        found.setdefault(major, []).append((tp / int(sel.sum()), tp / max(1, int((label == major).sum()))))
    per_part = {}
    for k in truth.object_labels:
        best = max(found[k], key=lambda pr: pr[1]) if found[k] else (0.0, 0.0)
        per_part[truth.name(k)] = {
            "precision": round(best[0], 4),
            "recall": round(best[1], 4),
            "n_objects": len(found[k]),
        }
    extra = sum(len(v) for k, v in found.items() if k not in truth.object_labels)
    count_ok = extra == 0 and all(len(found[k]) == 1 for k in truth.object_labels)
    return {
        "n_true": len(truth.object_labels),
        "n_found": int(objects.max(initial=-1)) + 1,
        "count_ok": bool(count_ok),
        "objects": per_part,
        "worst_precision": min(v["precision"] for v in per_part.values()),
        "worst_recall": min(v["recall"] for v in per_part.values()),
    }
