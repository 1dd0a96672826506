"""Every training pixel as a ray in the normalised frame, with its target colour and alpha."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from nerftwin.cameras import Cameras
from nerftwin.errors import DatasetError, InputError
from nerftwin.io.images import resize_image
from nerftwin.render.frame import SceneFrame
from nerftwin.scene.dataset import Dataset
from nerftwin.scene.rays import camera_rays, pixel_grid

MASK_MODES = ("loss", "alpha", "ignore")
"""How masks are used: train only on mask pixels; use the mask as alpha over the background; ignore."""


@dataclass
class RayPool:
    """P training rays (all tensors on one device).

    Attributes:
        origins, directions: (P, 3) model-frame rays (unit directions).
        near, far: (P,) ray bounds.
        premultiplied: (P, 3) colour × alpha of the foreground.
        alpha: (P,) coverage; the target over background b is premultiplied + (1 − alpha)·b.
        image_index: (P,) frame index each ray comes from.
        dataset_background: (3,) colour the images were composited on (the target with a
            learned background).
        centrality: (P,) max(|u − cx| / (W/2), |v − cy| / (H/2)) of each pixel: 0 at the
            principal point, 1 at the image border (for NeRF's centre-crop warm-up).
    """

    origins: torch.Tensor
    directions: torch.Tensor
    near: torch.Tensor
    far: torch.Tensor
    premultiplied: torch.Tensor
    alpha: torch.Tensor
    image_index: torch.Tensor
    dataset_background: torch.Tensor
    centrality: torch.Tensor

    def __len__(self) -> int:
        return len(self.origins)

    def target(self, index: torch.Tensor, background: torch.Tensor) -> torch.Tensor:
        """(B, 3) target colours of rays ``index`` over per-ray ``background`` (B, 3)."""
        return self.premultiplied[index] + (1.0 - self.alpha[index])[:, None] * background


def load_frame(
    dataset: Dataset, index: int, downscale: int = 1, mask_mode: str = "loss"
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One frame at training resolution.

    Returns:
        premultiplied (H, W, 3), alpha (H, W) and the loss mask (H, W) bool or None. The alpha is
        the image's own (RGBA) or, with ``mask_mode="alpha"``, the mask; else ones.
    """
    if mask_mode not in MASK_MODES:
        raise InputError(f"mask_mode must be one of {', '.join(MASK_MODES)}, got {mask_mode!r}")
    image = dataset.image(index)  # composited on dataset.background, size checked
    alpha = dataset.alpha(index)
    mask = dataset.mask(index) if mask_mode != "ignore" else None
    if alpha is None:
        alpha = np.ones(image.shape[:2], dtype=np.float32)
    if mask is not None and mask_mode == "alpha":
        alpha = alpha * mask.astype(np.float32)
        mask = None
    premultiplied = image - (1.0 - alpha)[..., None] * dataset.background[None, None, :]
    premultiplied = np.clip(premultiplied, 0.0, 1.0)
    premultiplied, alpha = resize_image(premultiplied, downscale), resize_image(alpha, downscale)
    if mask is not None:
        mask = resize_image(mask.astype(np.float32), downscale) > 0.5
    return premultiplied.astype(np.float32), alpha.astype(np.float32), mask


def build_ray_pool(
    dataset: Dataset,
    indices: np.ndarray,
    frame: SceneFrame,
    downscale: int = 1,
    mask_mode: str = "loss",
    device: torch.device | str = "cpu",
    on_image: Callable[[int, int], None] | None = None,
) -> RayPool:
    """Rays, targets and bounds of every usable pixel of frames ``indices``.

    With ``mask_mode="loss"`` only the mask pixels of frames that have a mask are kept (the loss
    sees nothing else). Raises ``DatasetError`` for an empty selection or no usable pixel.
    """
    if len(indices) == 0:
        raise DatasetError("no training images: the train split is empty")
    cameras = training_cameras(dataset.cameras, downscale)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("o", "d", "rgb", "a", "i", "c")}
    for done, i in enumerate(indices):
        premultiplied, alpha, mask = load_frame(dataset, int(i), downscale, mask_mode)
        if premultiplied.shape[:2] != (int(cameras.height[i]), int(cameras.width[i])):
            raise DatasetError(
                f"frame {i} resized to {premultiplied.shape[1]}×{premultiplied.shape[0]} does not match its camera"
            )
        origins, directions = camera_rays(cameras, int(i))
        origins, directions = frame.rays_to_model(origins, directions)
        keep = np.ones(len(origins), dtype=bool) if mask is None else mask.reshape(-1)
        parts["o"].append(origins[keep])
        parts["d"].append(directions[keep])
        parts["rgb"].append(premultiplied.reshape(-1, 3)[keep])
        parts["a"].append(alpha.reshape(-1)[keep])
        parts["i"].append(np.full(int(keep.sum()), int(i), dtype=np.int64))
        uv = pixel_grid(int(cameras.width[i]), int(cameras.height[i]))
        centrality = np.maximum(
            np.abs(uv[:, 0] - cameras.cx[i]) / (0.5 * cameras.width[i]),
            np.abs(uv[:, 1] - cameras.cy[i]) / (0.5 * cameras.height[i]),
        )
        parts["c"].append(centrality[keep])
        if on_image is not None:
            on_image(done + 1, len(indices))
    if sum(len(p) for p in parts["o"]) == 0:
        raise DatasetError("no usable training pixels (every mask is empty?)")
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    to = lambda a, dtype=torch.float32: torch.as_tensor(a, dtype=dtype, device=device)  # noqa: E731
    origins, directions = to(cat["o"]), to(cat["d"])
    near, far = frame.near_far(origins, directions)
    return RayPool(
        origins,
        directions,
        near,
        far,
        to(cat["rgb"]),
        to(cat["a"]),
        to(cat["i"], torch.int64),
        to(dataset.background),
        to(cat["c"]),
    )


def training_cameras(cameras: Cameras, downscale: int) -> Cameras:
    """The cameras at training resolution (``downscale`` ≥ 1 shrinks images by that factor)."""
    if downscale < 1:
        raise InputError(f"downscale must be a whole number ≥ 1, got {downscale}")
    return cameras if downscale == 1 else cameras.scaled(1.0 / downscale)
