"""The scene box the trainer spends its grid on, and how it was found, from the best evidence the data
set has (issue 25):

1. ``given``: ``--scene-box``;
2. ``data_set``: the data set's own box (nerftwin's ``scene_box``; not Blender's default cube or
   instant-ngp's ``aabb_scale``, which only say where the scene may be);
3. ``sparse_points``: the extent of the structure-from-motion points (``ply_file_path``);
4. ``coarse_pass``: DVGO's coarse geometry search: a coarse grid trained over the loose region for a
   few hundred steps on shrunk images; the box of its occupied space, with a margin. Where the images
   have silhouettes (RGBA, or masks used as alpha) their visual hull first shrinks the region;
5. ``visual_hull``: that hull's box alone, where no coarse pass is run or it finds nothing;
6. ``near_far`` / ``cameras``: forward-facing captures (LLFF's depth bounds) of a scene that reaches
   to the horizon (no uniform backdrop) and captures whose cameras look outwards keep the unbounded
   set-up (NDC; contraction: ``render.frame.make_frame``). A forward-facing capture of an object on a
   uniform backdrop is searched as above: inside the box of its views between the depth bounds, or,
   without depth bounds (nerfstudio, instant-ngp without ``aabb_scale``), inside the cube around the point
   its optical axes meet (``scene.bounds.converges``); views that do not converge stay unbounded.

The loose region is the format's default box where it has one, else a cube around the point the
cameras look at (``scene.bounds.loose_region``). The grid resolution follows the pixel footprint
(``grid_resolution``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch

from nerftwin.errors import InputError
from nerftwin.render.frame import SceneFrame, make_frame
from nerftwin.scene.bounds import (
    camera_layout,
    converges,
    frusta_box,
    loose_region,
    pixel_footprint,
    sparse_points_box,
    visual_hull_box,
)
from nerftwin.scene.dataset import Dataset

METHODS = ("given", "data_set", "sparse_points", "visual_hull", "coarse_pass", "near_far", "cameras")
COARSE_STEPS = 100
"""Optimisation steps of the coarse pass."""
COARSE_REFINE_STEPS = 30
"""Steps of a second pass, which starts from the first one's field over the smaller box (``CoarseSearch``)."""
COARSE_RESOLUTION = 32
"""Grid points along the longest side of the loose region in the coarse pass."""
COARSE_BATCH = 2048
"""Rays per step of the coarse pass."""
COARSE_STEP_RATIO = 0.5
"""Sample spacing along rays of the coarse pass, as a fraction of its grid spacing."""
COARSE_MAX_SIDE = 128
"""The coarse pass trains on images shrunk (by a whole factor) to at most this many pixels a side."""
COARSE_RAYS = 16384
"""Training rays the coarse pass renders to see where the scene is."""
COARSE_UNLIKE = 0.1
"""Only rays whose colour differs from the background by more than this (in any channel) count: a dark
fog renders a black backdrop as well as the background does, and says nothing about the scene."""
COARSE_PERCENTILE = 0.1
"""The coarse box leaves out this percentage of the ray ends on each side of each axis. Kept small: the rim of
a tabletop's floor, beyond the ring of cameras, is seen by few views at grazing angles and ends under 1 % of
the rays on a side (at 2 % the box cut a 1.2 m floor to 0.93 m, and the field painted the rest on its faces)."""
COARSE_SUPPORT_VIEWS = 3
"""A ray end counts only where ends of rays from at least this many views lie within one coarse grid spacing:
a floater fitted to one or two views' pixels is not a surface."""
COARSE_REFINE_SHARE = 0.75
"""When the first coarse pass's box is shorter than this share of the region searched (its grid spent mostly
on empty space: fewer than 24 of its 32 points along the scene), a second pass searches that box again."""
COARSE_MARGIN_VOXELS = 1.0
"""The coarse box is grown by this many coarse grid spacings on every side (a surface is a voxel thick)."""
BOX_MARGIN = 0.03
"""A found box (hull or coarse pass) is grown by this fraction of its longest side on every side."""
POINTS_PER_FOOTPRINT = 2.0
"""Grid points per pixel footprint (trilinear interpolation needs two per finest detail; the lego at
100² reaches 32 dB with 160 points, 1.8 per footprint, where one per footprint blurs it)."""
RESOLUTION_MIN = 64
"""The fewest grid points along the box's longest side, however large the pixels."""
BYTES_PER_GRID_POINT = 400
"""Peak bytes per final grid point of the fast model (grids, Adam moments, occupancy, upsampling copies)."""


