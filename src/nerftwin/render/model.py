"""The two interfaces everything else depends on: a ``Field`` and a ``RadianceModel``.

Points ``x`` are in the trainer's normalised frame (``render.frame.SceneFrame``: the scene box maps
into [−1, 1]³); a field applies the scene contraction itself, so callers never need to know it.
Densities are per unit length of that frame; ``SceneFrame.scale`` converts them to world units.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Protocol, runtime_checkable

import torch
from torch import nn


@runtime_checkable
class Field(Protocol):
    """A radiance field: density σ(x) and view-dependent colour c(x, d)."""

    def density(self, x: torch.Tensor) -> torch.Tensor:
        """x: (N, 3) points → (N,) density σ ≥ 0."""

    def __call__(self, x: torch.Tensor, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (N, 3) points, d: (N, 3) unit view directions → rgb (N, 3) in [0, 1], sigma (N,)."""


class RadianceModel(nn.Module, ABC):
    """A trainable model: one or more fields plus the sampling that turns rays into pixels.

    Subclasses set ``name`` and ``config``, expose the field used for export as ``field`` and
    implement ``render_rays``. The trainer, renderer and checkpoint only use this class's
    methods, so a new model (e.g. hash grids with an occupancy grid) plugs in through
    ``field.registry`` without touching them.

    Every model carries ``background_logit`` (3,), the learned background colour used when
    training with ``background="learned"`` (sigmoid of it; unused otherwise).
    """

    name: str = "base"

    def __init__(self) -> None:
        super().__init__()
        self.background_logit = nn.Parameter(torch.zeros(3))

    @property
    @abstractmethod
    def field(self) -> Field:
        """The field that exporters and planners query (the fine network for NeRF)."""

    def learned_background(self) -> torch.Tensor:
        """(3,) learned background colour in [0, 1]."""
        return torch.sigmoid(self.background_logit)

    @abstractmethod
    def render_rays(
        self,
        origins: torch.Tensor,
        directions: torch.Tensor,
        near: torch.Tensor,
        far: torch.Tensor,
        background: torch.Tensor,
        spacing: str = "linear",
        perturb: bool = False,
        generator: torch.Generator | None = None,
    ) -> dict[str, torch.Tensor]:
        """Render R rays.

        Args:
            origins, directions: (R, 3) rays in the normalised frame, unit directions.
            near, far: (R,) ray bounds (far ≥ near; equal bounds render the background).
            background: (R, 3) colour composited behind each ray.
            spacing: "linear", "disparity" or "piecewise" (``render.samplers.SPACINGS``).
            perturb: jitter samples (training); False makes rendering deterministic.
            generator: random source for the jitter.

        Returns:
            at least "rgb" (R, 3), "depth" (R,) expected, "depth_median" (R,), "accumulation" (R,),
            and outside training "depth_spread" (R,) (the interquartile range of the termination
            distance); optionally "weights" / "t" (R, S) and extra entries. Entries named
            ``rgb_<stage>`` (e.g. "rgb_coarse") are supervised too, and entries named
            ``loss_<name>`` (scalars) are added to the training loss as they are.
        """

    def param_groups(self, lr: float) -> list[dict]:
        """Optimiser parameter groups (one group at ``lr`` unless a model needs several)."""
        return [{"params": [p for p in self.parameters() if p.requires_grad], "lr": lr}]

    # ------------------------------------------------------------- training hooks (defaults)
    def set_box(self, box_min: object, box_max: object) -> None:
        """Called once by the trainer with the scene box in the normalised frame (3,) each.
        Models that allocate grids over the box use it; the default does nothing."""

    def make_optimizer(self, lr: float) -> torch.optim.Optimizer:
        """The optimiser (Adam over ``param_groups``). Groups may carry ``base_lr``: the trainer
        sets each group's rate to ``base_lr`` (else ``lr``) times the decay of the schedule."""
        return torch.optim.Adam(self.param_groups(lr))

    def growth_at(self, step: int) -> float:
        """How many times finer the model's grid gets before ``step`` (1: it does not grow then). The default never
        grows."""
        return 1.0

    def before_step(self, step: int, grow: bool = True) -> bool:
        """Called before each training step (``grow`` False: skip the growth ``growth_at`` announces); return True
        when parameters were replaced (the trainer then makes a new optimiser). The default does nothing."""
        return False
