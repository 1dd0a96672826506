"""Settings of the language head's training (``semantic.training``): a plain dataclass, importable without torch."""

from __future__ import annotations

from dataclasses import dataclass, field

from nerftwin.errors import InputError
from nerftwin.field.language_config import LanguageConfig
from nerftwin.semantic.pyramid import PyramidConfig


@dataclass
class LanguageTrainConfig:
    """Settings of the language head's training."""

    steps: int = 2000
    """Optimisation steps."""
    batch_size: int = 4096
    """Pixels per step, drawn across all training images."""
    grid_lr: float = 0.02
    """Learning rate of the feature grids (LazyAdam)."""
    mlp_lr: float = 2e-3
    """Learning rate of the MLP (Adam)."""
    min_accumulation: float = 0.5
    """Pixels the field renders less opaque than this have no surface and are not used."""
    seed: int = 0
    """Seed of the initial weights and the batches."""
    pyramid: PyramidConfig = field(default_factory=PyramidConfig)
    """Crop pyramid settings (``downscale`` is taken from the run)."""
    head: LanguageConfig = field(default_factory=LanguageConfig)
    """Language head sizes."""

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1:
            raise InputError("language steps and batch size must be ≥ 1")
        if not 0 <= self.min_accumulation <= 1:
            raise InputError(f"min_accumulation must be in [0, 1], got {self.min_accumulation}")