GRID_MEMORY_DEFAULT = 2**30
"""Bytes the grid may take without ``--max-memory`` (fixed, so a run's grid does not depend on the machine)."""
GRID_MEMORY_SHARE = 0.25
"""Share of ``--max-memory`` the grid may take (the ray pool, images and exports need the rest)."""


def grid_memory_bytes(max_memory_gb: float) -> int:
    """The grid's memory budget: ``GRID_MEMORY_DEFAULT`` without a limit (0), else its ``GRID_MEMORY_SHARE``."""
    from nerftwin.resources import memory_limit_bytes

    return GRID_MEMORY_DEFAULT if max_memory_gb == 0 else int(GRID_MEMORY_SHARE * memory_limit_bytes(max_memory_gb))


@dataclass
class BoundsChoice:
    """Where the scene is, and how that was decided.

    Attributes:
        box: (2, 3) world box, or None where the scene is left unbounded (``method`` near_far / cameras).
        method: one of ``METHODS``.
        layout: the camera layout (``scene.bounds.LAYOUTS``).
        region: (2, 3) the loose world box searched (visual hull, coarse pass), else None.
        seconds: time spent finding it.
        passes: coarse passes run (``coarse_pass``: 1 or 2).
    """

    box: np.ndarray | None
    method: str
    layout: str
    region: np.ndarray | None = None
    seconds: float = 0.0
    passes: int = 0

    def describe(self) -> str:
        """One line for people: the box and its source."""
        reasons = {
            "given": "given by --scene-box",
            "data_set": "the data set's scene_box",
            "sparse_points": "the extent of the sparse SfM points",
            "visual_hull": "the visual hull of the silhouettes (alpha, masks or a uniform backdrop)",
            "coarse_pass": (
                f"a {COARSE_STEPS}-step coarse pass over the loose region"
                if self.passes < 2
                else f"a {COARSE_STEPS}-step coarse pass over the loose region, then {COARSE_REFINE_STEPS} steps"
                " over its box from its field"
            ),
            "near_far": "forward-facing cameras: between the depth bounds",
            "cameras": (
                "cameras looking outwards: the cameras' box, the rest contracted"
                if self.passes == 0
                else "a coarse pass found it filling the cube the cameras look into: the cameras' box, the rest"
                " contracted"
            ),
        }
        if self.box is None:
            took = f", {self.seconds:.1f} s" if self.seconds >= 0.05 else ""
            return f"scene: {reasons[self.method]} ({self.layout} cameras{took})"
        size = self.box[1] - self.box[0]
        sides = " × ".join(f"{s:.3g}" for s in size)
        text = f"scene box {_fmt(self.box[0])} – {_fmt(self.box[1])} ({sides}) from {reasons[self.method]}"
        took = f", {self.seconds:.1f} s" if self.seconds >= 0.05 else ""
        return text + f" ({self.layout} cameras{took})"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (``config.json``'s ``bounds``)."""
        return {
            "box": None if self.box is None else self.box.tolist(),
            "method": self.method,
            "layout": self.layout,
            "region": None if self.region is None else self.region.tolist(),
            "seconds": round(self.seconds, 3),
            "passes": self.passes,
        }


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.3g}" for x in v) + ")"


