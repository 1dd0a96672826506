"""Chunked rendering of whole images from a trained model (deterministic: no jitter)."""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from nerftwin.cameras import Cameras
from nerftwin.render.frame import SceneFrame
from nerftwin.render.model import RadianceModel
from nerftwin.scene.rays import camera_rays, pixel_centres

IMAGE_KEYS = ("rgb", "depth", "depth_median", "depth_spread", "accumulation")


@torch.no_grad()
def render_rays_chunked(
    model: RadianceModel,
    frame: SceneFrame,
    origins: torch.Tensor,
    directions: torch.Tensor,
    background: torch.Tensor,
    chunk: int = 8192,
    keys: tuple[str, ...] = IMAGE_KEYS,
) -> dict[str, torch.Tensor]:
    """Render model-frame rays in chunks of ``chunk``.

    Args:
        origins, directions: (R, 3) model-frame rays, unit directions, on the model's device.
        background: (3,) colour behind the scene.

    Returns:
        ``keys`` → (R, ...) tensors; depths in model-frame units.
    """
    was_training = model.training
    model.eval()
    parts: dict[str, list[torch.Tensor]] = {k: [] for k in keys}
    try:
        for start in range(0, len(origins), chunk):
            o, d = origins[start : start + chunk], directions[start : start + chunk]
            near, far = frame.near_far(o, d)
            out = model.render_rays(
                o, d, near, far, background[None, :].expand(len(o), 3), spacing=frame.spacing, perturb=False
            )
            for k in keys:
                parts[k].append(out[k])
    finally:
        model.train(was_training)
    return {k: torch.cat(v) for k, v in parts.items()}


def render_camera(
    model: RadianceModel,
    frame: SceneFrame,
    cameras: Cameras,
    index: int,
    background: torch.Tensor,
    chunk: int = 8192,
    on_chunk: Callable[[int, int], None] | None = None,
) -> dict[str, np.ndarray]:
    """Render one full image of world-frame camera ``index``.

    Returns:
        "rgb" (H, W, 3) float32 in [0, 1], "depth" (H, W) expected distance along the ray in world
        units, "depth_median" (H, W) world units, "accumulation" (H, W) in [0, 1].
    """
    h, w = int(cameras.height[index]), int(cameras.width[index])
    out = render_pixels(model, frame, cameras, index, background, None, chunk)
    return {
        "rgb": out["rgb"].reshape(h, w, 3),
        "depth": out["depth"].reshape(h, w),
        "depth_median": out["depth_median"].reshape(h, w),
        "accumulation": out["accumulation"].reshape(h, w),
    }


def render_pixels(
    model: RadianceModel,
    frame: SceneFrame,
    cameras: Cameras,
    index: int,
    background: torch.Tensor,
    pixels: np.ndarray | None = None,
    chunk: int = 8192,
) -> dict[str, np.ndarray]:
    """Render some pixels of world-frame camera ``index``: ``pixels`` (M,) row-major pixel numbers
    (None: all of them, row-major).

    Returns:
        "rgb" (M, 3), "depth", "depth_median" and "depth_spread" (M,) world distances along unit rays,
        "accumulation" (M,).
    """
    device = background.device
    grid = None if pixels is None else pixel_centres(int(cameras.width[index]), int(cameras.height[index]), pixels)
    world_origins, world_directions = camera_rays(cameras, index, grid)
    origins, directions = frame.rays_to_model(world_origins, world_directions)
    o = torch.as_tensor(origins, dtype=torch.float32, device=device)
    d = torch.as_tensor(directions, dtype=torch.float32, device=device)
    out = {
        k: v.cpu().numpy().astype(np.float32)
        for k, v in render_rays_chunked(model, frame, o, d, background, chunk).items()
    }

    def world(t: np.ndarray) -> np.ndarray:
        return frame.distances_to_world(world_origins, origins, directions, t).astype(np.float32)

    median = world(out["depth_median"])
    if frame.is_ndc:
        spread = np.abs(world(out["depth_median"] + out["depth_spread"]) - median)
    else:
        spread = out["depth_spread"] / frame.scale
    spread = np.where(np.isfinite(spread), spread, np.inf).astype(np.float32)
    return {
        "rgb": np.clip(out["rgb"], 0.0, 1.0),
        "depth": world(out["depth"]),
        "depth_median": median,
        "depth_spread": spread,
        "accumulation": out["accumulation"],
    }
