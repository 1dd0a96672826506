"""Synthetic captures in the formats users bring, and a randomised family with the true scene box.

Formats (``FORMATS``), each beside the same ground truth under ``gt/``:

- ``blender``: ``transforms_{train,val,test}.json`` and RGBA PNGs whose alpha is 1 where the pixel
  centre's ray hits geometry (label > 0) and 0 where it sees the background, as NeRF-synthetic
  ships; no ``transforms.json`` and no scene box in any file.
- ``llff``: ``poses_bounds.npy`` (per image a 3×5 [down, right, back | t | h, w, f] matrix and
  near, far) and ``images/`` named in order.
- ``instant_ngp``: ``transforms.json`` with instant-ngp's ``aabb_scale``, ``scale`` and ``offset``
  (and nerfstudio's camera keys), no nerftwin ``scene_box``.
- ``nerfstudio``: nerfstudio's ``transforms.json`` with ``{split}_filenames``, no scene box.

Layouts (``LAYOUTS``): ``orbit`` (the scene's own path of ``scenes.CAMERA_PATHS``: a 360° orbit,
or the room's walk-through) and ``forward`` (LLFF style: cameras on a small spiral in a plane in
front of the scene, all looking at one point).

``random_capture(seed)`` draws a ``CaptureSpec`` (scene kind, a uniform scale that makes the true
extent 0.2–3 m, image size, view count, layout, placement jitter); ``write_random_capture``
renders it. Every capture writes ``gt/scene.json`` with the true ``scene_box`` and the tight
``extent`` (union of the objects' bounds), ``gt/points.ply``, ``gt/cameras.npz``, ``gt/depth.npz``,
``gt/labels/`` and ``gt/masks/`` (see ``writer.py``).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from nerftwin.cameras import Cameras, focal_from_fov, look_at
from nerftwin.errors import InputError
from nerftwin.io.atomic import atomic_path, write_json_atomic
from nerftwin.io.images import IMAGE_SUFFIXES
from nerftwin.io.transforms import SPLITS, write_blender, write_transforms
from nerftwin.scene.dataset import holdout_splits
from nerftwin.synthetic.scene import Scene
from nerftwin.synthetic.scenes import CAMERA_PATHS, OBJECT_AXIS, SCENES, build_scene, camera_path
from nerftwin.synthetic.similarity import scale_object, scale_scene, scene_extent, similarity_matrix
from nerftwin.synthetic.writer import GT_DENSITY, foreground_labels, render_views, write_gt_points

FORMATS = ("blender", "llff", "instant_ngp", "nerfstudio")
LAYOUTS = ("orbit", "forward")
RANDOM_SCENES = ("tabletop", "object")
EXTENT_RANGE = (0.2, 3.0)
"""Largest side of the random family's true extent, metres (drawn log-uniform)."""
SIZE_RANGE = (100, 400)
VIEWS_RANGE = (40, 80)
AABB_SCALES = (1, 2, 4)
NEAR_FAR_WIDEN = (0.9, 1.1)
"""LLFF bounds: near = 0.9 × the nearest and far = 1.1 × the farthest rendered depth of the image."""
_MARKERS = {
    "blender": [f"transforms_{s}.json" for s in SPLITS],
    "llff": ["poses_bounds.npy"],
    "instant_ngp": ["transforms.json"],
    "nerfstudio": ["transforms.json"],
}


@dataclass(frozen=True)
class ForwardPath:
    """An LLFF-style forward-facing capture: a spiral of eyes in the plane facing the target.

    Attributes:
        fov_deg: full horizontal field of view.
        target: (3,) the point every camera looks at.
        distance: from the target to the spiral's centre.
        azimuth_deg, elevation_deg: direction from the target to the spiral's centre.
        spread: radius of the spiral as a fraction of ``distance``.
        depth_spread: back-and-forth motion along the view axis, a fraction of ``distance``.
        turns: turns of the spiral.
    """

    fov_deg: float
    target: tuple[float, float, float]
    distance: float
    azimuth_deg: float
    elevation_deg: float
    spread: float = 0.22
    depth_spread: float = 0.05
    turns: float = 2.0