def silhouette_source(dataset: Dataset, mask_mode: str) -> Callable[[int], np.ndarray] | None:
    """frame → (H, W) bool silhouette: alpha, a mask used as alpha, or the pixels unlike a uniform backdrop
    (``backdrop_silhouettes``); None when the images have none of these."""
    first = dataset.alpha(0)
    if first is not None and float(first.min()) < 0.5:
        return lambda i: _alpha_or_full(dataset, i) > 0.5
    if mask_mode == "alpha" and all(p is not None for p in dataset.mask_paths):
        return lambda i: np.asarray(dataset.mask(i), dtype=bool)
    return backdrop_silhouettes(dataset)


BACKDROP_UNIFORM = 0.8
"""The images' borders show one backdrop when this share of their pixels lies within ``BACKDROP_TOLERANCE``
of the border's median colour (a sweep, velvet, a rendered background): the rest is a silhouette."""
BACKDROP_TOLERANCE = 0.1
"""Largest channel difference from the backdrop colour of a backdrop pixel."""
BACKDROP_FLAT = 0.02
"""A backdrop is a colour, not a surface, when its border pixels lie (median, largest channel) within this of
its colour: a rendered background or a studio's sweep is flat (0; temple's black velvet 0), a textured
green-screen floor is not (0.03), and carving it away as empty space cuts the scene its views show."""


def backdrop_silhouettes(dataset: Dataset, frames: np.ndarray | None = None) -> Callable[[int], np.ndarray] | None:
    """frame → (H, W) bool pixels unlike the backdrop, when the images' borders show one uniform, flat
    backdrop (``BACKDROP_UNIFORM``, ``BACKDROP_FLAT``); else None. Looks at ``frames`` (default: every 4th
    frame) to decide."""
    frames = np.arange(0, len(dataset), 4) if frames is None else frames
    ring = []
    for i in frames:
        image = dataset.image(int(i))
        ring.append(np.concatenate([image[0], image[-1], image[:, 0], image[:, -1]]))
    border = np.concatenate(ring)
    colour = np.median(border, axis=0)
    difference = np.abs(border - colour).max(axis=1)
    if np.mean(difference <= BACKDROP_TOLERANCE) < BACKDROP_UNIFORM or not _flat(difference):
        return None
    return lambda i: np.abs(dataset.image(i) - colour).max(axis=2) > BACKDROP_TOLERANCE


def _flat(difference: np.ndarray) -> bool:
    """True when the border pixels within ``BACKDROP_TOLERANCE`` of a colour (their largest channel differences
    from it, (N,)) lie within ``BACKDROP_FLAT`` of it (median): the colour is a backdrop's, not a textured surface's."""
    near = difference[difference <= BACKDROP_TOLERANCE]
    return len(near) > 0 and float(np.median(near)) <= BACKDROP_FLAT


def backdrop_is_flat(pool: Any, colour: torch.Tensor) -> bool:
    """True when ``colour`` (3,), the colour most border pixels of a ``RayPool`` share (``train.step.backdrop_colour``),
    is a flat backdrop's (``_flat``): a forward view of a tabletop whose floor fills every border has none, and a
    learned background started from the floor's colour lets the floor go empty."""
    from nerftwin.train.step import BACKDROP_SAMPLES, _border_pixels

    difference = (_border_pixels(pool, BACKDROP_SAMPLES) - colour).abs().amax(dim=1)
    return _flat(difference.cpu().numpy())


def _alpha_or_full(dataset: Dataset, i: int) -> np.ndarray:
    alpha = dataset.alpha(i)
    if alpha is None:
        return np.ones((int(dataset.cameras.height[i]), int(dataset.cameras.width[i])), np.float32)
    return alpha


