"""Novel views: an orbit of cameras around the scene centre, rendered to PNG frames or an MP4."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from nerftwin.cameras import Cameras, look_at
from nerftwin.errors import InputError
from nerftwin.io.images import write_image
from nerftwin.io.video import write_video


def orbit_cameras(
    cameras: Cameras, center: np.ndarray, n_views: int, elevation_deg: float | None = None, radius: float | None = None
) -> Cameras:
    """``n_views`` cameras on a circle around ``center``, looking at it, with the data set's intrinsics.

    The up axis is the mean of the data-set cameras' up vectors (world z for a level capture);
    the radius and elevation default to the cameras' mean distance and elevation about ``center``.

    Args:
        cameras: the data-set cameras (world frame); camera 0's intrinsics are reused.
        center: (3,) world point to orbit.
        elevation_deg, radius: override the orbit's elevation (degrees) and radius (world units).
    """
    if n_views < 1:
        raise InputError(f"the orbit needs at least 1 view, got {n_views}")
    center = np.asarray(center, dtype=np.float64)
    up = cameras.c2w[:, :3, 1].mean(axis=0)
    up = up / np.linalg.norm(up) if np.linalg.norm(up) > 1e-6 else np.array([0.0, 0.0, 1.0])
    offsets = cameras.centers - center
    heights = offsets @ up
    if radius is None:
        radius = float(np.linalg.norm(offsets, axis=1).mean())
    if elevation_deg is None:
        elevation = float(
            np.arcsin(np.clip(heights / np.maximum(np.linalg.norm(offsets, axis=1), 1e-12), -1, 1)).mean()
        )
    else:
        elevation = np.deg2rad(elevation_deg)
    first = offsets[0] - heights[0] * up
    if np.linalg.norm(first) < 1e-9:
        first = np.cross(up, [1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.cross(up, [0.0, 1.0, 0.0])
    e1 = first / np.linalg.norm(first)
    e2 = np.cross(up, e1)
    poses = []
    for k in range(n_views):
        a = 2.0 * np.pi * k / n_views
        eye = center + radius * (np.cos(elevation) * (np.cos(a) * e1 + np.sin(a) * e2) + np.sin(elevation) * up)
        poses.append(look_at(eye, center, up))
    i = 0
    return Cameras(
        np.stack(poses),
        cameras.fx[i],
        cameras.fy[i],
        cameras.cx[i],
        cameras.cy[i],
        cameras.width[i],
        cameras.height[i],
        cameras.distortion[i],
        cameras.camera_model,
    )


def colourise_depth(depth: np.ndarray, lo: float, hi: float, accumulation: np.ndarray | None = None) -> np.ndarray:
    """(H, W) depth → (H, W, 3) float RGB with matplotlib's turbo map over [lo, hi]; empty pixels black."""
    from matplotlib import colormaps

    span = max(hi - lo, 1e-12)
    rgb = colormaps["turbo"](np.clip((depth - lo) / span, 0.0, 1.0))[..., :3].astype(np.float32)
    if accumulation is not None:
        rgb *= (accumulation > 0.5)[..., None]
    return rgb


@dataclass
class RenderedViews:
    """Where the frames went."""

    rgb: Path
    depth: Path | None
    n_views: int


def write_views(
    out: str | os.PathLike[str],
    frames: list[dict[str, np.ndarray]],
    depth: bool = False,
    fps: float = 24.0,
) -> RenderedViews:
    """Write rendered frames as ``OUT.mp4`` (+ ``OUT_depth.mp4``) or PNGs in folder ``OUT``
    (``rgb_00000.png`` …, + ``depth_00000.png`` …). Depth colours share one range over all frames."""
    out = Path(out)
    if not frames:
        raise InputError("no frames to write")
    depth_frames: list[np.ndarray] = []
    if depth:
        valid = np.concatenate([f["depth"][f["accumulation"] > 0.5] for f in frames])
        lo, hi = (float(np.percentile(valid, 1)), float(np.percentile(valid, 99))) if len(valid) else (0.0, 1.0)
        depth_frames = [colourise_depth(f["depth"], lo, hi, f["accumulation"]) for f in frames]
    if out.suffix.lower() in (".mp4", ".mov", ".mkv"):
        write_video(out, [f["rgb"] for f in frames], fps=fps)
        depth_path = None
        if depth:
            depth_path = out.with_name(f"{out.stem}_depth{out.suffix}")
            write_video(depth_path, depth_frames, fps=fps)
        return RenderedViews(out, depth_path, len(frames))
    if out.suffix:
        raise InputError(f"{out}: give a .mp4 file or a folder for PNG frames")
    for k, f in enumerate(frames):
        write_image(out / f"rgb_{k:05d}.png", f["rgb"])
        if depth:
            write_image(out / f"depth_{k:05d}.png", depth_frames[k])
    return RenderedViews(out, out if depth else None, len(frames))


def render_views(
    checkpoint, cameras: Cameras, on_view: Callable[[int, int], None] | None = None, chunk: int = 8192
) -> list[dict[str, np.ndarray]]:
    """Render every camera of ``cameras`` (world frame) from a loaded ``train.checkpoint.Checkpoint``."""
    from nerftwin.render.renderer import render_camera

    background = checkpoint.render_background()
    frames = []
    for i in range(len(cameras)):
        frames.append(render_camera(checkpoint.model, checkpoint.frame, cameras, i, background, chunk))
        if on_view is not None:
            on_view(i + 1, len(cameras))
    return frames
