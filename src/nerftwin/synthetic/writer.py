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

from nerftwin.errors import InputError
from nerftwin.io.atomic import atomic_path, write_json_atomic
from nerftwin.io.images import write_image
from nerftwin.io.ply import PointCloud, write_ply
from nerftwin.io.transforms import write_blender, write_transforms
from nerftwin.io.video import write_video
from nerftwin.scene.dataset import holdout_splits
from nerftwin.synthetic.scenes import OBJECT_AXIS, build_scene, camera_path
from nerftwin.synthetic.scene import Scene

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
    return np.array([k + 1 for k, obj in enumerate(scene.objects) if obj.category not in ("backdrop", "marker") and not obj.architectural], dtype=np.int64)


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
    depth = np.empty((views, size, size), dtype=np.float32)
    frames: list[np.ndarray] = []
    for i in range(views):
        result = scene.render(cameras, i, supersample=supersample)
        write_image(root / image_names[i], result["rgb"])
        write_image(root / "gt" / "labels" / f"frame_{i:05d}.png", result["label"])
        write_image(root / "gt" / "masks" / f"frame_{i:05d}.png", np.isin(result["label"], foreground).astype(np.uint8) * 255)
        depth[i] = result["depth"]
        if video:
            frames.append((np.clip(result["rgb"], 0, 1) * 255 + 0.5).astype(np.uint8))
        if on_view is not None:
            on_view(i + 1, views)
    with atomic_path(root / "gt" / "depth.npz") as tmp:
        np.savez_compressed(tmp, depth=depth)

    splits = holdout_splits(views)
    extra = {
        "metric": scene.metric,
        "scene_box": {"min": scene.scene_box[0].tolist(), "max": scene.scene_box[1].tolist()},
        **{f"{s}_filenames": [image_names[int(i)] for i in splits[s]] for s in ("train", "val", "test")},
        "nerftwin_synthetic": {"scene": name, "texture": texture, "background": list(scene.background), "backdrop": backdrop},
    }
    write_transforms(root / "transforms.json", cameras, image_names, extra=extra)
    write_blender(root, cameras, [root / p for p in image_names], splits)

    rng = np.random.default_rng(seed)
    density = GT_DENSITY[name]
    samples = scene.sample_surfaces(density, rng)
    write_ply(root / "gt" / "points.ply", PointCloud(samples["xyz"], samples["rgb"], samples["normal"], {"label": samples["label"].astype(np.int32)}))
    description = scene.describe()
    description.update({"n_views": views, "size": size, "seed": seed, "foreground_labels": foreground.tolist(), "gt_density_per_m2": density})
    if marker is not None:
        from nerftwin.synthetic.decal import marker_corners

        decal = scene.objects[-1]
        description["marker"] = {"id": 0, "dictionary": "DICT_4X4_50", "size": marker, "label": len(scene.objects),
                                 "corners": marker_corners(decal, marker).tolist()}  # type: ignore[arg-type]
    if name == "object":
        description["principal_axis"] = OBJECT_AXIS.tolist()
    if name == "room":
        empty = build_scene("room_empty")
        architectural = [k for k, obj in enumerate(empty.objects) if obj.architectural]
        empty_samples = empty.sample_surfaces(density, rng, objects=architectural)
        write_ply(root / "gt" / "points_empty.ply", PointCloud(empty_samples["xyz"], empty_samples["rgb"], empty_samples["normal"], {"label": empty_samples["label"].astype(np.int32)}))
    write_json_atomic(root / "gt" / "scene.json", description)
    video_path = write_video(root / "video.mp4", frames, fps=fps) if video else None
    return SyntheticResult(root=root, n_views=views, size=size, n_gt_points=len(samples["xyz"]), video=video_path)
