"""Image metrics for novel views (004 Eqs. 13–15): PSNR, SSIM (Wang 2004) and LPIPS.

SSIM uses an 11×11 Gaussian window with σ = 1.5, C1 = (0.01 L)², C2 = (0.03 L)², population
(co)variances, averaged over the window positions that fit inside the image and over channels:
``ssim`` is scikit-image's ``structural_similarity(gaussian_weights=True, sigma=1.5,
use_sample_covariance=False)`` (faster on a CPU: benchmarks/engine_speed.py); ``ssim_torch``
computes the same in torch for tensors already on a GPU, and a test keeps the two equal.
LPIPS lives in ``evaluate.lpips`` (network weights from a local file).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from nerftwin.errors import InputError
from nerftwin.evaluate.lpips import LPIPS, load_lpips, lpips_weights_path

__all__ = ["psnr", "ssim", "ssim_torch", "gaussian_window", "LPIPS", "load_lpips", "lpips_weights_path"]


def _pair(a: np.ndarray | torch.Tensor, b: np.ndarray | torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    a = torch.as_tensor(np.asarray(a) if not isinstance(a, torch.Tensor) else a, dtype=torch.float64)
    b = torch.as_tensor(np.asarray(b) if not isinstance(b, torch.Tensor) else b, dtype=torch.float64)
    if a.shape != b.shape:
        raise InputError(f"images differ in shape: {tuple(a.shape)} and {tuple(b.shape)}")
    if a.ndim == 2:
        a, b = a[..., None], b[..., None]
    if a.ndim != 3:
        raise InputError(f"images must be (H, W) or (H, W, C), got {tuple(a.shape)}")
    return a, b


def psnr(a: np.ndarray | torch.Tensor, b: np.ndarray | torch.Tensor, data_range: float = 1.0) -> float:
    """Peak signal-to-noise ratio in dB (004 Eq. 14): 20 log10(L) − 10 log10(MSE); inf when equal.

    Args:
        a, b: (H, W) or (H, W, C) images with values in [0, data_range].
    """
    a, b = _pair(a, b)
    mse = float(torch.mean((a - b) ** 2))
    return float("inf") if mse == 0 else 20.0 * math.log10(data_range) - 10.0 * math.log10(mse)


def gaussian_window(size: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """(size,) normalised 1-D Gaussian taps (float64); the 2-D window is their outer product."""
    x = torch.arange(size, dtype=torch.float64) - (size - 1) / 2.0
    g = torch.exp(-(x**2) / (2.0 * sigma**2))
    return g / g.sum()


def _filter(x: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """Separable 'valid' filtering of (B, H, W) maps with the 1-D taps g (k,)."""
    k = len(g)
    return (x.unfold(2, k, 1) @ g).unfold(1, k, 1) @ g


def _check(a_shape: tuple, window: int) -> None:
    if a_shape[0] < window or a_shape[1] < window:
        raise InputError(f"SSIM needs images of at least {window}×{window} pixels, got {a_shape[1]}×{a_shape[0]}")


def ssim(a: np.ndarray | torch.Tensor, b: np.ndarray | torch.Tensor, data_range: float = 1.0) -> float:
    """Structural similarity (004 Eq. 13, Wang et al. 2004), 11×11 Gaussian window, σ = 1.5.

    Args:
        a, b: (H, W) or (H, W, C) images, at least 11 pixels on each side.
        data_range: L, the value range (1 for float images in [0, 1]).

    Returns:
        mean SSIM over window positions and channels, in [−1, 1].
    """
    from skimage.metrics import structural_similarity

    x, y = _pair(a, b)
    _check(tuple(x.shape), 11)
    return float(
        structural_similarity(
            x.numpy(),
            y.numpy(),
            gaussian_weights=True,
            sigma=1.5,
            use_sample_covariance=False,
            data_range=data_range,
            channel_axis=-1,
        )
    )


def ssim_torch(
    a: torch.Tensor | np.ndarray,
    b: torch.Tensor | np.ndarray,
    data_range: float = 1.0,
    window: int = 11,
    sigma: float = 1.5,
) -> float:
    """``ssim`` in torch (on the tensors' device; float64), for images already on a GPU."""
    x = torch.as_tensor(a, dtype=torch.float64)
    y = torch.as_tensor(b, dtype=torch.float64, device=x.device)
    if x.shape != y.shape:
        raise InputError(f"images differ in shape: {tuple(x.shape)} and {tuple(y.shape)}")
    if x.ndim == 2:
        x, y = x[..., None], y[..., None]
    _check(tuple(x.shape), window)
    x, y = x.permute(2, 0, 1), y.permute(2, 0, 1)
    c = len(x)
    g = gaussian_window(window, sigma).to(x.device)
    mu_x, mu_y, xx, yy, xy = _filter(torch.cat([x, y, x * x, y * y, x * y]), g).split(c)
    sxx, syy, sxy = xx - mu_x**2, yy - mu_y**2, xy - mu_x * mu_y
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    s = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x**2 + mu_y**2 + c1) * (sxx + syy + c2))
    return float(s.mean(dim=(1, 2)).mean())