def sparse_points_file(dataset: Dataset) -> np.ndarray | None:
    """(N, 3) the data set's sparse SfM points (``ply_file_path``), or None."""
    from nerftwin.io.paths import resolve_inside
    from nerftwin.io.ply import read_ply

    name = dataset.metadata.get("ply_file_path")
    if not name:
        return None
    path = resolve_inside(dataset.root, str(name), what="ply_file_path")
    if not path.is_file():
        return None
    xyz = read_ply(path).xyz.astype(np.float64)
    return xyz if len(xyz) >= 4 else None


def find_bounds(
    dataset: Dataset,
    mask_mode: str = "loss",
    given: np.ndarray | None = None,
    coarse: Callable[[np.ndarray], np.ndarray | None] | None = None,
    status: Callable[[str], None] = lambda message: None,
) -> BoundsChoice:
    """Decide the scene box (see the module docstring for the order).

    Args:
        given: (2, 3) world box from the user (``--scene-box``), or None.
        coarse: region (2, 3) → box found by a coarse pass (a ``CoarseSearch`` with the run's settings),
            or None to skip that step.
    """
    layout = camera_layout(dataset.cameras)
    if given is not None:
        box = np.asarray(given, dtype=np.float64)
        if box.shape != (2, 3) or not np.all(box[1] > box[0]):
            raise InputError(
                f"--scene-box must be min_x,min_y,min_z,max_x,max_y,max_z with max > min, got {box.ravel().tolist()}"
            )
        return BoundsChoice(box, "given", layout)
    if dataset.scene_box is not None and not dataset.scene_box_is_loose:
        return BoundsChoice(np.asarray(dataset.scene_box, dtype=np.float64), "data_set", layout)
    forward = layout == "forward" and dataset.near_far is not None  # with a uniform backdrop, searched like an object
    # forward views with neither depth bounds nor a box: an object on a backdrop they converge on is searched like one
    open_ended = layout == "forward" and dataset.near_far is None and dataset.scene_box is None
    looked_at = open_ended and converges(dataset.cameras)
    read = forward or looked_at
    silhouettes = silhouette_source(dataset, mask_mode) if read else None
    if forward and silhouettes is None:
        return BoundsChoice(None, "near_far", layout)  # a scene reaching to the horizon: NDC
    if (open_ended and not looked_at) or (layout == "outward" and dataset.scene_box is None):
        return BoundsChoice(None, "cameras", layout)
    # converging views with no backdrop to cut the scene out: bounded only where it lies inside the cube they meet in
    must_fit = open_ended and silhouettes is None
    start = time.perf_counter()
    sparse = sparse_points_file(dataset)
    if sparse is not None:
        return BoundsChoice(sparse_points_box(sparse), "sparse_points", layout, seconds=time.perf_counter() - start)
    region = _loose_region(dataset, layout)
    if silhouettes is None and not read and layout != "outward":  # read only now: SfM points need no images
        silhouettes = silhouette_source(dataset, mask_mode)
    method = "data_set" if dataset.scene_box is not None else "near_far" if forward else "cameras"
    if silhouettes is not None:
        status("finding the scene: the visual hull of the silhouettes")
        hull = visual_hull_box(dataset.cameras, silhouettes, region)
        if hull is not None:  # the hull bounds the coarse pass: cameras from one side leave it open behind surfaces
            region, method = _grow(hull, region), "visual_hull"
    if coarse is not None:
        status(f"finding the scene: a {COARSE_STEPS}-step coarse pass")
        box, passes = coarse(region), 1
        inside = box is not None and (box[1] - box[0]).max() < COARSE_REFINE_SHARE * (region[1] - region[0]).max()
        if must_fit and not inside:  # the scene fills the cube the views meet in, and may reach the horizon
            return BoundsChoice(None, "cameras", layout, seconds=time.perf_counter() - start, passes=1)
        if inside:
            status(f"finding the scene: a second {COARSE_REFINE_STEPS}-step coarse pass over the box the first found")
            searched = _grow(box, region)  # the first pass's grid was mostly empty space: search its box again
            again, passes = coarse(searched), 2
            box = box if again is None else np.stack([np.maximum(again[0], box[0]), np.minimum(again[1], box[1])])
        if box is not None:
            took = time.perf_counter() - start
            return BoundsChoice(_grow(box, region), "coarse_pass", layout, region, took, passes)
    if method in ("cameras", "near_far"):
        return BoundsChoice(None, method, layout)
    return BoundsChoice(region, method, layout, region, time.perf_counter() - start)


