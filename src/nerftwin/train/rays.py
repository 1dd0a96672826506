"""Every training pixel: its target colour and alpha, and its ray in the normalised frame when a batch asks."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from nerftwin.cameras import Cameras
from nerftwin.errors import DatasetError, InputError
from nerftwin.io.images import resize_image
from nerftwin.render.frame import SceneFrame
from nerftwin.scene.dataset import IMAGE_CACHE_BYTES, Dataset
from nerftwin.scene.rays import camera_rays

MASK_MODES = ("loss", "alpha", "ignore")
"""How masks are used: train only on mask pixels; use the mask as alpha over the background; ignore."""


POOL_CHUNK = 1 << 22
"""Rays per chunk when a whole-pool quantity (the centrality) is computed."""


@dataclass
class RayPool:
    """P training pixels (tensors on one device) and how to turn any of them into model-frame rays.

    The pool keeps what a pixel cannot be recomputed from: its colour, its alpha where the images have one, and
    which pixel it is where masks leave some out. Each frame's pixels lie together, so the frame of a pixel is
    found from ``frame_start``. A pixel of opaque, unmasked images takes 6 bytes (a 1080×1920 image: 12 MB); with
    alpha 8, with masks 10 or 12. Rays are made for each batch (``rays``) from the cameras.

    Attributes:
        premultiplied: (P, 3) float16 colour × alpha of the foreground.
        alpha: (P,) float16 coverage, or None where every pixel is opaque (alpha 1); the target over background
            b is premultiplied + (1 − alpha)·b.
        frames: (F,) int64 dataset index of each frame in the pool, in pool order.
        frame_start: (F + 1,) int64 pool position where each frame's pixels begin (the last: P).
        pixel: (P,) int32 row-major pixel number in its frame at training resolution, or None where every frame
            keeps all its pixels in row-major order (no mask).
        dataset_background: (3,) colour the images were composited on (the target with a
            learned background).
        cameras: every frame's camera at training resolution.
        frame: the normalised frame the rays are given in.
    """

    premultiplied: torch.Tensor
    alpha: torch.Tensor | None
    frames: torch.Tensor
    frame_start: torch.Tensor
    pixel: torch.Tensor | None
    dataset_background: torch.Tensor
    cameras: Cameras
    frame: SceneFrame

    def __len__(self) -> int:
        return len(self.premultiplied)

    @property
    def device(self) -> torch.device:
        return self.premultiplied.device

    @property
    def opaque(self) -> bool:
        """True when every pixel has alpha 1 (no alpha is kept)."""
        return self.alpha is None

    def nbytes(self) -> int:
        """Bytes the per-pixel tensors take."""
        kept = [t for t in (self.premultiplied, self.alpha, self.pixel) if t is not None]
        return sum(t.element_size() * t.numel() for t in kept)

    def locate(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Dataset frame index and row-major pixel number (both (B,) int64) of pool pixels ``index`` (B,)."""
        index = index.long()
        k = torch.searchsorted(self.frame_start, index, right=True) - 1
        number = index - self.frame_start[k] if self.pixel is None else self.pixel[index].long()
        return self.frames[k], number

    def target(self, index: torch.Tensor, background: torch.Tensor) -> torch.Tensor:
        """(B, 3) float32 target colours of pixels ``index`` (B,) over per-ray ``background`` (B, 3)."""
        colour = self.premultiplied[index].float()
        if self.alpha is None:
            return colour
        return colour + (1.0 - self.alpha[index].float())[:, None] * background

    def rays(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Model-frame rays through pixels ``index`` (B,): origins, unit directions (B, 3) and near, far (B,),
        float32 on the pool's device."""
        images, numbers = (t.cpu().numpy() for t in self.locate(index))
        width = self.cameras.width[images].astype(np.int64)
        uv = np.stack([numbers % width + 0.5, numbers // width + 0.5], axis=1).astype(np.float64)
        origins, directions = self.frame.rays_to_model(*camera_rays(self.cameras, images, uv))
        origins = torch.as_tensor(origins, dtype=torch.float32, device=self.device)
        directions = torch.as_tensor(directions, dtype=torch.float32, device=self.device)
        near, far = self.frame.near_far(origins, directions)
        return origins, directions, near, far

    def centrality(self, index: torch.Tensor) -> torch.Tensor:
        """(B,) max(|u − cx| / (W/2), |v − cy| / (H/2)) of pixels ``index`` (B,): 0 at the principal point, 1 at
        the image border (for NeRF's centre-crop warm-up and the border colour)."""
        images, numbers = self.locate(index)
        per_frame = np.stack([self.cameras.width, self.cameras.height, self.cameras.cx, self.cameras.cy], axis=1)
        width, height, cx, cy = torch.as_tensor(per_frame, dtype=torch.float64, device=self.device)[images].T
        u = torch.remainder(numbers, width.long()).double() + 0.5
        v = torch.div(numbers, width.long(), rounding_mode="floor").double() + 0.5
        return torch.maximum((u - cx).abs() / (0.5 * width), (v - cy).abs() / (0.5 * height)).float()

    def where_centrality(self, low: float, high: float) -> torch.Tensor:
        """(K,) int64 indices of the pixels with ``low`` ≤ centrality ≤ ``high``, in pool order."""
        found = []
        for start in range(0, len(self), POOL_CHUNK):
            index = torch.arange(start, min(start + POOL_CHUNK, len(self)), device=self.device)
            c = self.centrality(index)
            found.append(index[(c >= low) & (c <= high)])
        return torch.cat(found) if found else torch.zeros(0, dtype=torch.int64, device=self.device)


def load_frame(
    dataset: Dataset, index: int, downscale: int = 1, mask_mode: str = "loss", cache: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One frame at training resolution (its decoded image kept in the data set's cache unless ``cache`` is False).

    Returns:
        premultiplied (H, W, 3), alpha (H, W) and the loss mask (H, W) bool or None. The alpha is
        the image's own (RGBA) or, with ``mask_mode="alpha"``, the mask; else ones.
    """
    if mask_mode not in MASK_MODES:
        raise InputError(f"mask_mode must be one of {', '.join(MASK_MODES)}, got {mask_mode!r}")
    image = dataset.image(index, cache)  # composited on dataset.background, size checked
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
    """Colour, alpha and position of every usable pixel of frames ``indices``.

    With ``mask_mode="loss"`` only the mask pixels of frames that have a mask are kept (the loss
    sees nothing else). The pool is filled in place, frame by frame, so building it takes no more
    memory than it keeps. Raises ``DatasetError`` for an empty selection or no usable pixel.
    """
    if len(indices) == 0:
        raise DatasetError("no training images: the train split is empty")
    cameras = training_cameras(dataset.cameras, downscale)
    sizes = [int(cameras.height[i]) * int(cameras.width[i]) for i in indices]
    total = sum(sizes)
    decoded = sum(12 * int(dataset.cameras.height[i]) * int(dataset.cameras.width[i]) for i in indices)
    cache = decoded <= IMAGE_CACHE_BYTES  # frames that would not all fit only push each other out
    premultiplied = torch.empty((total, 3), dtype=torch.float16)
    alpha: torch.Tensor | None = None  # made at the first pixel that is not opaque
    pixel: torch.Tensor | None = None  # made at the first frame a mask thins
    frame_start = [0]
    for done, i in enumerate(indices):
        colour, coverage, mask = load_frame(dataset, int(i), downscale, mask_mode, cache)
        if colour.shape[:2] != (int(cameras.height[i]), int(cameras.width[i])):
            raise DatasetError(f"frame {i} resized to {colour.shape[1]}×{colour.shape[0]} does not match its camera")
        filled = frame_start[-1]
        numbers = np.arange(sizes[done]) if mask is None else np.flatnonzero(mask.reshape(-1))
        part = slice(filled, filled + len(numbers))
        premultiplied[part] = torch.from_numpy(colour.reshape(-1, 3)[numbers])
        coverage = torch.from_numpy(coverage.reshape(-1)[numbers]).half()
        if alpha is None and not bool(torch.all(coverage == 1)):
            alpha = torch.ones(total, dtype=torch.float16)
        if alpha is not None:
            alpha[part] = coverage
        if pixel is None and mask is not None:
            pixel = torch.empty(total, dtype=torch.int32)
            for k in range(done):  # the frames before kept every pixel
                pixel[frame_start[k] : frame_start[k + 1]] = torch.arange(sizes[k], dtype=torch.int32)
        if pixel is not None:
            pixel[part] = torch.from_numpy(numbers.astype(np.int32))
        frame_start.append(filled + len(numbers))
        if on_image is not None:
            on_image(done + 1, len(indices))
    filled = frame_start[-1]
    if filled == 0:
        raise DatasetError("no usable training pixels (every mask is empty?)")

    def kept(t: torch.Tensor | None) -> torch.Tensor | None:
        if t is None:
            return None
        return (t[:filled].clone() if filled < total else t).to(device)

    return RayPool(
        kept(premultiplied),  # type: ignore[arg-type]
        kept(alpha),
        torch.as_tensor(np.asarray(indices, dtype=np.int64), device=device),
        torch.as_tensor(frame_start, dtype=torch.int64, device=device),
        kept(pixel),
        torch.as_tensor(dataset.background, dtype=torch.float32, device=device),
        cameras,
        frame,
    )


def training_cameras(cameras: Cameras, downscale: int) -> Cameras:
    """The cameras at training resolution (``downscale`` ≥ 1 shrinks images by that factor)."""
    if downscale < 1:
        raise InputError(f"downscale must be a whole number ≥ 1, got {downscale}")
    return cameras if downscale == 1 else cameras.scaled(1.0 / downscale)
