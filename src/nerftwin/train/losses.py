"""Photometric losses (004 Eq. 12): squared error of the fine and coarse renderings."""

from __future__ import annotations

import math

import torch


def mse(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean squared error over every element. (R, 3), (R, 3) → scalar."""
    return torch.mean((pred - target) ** 2)


def psnr_from_mse(value: float) -> float:
    """PSNR in dB for images in [0, 1]: −10 log10(MSE) (inf for a perfect match)."""
    return float("inf") if value <= 0 else -10.0 * math.log10(value)


def radiance_loss(outputs: dict[str, torch.Tensor], target: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
    """Σ over rendered stages of MSE(rgb_stage, target), plus any ``loss_*`` terms the model returns.

    Args:
        outputs: a model's ``render_rays`` output ("rgb", optional "rgb_coarse", "loss_<name>").
        target: (R, 3) ground-truth colours.

    Returns:
        the total loss and the float value of each term (key "rgb" is the final rendering's MSE).
    """
    total = torch.zeros((), device=target.device)
    terms: dict[str, float] = {}
    for key, value in outputs.items():
        if key == "rgb" or key.startswith("rgb_"):
            term = mse(value, target)
        elif key.startswith("loss_"):
            term = value
        else:
            continue
        total = total + term
        terms[key] = float(term.detach())
    return total, terms