def _loose_region(dataset: Dataset, layout: str) -> np.ndarray:
    """Where to look: for forward cameras with depth bounds, the box of their views between them;
    instant-ngp's ``aabb_scale`` cube; else the cube the cameras film, where their axes meet (Blender's
    default cube is a convention its own scenes keep, not evidence about this one: of a forward Blender
    capture 2.6 m across and 1.3 m off the origin, 44 % lay outside it along x; one 0.29 m across spanned a
    tenth of its side)."""
    if layout == "forward" and dataset.near_far is not None:
        return frusta_box(dataset.cameras, dataset.near_far)
    convention = dataset.format == "blender" and (layout == "inward" or converges(dataset.cameras))
    if dataset.scene_box is not None and not convention:
        return np.asarray(dataset.scene_box, dtype=np.float64)
    return loose_region(dataset.cameras)


def _grow(box: np.ndarray, region: np.ndarray) -> np.ndarray:
    """``box`` grown by ``BOX_MARGIN`` of its longest side, kept inside ``region``."""
    pad = BOX_MARGIN * float((box[1] - box[0]).max())
    return np.stack([np.maximum(box[0] - pad, region[0]), np.minimum(box[1] + pad, region[1])])


@dataclass
class CoarsePass:
    """What a coarse pass found: ``box`` (2, 3) world box or None, and the trained coarse ``model`` (a ``FastModel``)
    in its normalised ``frame`` (the fine grid starts from it: ``train.warm_start``)."""

    box: np.ndarray | None
    model: Any
    frame: SceneFrame


class CoarseSearch:
    """``find_bounds``'s ``coarse`` step: region (2, 3) → box (2, 3) or None. The first pass trains
    ``COARSE_STEPS`` from scratch; a later one starts from the pass before's field over the smaller box it
    found and trains ``COARSE_REFINE_STEPS`` (the geometry is known, only the finer grid is new: its box
    meets the 100-step pass's in an IoU of 0.85–0.91 where two seeds of that pass meet in 0.94–0.97, for
    a third of the time). ``passes`` keeps every pass, the fine grid starts from the last one's field."""

    def __init__(self, dataset: Dataset, mask_mode: str, background: str, device: torch.device, seed: int = 0):
        self.dataset = dataset
        self.mask_mode = mask_mode
        self.background = background
        self.device = device
        self.seed = seed
        self.passes: list[CoarsePass] = []

    def __call__(self, region: np.ndarray) -> np.ndarray | None:
        start = self.passes[-1] if self.passes else None
        steps = COARSE_STEPS if start is None else COARSE_REFINE_STEPS
        found = coarse_pass(self.dataset, region, self.mask_mode, self.background, self.device, self.seed, start, steps)
        self.passes.append(found)
        return found.box


