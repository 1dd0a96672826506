"""The language head (LERF): position features + scale → a unit embedding in the encoder's space.

Position features come from the head's own multi-resolution feature grids over the scene box (as
LERF gives its language field its own hash grid, separate from the radiance field), looked up
trilinearly with sparse gradients (``field.sparse_grid``); the crop scale enters as its
logarithm, standardised with the training range. A small MLP maps both to D values, scaled to
unit length. Points are in the trainer's normalised frame; with scene contraction the grids cover
the contracted cube [−2, 2]³, so the head works beside any radiance model (fast or vanilla).
"""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from nerftwin.errors import InputError
from nerftwin.field.language_config import LanguageConfig
from nerftwin.field.sparse_grid import gather_trilinear, grid_shape, trilinear_lookup
from nerftwin.render.contraction import contract


class LanguageField(nn.Module):
    """``field(x, scale) -> (N, D)`` unit embeddings; ``features(x) -> (N, L·F)`` position features.

    Args:
        config: grid and MLP sizes.
        dim: embedding width D of the encoder.
        box_min, box_max: (3,) box of the normalised frame the grids cover (ignored with contraction).
        contraction: the frame's contraction ("none", "l2", "linf").
    """

    def __init__(self, config: LanguageConfig, dim: int, box_min: Any, box_max: Any, contraction: str = "none") -> None:
        super().__init__()
        if dim < 1:
            raise InputError(f"embedding width must be ≥ 1, got {dim}")
        self.config, self.dim, self.contraction = config, int(dim), contraction
        extent = 2.0
        lo = torch.as_tensor(box_min, dtype=torch.float32) if contraction == "none" else torch.full((3,), -extent)
        hi = torch.as_tensor(box_max, dtype=torch.float32) if contraction == "none" else torch.full((3,), extent)
        self.register_buffer("box_min", lo.clone())
        self.register_buffer("box_max", hi.clone())
        self.register_buffer("scale_stats", torch.tensor([0.0, 1.0]))  # mean and std of log scale in training
        self.shapes = [grid_shape(hi - lo, r) for r in config.resolutions]
        self.grids = nn.ParameterList(
            [nn.Parameter(torch.randn(math.prod(s), config.features) * config.init_std) for s in self.shapes]
        )
        width = config.features * len(self.shapes) + 1
        layers: list[nn.Module] = []
        for _ in range(config.layers):
            layers += [nn.Linear(width, config.hidden), nn.ReLU()]
            width = config.hidden
        layers.append(nn.Linear(width, self.dim))
        self.mlp = nn.Sequential(*layers)

    def set_scale_stats(self, log_scales: torch.Tensor) -> None:
        """Standardise the log-scale input with the training scales' mean and std."""
        std = float(log_scales.std()) if len(log_scales) > 1 else 1.0
        self.scale_stats.copy_(torch.tensor([float(log_scales.mean()), max(std, 1e-3)]))

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3) normalised-frame points → (N, L·F) grid features."""
        g = contract(x, self.contraction) if self.contraction != "none" else x
        unit = (g - self.box_min) / (self.box_max - self.box_min)
        out = []
        for shape, table in zip(self.shapes, self.grids):
            u = unit * (torch.tensor(shape, device=x.device, dtype=x.dtype) - 1)
            index, weights = trilinear_lookup(u, shape)
            out.append(gather_trilinear(table, index, weights))
        return torch.cat(out, dim=1)

    def forward(self, x: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
        """x: (N, 3) points, scale: (N,) crop scale in normalised-frame units → (N, D) unit embeddings."""
        s = (torch.log(scale.clamp_min(1e-6)) - self.scale_stats[0]) / self.scale_stats[1]
        h = torch.cat([self.features(x), s[:, None].to(x.dtype)], dim=1)
        return F.normalize(self.mlp(h), dim=-1)

    def grid_parameters(self) -> list[nn.Parameter]:
        """The feature grids (sparse gradients: ``LazyAdam``)."""
        return list(self.grids)

    def mlp_parameters(self) -> list[nn.Parameter]:
        """The MLP's weights (dense: Adam)."""
        return list(self.mlp.parameters())