FORWARD_PATHS = {
    "tabletop": ForwardPath(
        fov_deg=50.0, target=CAMERA_PATHS["tabletop"].center, distance=0.55, azimuth_deg=-90.0, elevation_deg=35.0
    ),
    "object": ForwardPath(fov_deg=40.0, target=(0.0, 0.0, 0.0), distance=1.0, azimuth_deg=-60.0, elevation_deg=20.0),
}
"""Forward-facing paths: the tabletop seen from the front (its wall behind), the part across its long axis."""


def forward_cameras(path: ForwardPath, n_views: int, size: int) -> Cameras:
    """``n_views`` square ``size``-pixel cameras on ``path``'s spiral, in filming order.

    Eye ``i`` lies at radius ``spread * distance * sqrt((i + 0.5) / n)`` (an even cover of the disc)
    and angle ``2π turns i / n`` around the spiral's centre, moved ``depth_spread`` along the axis.
    """
    if n_views < 1:
        raise InputError(f"the number of views must be at least 1, got {n_views}")
    if size < 8:
        raise InputError(f"the image size must be at least 8 pixels, got {size}")
    target = np.asarray(path.target, dtype=np.float64)
    az, el = np.deg2rad(path.azimuth_deg), np.deg2rad(path.elevation_deg)
    back = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    poses = []
    for i in range(n_views):
        phase = i / n_views
        angle = 2.0 * np.pi * path.turns * phase
        radius = path.spread * path.distance * np.sqrt((i + 0.5) / n_views)
        along = path.depth_spread * path.distance * np.sin(2.0 * np.pi * phase)
        eye = target + (path.distance + along) * back + radius * (np.cos(angle) * right + np.sin(angle) * up)
        poses.append(look_at(eye, target))
    focal = focal_from_fov(np.deg2rad(path.fov_deg), size)
    return Cameras(np.stack(poses), focal, focal, size / 2.0, size / 2.0, size, size)


def capture_path(name: str, n_views: int, size: int, layout: str = "orbit") -> Cameras:
    """Cameras of scene ``name``: its own path (``orbit``) or the forward-facing one (``forward``)."""
    if layout not in LAYOUTS:
        raise InputError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    if layout == "orbit":
        return camera_path(name, n_views, size)
    if name not in FORWARD_PATHS:
        raise InputError(f"the {name!r} scene has no forward-facing path; choose one of {', '.join(FORWARD_PATHS)}")
    return forward_cameras(FORWARD_PATHS[name], n_views, size)


def path_center(name: str, layout: str) -> np.ndarray:
    """(3,) the point the scene's ``layout`` path circles or faces."""
    centre = FORWARD_PATHS[name].target if layout == "forward" else CAMERA_PATHS[name].center
    return np.asarray(centre, dtype=np.float64)


def llff_near_far(depth: np.ndarray, widen: tuple[float, float] = NEAR_FAR_WIDEN) -> np.ndarray:
    """(N, 2) LLFF near and far bounds from rendered depth (N, H, W) along the optical axis (inf = miss).

    Near is ``widen[0]`` × the image's smallest finite depth, far ``widen[1]`` × its largest; an
    image that sees no geometry takes the bounds of all images together.
    """
    depth = np.asarray(depth, dtype=np.float64)
    if depth.ndim != 3 or len(depth) == 0:
        raise InputError(f"depth must have shape (N, H, W) with N >= 1, got {depth.shape}")
    if not 0.0 < widen[0] <= 1.0 <= widen[1]:
        raise InputError(f"widen must be (near factor <= 1, far factor >= 1), got {widen}")
    finite = np.isfinite(depth) & (depth > 0)
    if not finite.any():
        raise InputError("no view sees any geometry: LLFF bounds need depth")
    flat = np.where(finite, depth, np.nan).reshape(len(depth), -1)
    seen = finite.reshape(len(depth), -1).any(axis=1)
    lo = np.full(len(depth), np.nanmin(flat))
    hi = np.full(len(depth), np.nanmax(flat))
    lo[seen] = np.nanmin(flat[seen], axis=1)
    hi[seen] = np.nanmax(flat[seen], axis=1)
    return np.stack([widen[0] * lo, widen[1] * hi], axis=1)