def coarse_pass(
    dataset: Dataset,
    region: np.ndarray,
    mask_mode: str,
    background: str,
    device: torch.device,
    seed: int = 0,
    start: CoarsePass | None = None,
    steps: int = COARSE_STEPS,
) -> CoarsePass:
    """DVGO's coarse geometry search: a coarse grid over ``region`` trained for ``steps`` steps on shrunk images
    (from scratch, or from ``start``'s field: ``train.warm_start``); the (2, 3) world box of where
    ``COARSE_RAYS`` of its training rays end (their median depth, on rays it renders at least half opaque whose
    colour is not the background's, where rays of ``COARSE_SUPPORT_VIEWS`` views end), between the
    ``COARSE_PERCENTILE``-th and (100 − it)-th point on each axis (None when fewer than 4 rays do), with the
    trained model.

    Opaque images whose borders show a flat backdrop are fitted with a learned background colour, started
    from it (so the box's faces need not paint the world beyond); images with alpha, and opaque ones whose
    borders show only the scene (a textured floor to the edges: ``backdrop_is_flat``), with ``background``,
    so that what they show must be in the grid. Where rays end, not what is dense, is
    the evidence: fog the images never see through (behind a floor, outside every view) stays out.
    """
    from nerftwin.field.fast import FastConfig, FastModel
    from nerftwin.train.config import DEFAULT_LR
    from nerftwin.train.rays import build_ray_pool
    from nerftwin.train.step import backdrop_colour, train_step

    region = np.asarray(region, dtype=np.float64)
    frame = make_frame(dataset.cameras.c2w, region, None, "none")
    side = int(max(dataset.cameras.width.max(), dataset.cameras.height.max()))
    downscale = max(1, math.ceil(side / COARSE_MAX_SIDE))
    pool = build_ray_pool(dataset, dataset.split("train"), frame, downscale, mask_mode, device)
    colour = backdrop_colour(pool) if pool.opaque else None
    flat_backdrop = colour is not None and backdrop_is_flat(pool, colour)  # else every pixel shows the scene
    background = "learned" if flat_backdrop else (background if background in ("white", "black") else "white")
    torch.manual_seed(seed)
    model = FastModel(
        FastConfig(
            resolution=COARSE_RESOLUTION,
            resolution_start=COARSE_RESOLUTION,
            upsample_steps=(),
            keep_faces=False,
            step_ratio=COARSE_STEP_RATIO,
        ),
        "none",
    )
    model.set_box(frame.box_min, frame.box_max)
    model = model.to(device)
    if flat_backdrop:
        with torch.no_grad():
            model.background_logit.copy_(torch.logit(colour.clamp(0.02, 0.98)))
    if start is not None:
        from nerftwin.train.warm_start import warm_start

        warm_start(model, frame, start.model, start.frame)
        if flat_backdrop and hasattr(start.model, "background_logit"):
            with torch.no_grad():
                model.background_logit.copy_(start.model.background_logit)
    optimizer = model.make_optimizer(DEFAULT_LR)
    batch_gen = torch.Generator().manual_seed(seed)
    sample_gen = torch.Generator(device=device).manual_seed(seed + 1)
    model.train()
    for step in range(steps):
        model.before_step(step)
        train_step(model, optimizer, pool, None, COARSE_BATCH, background, frame, batch_gen, sample_gen, device)
    model.eval()
    index = torch.randperm(len(pool), generator=batch_gen)[:COARSE_RAYS].to(device)
    with torch.no_grad():
        white = torch.ones(len(index), 3, device=device)
        origins, directions, near, far = pool.rays(index)
        out = model.render_rays(
            origins,
            directions,
            near,
            far,
            white,
            spacing=frame.spacing,
            perturb=False,
        )
    fixed = torch.full((3,), 0.0 if background == "black" else 1.0, device=device)
    behind = model.learned_background() if flat_backdrop else fixed
    target = pool.target(index, behind.expand(len(index), 3))
    unlike = (target - behind).abs().amax(dim=1) > COARSE_UNLIKE  # a pixel the background cannot explain
    ends = (out["accumulation"] >= 0.5) & unlike
    points = origins[ends] + directions[ends] * out["depth_median"][ends][:, None]
    world = frame.points_to_world(points.cpu().numpy().astype(np.float64))
    spacing = float((region[1] - region[0]).max()) / (COARSE_RESOLUTION - 1)
    views = pool.locate(index[ends])[0].cpu().numpy()
    world = world[seen_by_views(world, views, spacing, COARSE_SUPPORT_VIEWS)]
    if len(world) < 4:
        return CoarsePass(None, model, frame)
    lo, hi = np.percentile(world, COARSE_PERCENTILE, axis=0), np.percentile(world, 100.0 - COARSE_PERCENTILE, axis=0)
    lo, hi = lo - COARSE_MARGIN_VOXELS * spacing, hi + COARSE_MARGIN_VOXELS * spacing
    return CoarsePass(np.stack([np.maximum(lo, region[0]), np.minimum(hi, region[1])]), model, frame)


