"""Sizes of the language head (``field.language``): a plain dataclass, importable without torch."""

from __future__ import annotations

from dataclasses import dataclass

from nerftwin.errors import InputError


@dataclass
class LanguageConfig:
    """Configuration of the language head."""

    resolutions: tuple[int, ...] = (16, 32, 64, 128)
    """Grid points along the longest side of the box, per level."""
    features: int = 4
    """Features per grid point and level."""
    hidden: int = 64
    """Width of the MLP's hidden layers."""
    layers: int = 2
    """Hidden layers of the MLP."""
    init_std: float = 0.01
    """Standard deviation of the initial grid features."""

    def __post_init__(self) -> None:
        if isinstance(self.resolutions, (str, list)):
            parts = self.resolutions.split(",") if isinstance(self.resolutions, str) else self.resolutions
            self.resolutions = tuple(int(p) for p in parts if str(p).strip())
        if not self.resolutions or min(self.resolutions) < 2:
            raise InputError(f"language grid resolutions must be ≥ 2, got {self.resolutions}")
        if self.features < 1 or self.hidden < 1 or self.layers < 1:
            raise InputError("language features, hidden and layers must be ≥ 1")
