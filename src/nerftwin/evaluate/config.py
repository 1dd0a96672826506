"""Held-out evaluation settings (``EvalConfig``), importable without torch (the command line builds its options
from them)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class EvalConfig:
    """Held-out evaluation settings."""

    split: str = "test"
    """Which split to evaluate: test, val or train."""
    lpips_weights: str | None = None
    """LPIPS weights file (tensors-only .pt); None: ``$NERFTWIN_LPIPS_WEIGHTS``, else the file ``nerftwin
    setup-weights`` wrote, else no LPIPS (null, with the reason)."""
    write_images: bool = True
    """Write truth | render | error PNGs into ``RUN/eval/``."""
    chunk: int = 8192
    """Rays per forward pass (memory only)."""
