"""Render a synthetic scene to disk as a posed data set with exact ground truth.

Layout of ``OUT``::

    images/frame_00000.png ...        the rendered views (RGB)
    transforms.json                   nerfstudio format, with metric, scene_box and split file lists
    transforms_{train,val,test}.json  the same cameras in the Blender format
    video.mp4                         the same views in filming order (with ``video=True``)
    gt/scene.json                     objects (label, name, category, colour, bounds, primitives)
    gt/points.ply                     surface samples: xyz, albedo rgb, normals, ``label``
    gt/points_empty.ply               (room) the emptied room's surfaces
    gt/masks/frame_00000.png          foreground (255) = objects / furniture / the part
    gt/labels/frame_00000.png         16-bit per-pixel label (0 = background)
    gt/depth.npz                      ``depth`` (N, H, W) float32 along the optical axis (inf = miss)
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.errors import InputError
from nerftwin.io.atomic import atomic_path, write_json_atomic
from nerftwin.io.images import write_image
from nerftwin.io.ply import PointCloud, write_ply
from nerftwin.io.transforms import write_blender, write_transforms
from nerftwin.io.video import write_video
from nerftwin.scene.dataset import holdout_splits
from nerftwin.synthetic.scene import Scene
from nerftwin.synthetic.scenes import OBJECT_AXIS, build_scene, camera_path

GT_DENSITY = {"tabletop": 100_000.0, "room": 5_000.0, "room_empty": 5_000.0, "object": 200_000.0}
"""Ground-truth surface samples per square metre, per scene."""


@dataclass
class SyntheticResult:
    """Paths and counts of a written synthetic data set."""

    root: Path
    n_views: int
    size: int
    n_gt_points: int
    video: Path | None


def foreground_labels(scene: Scene) -> np.ndarray:
    """Labels (1-based) of the scene's foreground: objects, furniture or the part."""
    return np.array(
        [
            k + 1
            for k, obj in enumerate(scene.objects)
            if obj.category not in ("backdrop", "marker") and not obj.architectural
        ],
        dtype=np.int64,
    )


