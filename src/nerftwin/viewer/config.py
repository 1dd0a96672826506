"""Settings of the run viewer (``nerftwin view``) and of the live training view (``nerftwin train --view``):
plain dataclasses, importable without viser or torch."""

from __future__ import annotations

from dataclasses import dataclass

from nerftwin.errors import InputError

DEFAULT_HOST = "127.0.0.1"
"""Viewers bind this address unless told otherwise: this machine only."""


@dataclass
class ViewerConfig:
    """Settings of the viewer."""

    max_points: int = 500_000
    """Most points sent per cloud (a random subset of bigger clouds)."""
    thumbnail_side: int = 96
    """Longest side in pixels of the image shown in each camera frustum; 0 = no images."""
    max_thumbnails: int = 400
    """Frustums beyond this many are drawn without their image."""


@dataclass
class LiveViewConfig:
    """Settings of the live training view."""

    host: str = DEFAULT_HOST
    """Address to bind; the default serves this machine only. 0.0.0.0 serves the network: anyone who can reach it
    sees the renders."""
    port: int = 8080
    """Port to serve on (the next free one if it is taken; 0 = any free port)."""
    every: int = 100
    """Render the chosen camera every this many steps (and at the first step, the last step and
    the step after another camera is chosen)."""
    max_side: int = 128
    """Longest side in pixels of the live render (the camera is scaled down to it, never up)."""
    camera: int = 0
    """Initially chosen camera: its position in the train split."""
    chunk: int = 8192
    """Rays per forward pass of the live render (memory, not results)."""

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise InputError(f"view port must be in 0..65535, got {self.port}")
        if self.every < 1 or self.max_side < 1 or self.chunk < 1:
            raise InputError("view every, max side and chunk must be ≥ 1")
        if self.camera < 0:
            raise InputError(f"view camera must be ≥ 0, got {self.camera}")