def opengl_to_llff(c2w: np.ndarray) -> np.ndarray:
    """(N, 3, 4) LLFF [down, right, back | t] from OpenGL [right, up, back | t] (N, 4, 4) or (N, 3, 4).

    The inverse of ``io.llff.llff_to_opengl``.
    """
    c2w = np.asarray(c2w, dtype=np.float64)[:, :3]
    return np.concatenate([-c2w[:, :, 1:2], c2w[:, :, 0:1], c2w[:, :, 2:4]], axis=2)


def write_llff(
    root: str | os.PathLike[str], cameras: Cameras, image_paths: Sequence[str | os.PathLike[str]], near_far: np.ndarray
) -> Path:
    """Write an LLFF folder: ``poses_bounds.npy`` and the images in ``images/``.

    Images already in ``root/images`` whose names sort in camera order are kept as they are; any
    others are copied to ``images/frame_00000.png``... so that readers, which sort by name, pair
    them with the right rows.

    Args:
        cameras: (N) pinhole cameras of one size, square pixels, principal point at the centre.
        image_paths: (N) image files, in camera order.
        near_far: (N, 2) per-image near and far scene depth (0 < near < far).

    Returns:
        The path of ``poses_bounds.npy``.
    """
    root = Path(root)
    n = len(cameras)
    sources = [Path(p) for p in image_paths]
    if len(sources) != n:
        raise InputError(f"{len(sources)} images for {n} cameras")
    bounds = np.asarray(near_far, dtype=np.float64)
    ordered = bounds.shape == (n, 2) and bool(((bounds[:, 0] > 0) & (bounds[:, 1] > bounds[:, 0])).all())
    if not ordered or not np.isfinite(bounds).all():
        raise InputError(f"near_far must be (N, 2) = ({n}, 2) finite with 0 < near < far, got shape {bounds.shape}")
    if cameras.has_distortion:
        raise InputError("LLFF stores pinhole cameras only; undistort the images first")
    if not np.allclose(cameras.fx, cameras.fy):
        raise InputError("LLFF stores one focal length per image: the cameras need square pixels (fx == fy)")
    if not (np.allclose(cameras.cx, cameras.width / 2.0) and np.allclose(cameras.cy, cameras.height / 2.0)):
        raise InputError("LLFF has no principal point: the cameras need it at the image centre")
    if len(set(cameras.width.tolist())) != 1 or len(set(cameras.height.tolist())) != 1:
        raise InputError("LLFF readers take every image at the first image's size: the cameras need one size")
    for src in sources:
        if not src.is_file():
            raise InputError(f"image not found: {src}")
    folder = root / "images"
    folder.mkdir(parents=True, exist_ok=True)
    present = sorted(p.resolve() for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if [p.resolve() for p in sources] != present:
        digits = max(5, len(str(n - 1)))
        targets = [folder / f"frame_{i:0{digits}d}{src.suffix.lower()}" for i, src in enumerate(sources)]
        others = set(present) - {t.resolve() for t in targets}
        if others:
            raise InputError(
                f"{folder} holds other images ({sorted(others)[0].name}, ...), which LLFF readers "
                "would pair with the poses; write into an empty folder"
            )
        for src, target in zip(sources, targets):
            if src.resolve() != target.resolve():
                with atomic_path(target) as tmp:
                    shutil.copyfile(src, tmp)
    hwf = np.stack([cameras.height, cameras.width, cameras.fx], axis=1).astype(np.float64)[:, :, None]
    matrices = np.concatenate([opengl_to_llff(cameras.c2w), hwf], axis=2)
    raw = np.concatenate([matrices.reshape(n, 15), bounds], axis=1)
    path = root / "poses_bounds.npy"
    with atomic_path(path) as tmp:
        np.save(tmp, raw)
    return path


def instant_ngp_params(scene_box: np.ndarray, margin: float = 1.1) -> tuple[float, np.ndarray]:
    """instant-ngp ``scale`` and (3,) ``offset`` that put ``scene_box`` (2, 3) in the middle of the unit cube.

    instant-ngp maps a world point p to ``p * scale + offset`` and bounds the scene by the cube of
    side ``aabb_scale`` centred on 0.5; with these values the box's longest side spans
    ``1 / margin`` of the unit cube, so every ``aabb_scale`` >= 1 reads back a cube that holds it.
    """
    box = np.asarray(scene_box, dtype=np.float64)
    if box.shape != (2, 3) or not (box[1] > box[0]).all():
        raise InputError(f"scene_box must be (2, 3) with min < max, got {box.tolist()}")
    if margin <= 1.0:
        raise InputError(f"margin must exceed 1, got {margin}")
    scale = 1.0 / (margin * float((box[1] - box[0]).max()))
    return scale, 0.5 - scale * box.mean(axis=0)


def write_instant_ngp(
    path: str | os.PathLike[str],
    cameras: Cameras,
    file_paths: list[str],
    aabb_scale: int,
    scale: float,
    offset: Sequence[float] | np.ndarray,
) -> Path:
    """Write instant-ngp's ``transforms.json``: nerfstudio's camera keys plus ``aabb_scale``, ``scale``,
    ``offset`` and ``camera_angle_x`` / ``camera_angle_y`` (shared intrinsics only), no ``scene_box``.

    Args:
        file_paths: (N) image paths relative to the file's folder.
        aabb_scale: side of the scene cube in instant-ngp units, a power of two from 1 to 128.
        scale, offset: instant-ngp's map p -> p * scale + offset ((3,) or one number) of world points.
    """
    if int(aabb_scale) != aabb_scale or aabb_scale < 1 or aabb_scale > 128 or int(aabb_scale) & (int(aabb_scale) - 1):
        raise InputError(f"instant-ngp takes aabb_scale as a power of two from 1 to 128, got {aabb_scale}")
    shift = np.broadcast_to(np.asarray(offset, dtype=np.float64), (3,))
    if not np.isfinite(scale) or scale <= 0 or not np.isfinite(shift).all():
        raise InputError(f"instant-ngp scale must be positive and offset finite, got {scale} and {shift.tolist()}")
    extra: dict[str, Any] = {"aabb_scale": int(aabb_scale), "scale": float(scale), "offset": [float(v) for v in shift]}
    shared = np.allclose(cameras.fx, cameras.fx[0]) and np.allclose(cameras.fy, cameras.fy[0])
    if shared and len(set(cameras.width.tolist())) == 1 and len(set(cameras.height.tolist())) == 1:
        extra["camera_angle_x"] = float(2.0 * np.arctan(0.5 * cameras.width[0] / cameras.fx[0]))
        extra["camera_angle_y"] = float(2.0 * np.arctan(0.5 * cameras.height[0] / cameras.fy[0]))
    return write_transforms(path, cameras, file_paths, extra=extra)


@dataclass
class CaptureResult:
    """A written synthetic capture.

    Attributes:
        root: the data folder.
        format: one of ``FORMATS``.
        cameras: (N) the true cameras, in image order (``images/frame_00000.png`` ...).
        scene_box: (2, 3) the scene's true scene box.
        extent: (2, 3) tight box of the geometry (union of the objects' bounds).
        n_gt_points: ground-truth surface samples written.
        spec: the drawn spec of a random capture, else None.
    """

    root: Path
    format: str
    cameras: Cameras
    scene_box: np.ndarray
    extent: np.ndarray
    n_gt_points: int
    spec: "CaptureSpec | None" = None


def _check_out(root: Path, fmt: str) -> None:
    if fmt not in FORMATS:
        raise InputError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    ours = set(_MARKERS[fmt])
    stale = [name for names in _MARKERS.values() for name in names if name not in ours and (root / name).exists()]
    if stale:
        raise InputError(
            f"{root} already holds {stale[0]} of another format, which loaders would read first; "
            "write into an empty folder"
        )


def write_scene_capture(
    scene: Scene,
    cameras: Cameras,
    out: str | os.PathLike[str],
    fmt: str,
    density: float,
    seed: int = 0,
    supersample: int = 2,
    aabb_scale: int = 1,
    description: dict[str, Any] | None = None,
    on_view: Callable[[int, int], None] | None = None,
) -> CaptureResult:
    """Render ``scene`` from ``cameras`` into ``out`` in format ``fmt`` with the ground truth under ``gt/``.

    Args:
        density: ground-truth surface samples per square world unit.
        seed: seed of the ground-truth surface sampling.
        aabb_scale: instant-ngp's ``aabb_scale`` (``instant_ngp`` only; scale and offset come from
            ``instant_ngp_params(scene.scene_box)``).
        description: further keys for ``gt/scene.json``.
    """
    if supersample < 1:
        raise InputError(f"supersample must be at least 1, got {supersample}")
    root = Path(out)
    _check_out(root, fmt)
    root.mkdir(parents=True, exist_ok=True)
    n = len(cameras)
    foreground = foreground_labels(scene)
    image_names = [f"images/frame_{i:05d}.png" for i in range(n)]
    depth, _ = render_views(
        scene, cameras, root, image_names, foreground, supersample=supersample, on_view=on_view, alpha=fmt == "blender"
    )
    splits = holdout_splits(n)
    if fmt == "blender":
        write_blender(root, cameras, [root / p for p in image_names], splits)
    elif fmt == "llff":
        write_llff(root, cameras, [root / p for p in image_names], llff_near_far(depth))
    elif fmt == "instant_ngp":
        scale, offset = instant_ngp_params(scene.scene_box)
        write_instant_ngp(root / "transforms.json", cameras, image_names, aabb_scale, scale, offset)
    else:
        names = {f"{s}_filenames": [image_names[int(i)] for i in splits[s]] for s in SPLITS}
        write_transforms(root / "transforms.json", cameras, image_names, extra=names)
    n_gt_points = write_gt_points(root / "gt" / "points.ply", scene, density, np.random.default_rng(seed))
    with atomic_path(root / "gt" / "cameras.npz") as tmp:
        np.savez_compressed(
            tmp,
            c2w=cameras.c2w,
            fx=cameras.fx,
            fy=cameras.fy,
            cx=cameras.cx,
            cy=cameras.cy,
            width=cameras.width,
            height=cameras.height,
            image_names=np.array(image_names),
        )
    extent = scene_extent(scene)
    info = scene.describe()
    fg_extent = scene_extent(scene, [int(k) - 1 for k in foreground]).tolist() if len(foreground) else None
    info.update(
        {
            "format": fmt,
            "n_views": n,
            "size": int(cameras.width[0]),
            "seed": seed,
            "foreground_labels": foreground.tolist(),
            "gt_density_per_m2": density,
            "extent": extent.tolist(),
            "foreground_extent": fg_extent,
        }
    )
    info.update(description or {})
    write_json_atomic(root / "gt" / "scene.json", info)
    return CaptureResult(root, fmt, cameras, np.asarray(scene.scene_box, dtype=np.float64).copy(), extent, n_gt_points)


def write_capture(
    name: str,
    out: str | os.PathLike[str],
    fmt: str = "blender",
    layout: str = "orbit",
    size: int = 128,
    views: int = 60,
    texture: bool = False,
    seed: int = 0,
    supersample: int = 2,
    aabb_scale: int = 1,
    on_view: Callable[[int, int], None] | None = None,
) -> CaptureResult:
    """Render built-in scene ``name`` (``scenes.SCENES``) along ``layout`` in format ``fmt`` into ``out``.

    ``write_capture("object", out, "blender")`` is a plain NeRF-synthetic-style folder (RGBA, no
    ``transforms.json``, no scene box); ``write_synthetic`` remains nerftwin's own flavour.
    """
    if name not in SCENES:
        raise InputError(f"unknown synthetic scene {name!r}; choose one of {', '.join(SCENES)}")
    scene = build_scene(name, texture=texture)
    cameras = capture_path(name, views, size, layout)
    description: dict[str, Any] = {"layout": layout, "texture": texture}
    if name == "object":
        description["principal_axis"] = OBJECT_AXIS.tolist()
    return write_scene_capture(
        scene,
        cameras,
        out,
        fmt,
        GT_DENSITY[name],
        seed=seed,
        supersample=supersample,
        aabb_scale=aabb_scale,
        description=description,
        on_view=on_view,
    )


@dataclass(frozen=True)
class CaptureSpec:
    """One member of the random family: what ``capture_scene`` and ``capture_cameras`` build.

    Attributes:
        seed: the seed it was drawn from.
        scene: ``tabletop`` or ``object``.
        extent_m: largest side of the true (tight) extent, metres.
        scale: uniform factor applied to the scene, its scene box and its cameras.
        size: image width and height in pixels.
        views: number of views.
        layout: ``orbit`` or ``forward``.
        offset: (3,) world shift of the scaled scene and cameras, metres.
        azimuth_deg: turn of the camera path about the vertical through its centre.
        radius_factor: camera distance from the path's centre, relative to the scene's path.
        jitter: per object (3,) shift in the unscaled scene (the tabletop's objects move on the floor).
        aabb_scale: instant-ngp's ``aabb_scale`` when written in that format.
        texture: solid noise texture on.
    """

    seed: int
    scene: str
    extent_m: float
    scale: float
    size: int
    views: int
    layout: str
    offset: tuple[float, float, float]
    azimuth_deg: float
    radius_factor: float
    jitter: tuple[tuple[float, float, float], ...] = field(default=())
    aabb_scale: int = 1
    texture: bool = True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        out = asdict(self)
        out["offset"] = list(self.offset)
        out["jitter"] = [list(j) for j in self.jitter]
        return out


def _jittered(spec: CaptureSpec) -> Scene:
    base = build_scene(spec.scene, texture=spec.texture)
    if not spec.jitter:
        return base
    if len(spec.jitter) != len(base.objects):
        raise InputError(
            f"the spec jitters {len(spec.jitter)} objects but the {spec.scene} scene has {len(base.objects)}"
        )
    objects = [scale_object(obj, 1.0, shift) if any(shift) else obj for obj, shift in zip(base.objects, spec.jitter)]
    return replace(base, objects=objects)


def random_capture(seed: int) -> CaptureSpec:
    """Draw a member of the random family from ``seed`` (the spec is a function of the seed).

    Draws the scene (tabletop or object), the largest side of its true extent (log-uniform in
    ``EXTENT_RANGE`` metres; the scale follows), image size (``SIZE_RANGE`` px), views
    (``VIEWS_RANGE``), layout (orbit or forward), a world offset (±0.5 extent per axis), the
    path's turn (any, ±25° for the tabletop's forward view, whose wall is behind), its radius
    (×0.9–1.15), the tabletop objects' moves on the floor (±1 cm before scaling) and ``aabb_scale``.
    """
    rng = np.random.default_rng(seed)
    kind = RANDOM_SCENES[int(rng.integers(len(RANDOM_SCENES)))]
    layout = LAYOUTS[int(rng.integers(len(LAYOUTS)))]
    extent_m = float(np.exp(rng.uniform(np.log(EXTENT_RANGE[0]), np.log(EXTENT_RANGE[1]))))
    size = int(rng.integers(SIZE_RANGE[0], SIZE_RANGE[1] + 1))
    views = int(rng.integers(VIEWS_RANGE[0], VIEWS_RANGE[1] + 1))
    offset = rng.uniform(-0.5, 0.5, size=3) * extent_m
    front_only = (kind, layout) == ("tabletop", "forward")
    azimuth = float(rng.uniform(-25.0, 25.0)) if front_only else float(rng.uniform(0.0, 360.0))
    radius_factor = float(rng.uniform(0.9, 1.15))
    aabb_scale = int(AABB_SCALES[int(rng.integers(len(AABB_SCALES)))])
    base = build_scene(kind)
    jitter = []
    for obj in base.objects:
        move = rng.uniform(-0.01, 0.01, size=2) if kind == "tabletop" and obj.category == "object" else np.zeros(2)
        jitter.append((float(move[0]), float(move[1]), 0.0))
    spec = CaptureSpec(
        seed=int(seed),
        scene=kind,
        extent_m=extent_m,
        scale=1.0,
        size=size,
        views=views,
        layout=layout,
        offset=(float(offset[0]), float(offset[1]), float(offset[2])),
        azimuth_deg=azimuth,
        radius_factor=radius_factor,
        jitter=tuple(jitter),
        aabb_scale=aabb_scale,
    )
    box = scene_extent(_jittered(spec))
    return replace(spec, scale=extent_m / float((box[1] - box[0]).max()))


def capture_scene(spec: CaptureSpec) -> Scene:
    """The spec's scene: jittered, then mapped by p -> scale * p + offset (scene box and texture too)."""
    return scale_scene(_jittered(spec), spec.scale, spec.offset)


def capture_cameras(spec: CaptureSpec, size: int | None = None, views: int | None = None) -> Cameras:
    """The spec's cameras: its layout's path turned and stretched about the path centre, then mapped with the scene.

    Args:
        size, views: override the spec's image size and view count (small tests).
    """
    n_views, width = spec.views if views is None else views, spec.size if size is None else size
    base = capture_path(spec.scene, n_views, width, spec.layout)
    centre = path_center(spec.scene, spec.layout)
    yaw = np.deg2rad(spec.azimuth_deg)
    turn = np.eye(4)
    turn[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    stretch = similarity_matrix(spec.radius_factor)
    about = similarity_matrix(1.0, centre) @ turn @ stretch @ similarity_matrix(1.0, -centre)
    return base.transformed(similarity_matrix(spec.scale, spec.offset) @ about)


def write_spec_capture(
    out: str | os.PathLike[str],
    spec: CaptureSpec,
    fmt: str,
    size: int | None = None,
    views: int | None = None,
    supersample: int = 2,
    seed: int | None = None,
    on_view: Callable[[int, int], None] | None = None,
) -> CaptureResult:
    """Render ``spec`` into ``out`` in format ``fmt``; ``gt/scene.json`` adds ``capture`` (the spec) and ``scale``.

    Ground-truth density is the scene's ``GT_DENSITY`` over ``scale**2``, so the number of
    samples does not depend on the scale.

    Args:
        size, views: override the spec's image size and view count (small tests).
        seed: seed of the ground-truth sampling (default the spec's).
    """
    scene = capture_scene(spec)
    cameras = capture_cameras(spec, size=size, views=views)
    description: dict[str, Any] = {
        "layout": spec.layout,
        "texture": spec.texture,
        "capture": spec.to_dict(),
        "scale": spec.scale,
        "offset": list(spec.offset),
    }
    if spec.scene == "object":
        description["principal_axis"] = OBJECT_AXIS.tolist()
    result = write_scene_capture(
        scene,
        cameras,
        out,
        fmt,
        GT_DENSITY[spec.scene] / spec.scale**2,
        seed=spec.seed if seed is None else seed,
        supersample=supersample,
        aabb_scale=spec.aabb_scale,
        description=description,
        on_view=on_view,
    )
    result.spec = spec
    return result


def write_random_capture(
    out: str | os.PathLike[str],
    seed: int,
    fmt: str,
    size: int | None = None,
    views: int | None = None,
    layout: str | None = None,
    supersample: int = 2,
    on_view: Callable[[int, int], None] | None = None,
) -> CaptureResult:
    """Draw ``random_capture(seed)`` and render it into ``out`` in format ``fmt`` (one of ``FORMATS``).

    Args:
        size, views, layout: override what the seed drew (small tests, one layout).
    """
    spec = random_capture(seed)
    if layout is not None:
        if layout not in LAYOUTS:
            raise InputError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
        azimuth = spec.azimuth_deg
        if (spec.scene, layout) == ("tabletop", "forward"):  # keep the view in front of the wall
            azimuth = ((azimuth + 180.0) % 360.0 - 180.0) * 25.0 / 180.0
        spec = replace(spec, layout=layout, azimuth_deg=azimuth)
    return write_spec_capture(out, spec, fmt, size=size, views=views, supersample=supersample, on_view=on_view)