def render_views(
    scene: Scene,
    cameras: Cameras,
    root: Path,
    image_names: list[str],
    foreground: np.ndarray,
    supersample: int = 2,
    on_view: Callable[[int, int], None] | None = None,
    keep_frames: bool = False,
    alpha: bool = False,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Render every camera into ``root``: the images, ``gt/labels``, ``gt/masks`` and ``gt/depth.npz``.

    Args:
        image_names: (N) image paths relative to ``root``, one per camera.
        foreground: (K,) labels whose pixels are white in the masks.
        keep_frames: also return the views as uint8 RGB (H, W, 3) frames (for a video).
        alpha: write RGBA images whose alpha is 1 where the pixel centre's ray hits geometry
            (label > 0) and 0 where it sees the background, as NeRF-synthetic ships.

    Returns:
        depth (N, H, W) float32 along the optical axis (inf = miss), and the kept frames.
    """
    n = len(cameras)
    depth = np.empty((n, int(cameras.height.max()), int(cameras.width.max())), dtype=np.float32)
    frames: list[np.ndarray] = []
    for i in range(n):
        result = scene.render(cameras, i, supersample=supersample)
        rgb = result["rgb"]
        coverage = (result["label"] > 0)[:, :, None].astype(np.float32)
        write_image(root / image_names[i], np.concatenate([rgb, coverage], axis=2) if alpha else rgb)
        write_image(root / "gt" / "labels" / f"frame_{i:05d}.png", result["label"])
        mask = np.isin(result["label"], foreground).astype(np.uint8) * 255
        write_image(root / "gt" / "masks" / f"frame_{i:05d}.png", mask)
        depth[i] = result["depth"]
        if keep_frames:
            frames.append((np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8))
        if on_view is not None:
            on_view(i + 1, n)
    with atomic_path(root / "gt" / "depth.npz") as tmp:
        np.savez_compressed(tmp, depth=depth)
    return depth, frames


def write_gt_points(
    path: Path, scene: Scene, density: float, rng: np.random.Generator, objects: list[int] | None = None
) -> int:
    """Write surface samples of ``scene`` (``density`` per square unit) as a PLY with ``label``; returns the count."""
    samples = scene.sample_surfaces(density, rng, objects=objects)
    labels = {"label": samples["label"].astype(np.int32)}
    write_ply(path, PointCloud(samples["xyz"], samples["rgb"], samples["normal"], labels))
    return len(samples["xyz"])


def write_synthetic(
    name: str,
    out: str | os.PathLike[str],
    size: int = 128,
    views: int = 60,
    video: bool = False,
    texture: bool = False,
    seed: int = 0,
    supersample: int = 2,
    fps: float = 24.0,
    on_view: Callable[[int, int], None] | None = None,
    marker: float | None = None,
    backdrop: str = "green",
) -> SyntheticResult:
    """Render scene ``name`` from ``views`` cameras of ``size``×``size`` pixels into ``out``.

    Args:
        video: also encode the views, in filming order, as ``video.mp4`` (H.264, PyAV).
        texture: add a solid value-noise texture (needed for structure from motion).
        seed: seed of the ground-truth surface sampling.
        on_view: called after each rendered view with (done, total), for progress display.
        marker: edge in metres of an ArUco marker laid on the tabletop's floor (tabletop only);
            its id, dictionary and world corners go into ``gt/scene.json`` under ``marker``.
        backdrop: the tabletop's backdrop colour, a key of ``scenes.BACKDROPS`` (tabletop only).
    """
    if supersample < 1:
        raise InputError(f"supersample must be at least 1, got {supersample}")
    scene = build_scene(name, texture=texture, marker=marker, backdrop=backdrop)
    cameras = camera_path(name, views, size)
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    foreground = foreground_labels(scene)
    image_names = [f"images/frame_{i:05d}.png" for i in range(views)]
    _, frames = render_views(
        scene, cameras, root, image_names, foreground, supersample=supersample, on_view=on_view, keep_frames=video
    )

    splits = holdout_splits(views)
    extra = {
        "metric": scene.metric,
        "scene_box": {"min": scene.scene_box[0].tolist(), "max": scene.scene_box[1].tolist()},
        **{f"{s}_filenames": [image_names[int(i)] for i in splits[s]] for s in ("train", "val", "test")},
        "nerftwin_synthetic": {
            "scene": name,
            "texture": texture,
            "background": list(scene.background),
            "backdrop": backdrop,
        },
    }
    write_transforms(root / "transforms.json", cameras, image_names, extra=extra)
    write_blender(root, cameras, [root / p for p in image_names], splits)

    rng = np.random.default_rng(seed)
    density = GT_DENSITY[name]
    n_gt_points = write_gt_points(root / "gt" / "points.ply", scene, density, rng)
    description = scene.describe()
    description.update(
        {
            "n_views": views,
            "size": size,
            "seed": seed,
            "foreground_labels": foreground.tolist(),
            "gt_density_per_m2": density,
        }
    )
    if marker is not None:
        from nerftwin.synthetic.decal import marker_corners

        decal = scene.objects[-1]
        description["marker"] = {
            "id": 0,
            "dictionary": "DICT_4X4_50",
            "size": marker,
            "label": len(scene.objects),
            "corners": marker_corners(decal, marker).tolist(),
        }  # type: ignore[arg-type]
    if name == "object":
        description["principal_axis"] = OBJECT_AXIS.tolist()
    if name == "room":
        empty = build_scene("room_empty")
        architectural = [k for k, obj in enumerate(empty.objects) if obj.architectural]
        write_gt_points(root / "gt" / "points_empty.ply", empty, density, rng, objects=architectural)
    write_json_atomic(root / "gt" / "scene.json", description)
    video_path = write_video(root / "video.mp4", frames, fps=fps) if video else None
    return SyntheticResult(root=root, n_views=views, size=size, n_gt_points=n_gt_points, video=video_path)