def seen_by_views(points: np.ndarray, views: np.ndarray, radius: float, need: int) -> np.ndarray:
    """(N,) True where the points (N, 3) within ``radius`` (per axis) of a point, itself included, come from at
    least ``need`` distinct ``views`` (N,) int.

    One nearest-neighbour query of every point against each view's points, counting the views with one within
    ``radius``: a fixed cost per point, where listing every neighbour (a floor seen by 70 views) took 4 s for
    16 k points."""
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    count = np.zeros(len(points), dtype=np.int64)
    bound = radius * (1.0 + 1e-9)  # the query keeps distances below its bound: keep those equal to radius
    for view in np.unique(views):
        mine = points[views == view]
        distance, _ = cKDTree(mine).query(points, k=1, p=np.inf, distance_upper_bound=bound)
        count += np.isfinite(distance)
    return count >= need


def grid_resolution(
    box: np.ndarray, cameras: Any, downscale: int, max_memory_bytes: int, n_sh: int = 4
) -> tuple[int, str]:
    """Grid points along ``box``'s longest side: ``POINTS_PER_FOOTPRINT`` per pixel footprint at the typical camera
    distance (``scene.bounds.pixel_footprint`` at training resolution), at least ``RESOLUTION_MIN``,
    at most what ``max_memory_bytes`` holds at ``BYTES_PER_GRID_POINT``; and why, in words."""
    from nerftwin.train.rays import training_cameras

    box = np.asarray(box, dtype=np.float64)
    size = box[1] - box[0]
    footprint = pixel_footprint(training_cameras(cameras, downscale), box.mean(axis=0))
    wanted = int(math.ceil(POINTS_PER_FOOTPRINT * float(size.max()) / footprint))
    why = f"pixel footprint {footprint:.3g} at the cameras' median distance"
    return _fit(wanted, size, max_memory_bytes, n_sh, why)


def ndc_resolution(width_px: int, extent: np.ndarray, max_memory_bytes: int, n_sh: int = 4) -> tuple[int, str]:
    """Grid points across an NDC box (half-sides ``extent`` (3,), 1 across the image width): ``POINTS_PER_FOOTPRINT``
    per pixel of the reference camera's ``width_px`` (at training resolution), within the memory budget."""
    wanted = int(math.ceil(POINTS_PER_FOOTPRINT * width_px))
    size = 2.0 * np.asarray(extent, dtype=np.float64)
    return _fit(wanted, size, max_memory_bytes, n_sh, f"{width_px}-pixel-wide images in NDC")


def _fit(wanted: int, size: np.ndarray, max_memory_bytes: int, n_sh: int, why: str) -> tuple[int, str]:
    """``wanted`` points along the longest of ``size`` (3,), within [RESOLUTION_MIN, what the memory holds]."""
    shape_ratio = float(np.prod(size / size.max()))
    per_point = BYTES_PER_GRID_POINT * (1 + 3 * n_sh) / 13.0
    cap = int((max_memory_bytes / per_point / max(shape_ratio, 1e-3)) ** (1.0 / 3.0))
    resolution = max(RESOLUTION_MIN, min(wanted, cap))
    if wanted > cap:
        why += f", capped by the memory budget ({max_memory_bytes / 2**30:.1f} GB)"
    elif wanted < RESOLUTION_MIN:
        why += f", raised to the minimum {RESOLUTION_MIN}"
    return resolution, why
