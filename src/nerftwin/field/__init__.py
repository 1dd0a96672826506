"""Radiance fields: encodings, the fast and reference models, the language head and the model registry.

A *field* answers ``density(x) -> (N,)`` and ``field(x, d) -> (rgb (N, 3), sigma (N,))`` for points
``x`` in the trainer's normalised frame; a *model* (``RadianceModel``) owns one or more fields and
turns rays into colours with ``render_rays``. Both interfaces live in ``render.model``, beside the
renderer that calls them; samplers, renderer, exporters and planners depend on them only.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "Field": "nerftwin.render.model",
    "RadianceModel": "nerftwin.render.model",
    "MODELS": "nerftwin.field.registry",
    "build_model": "nerftwin.field.registry",
    "model_config": "nerftwin.field.registry",
}
__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    """The package's names, imported on first use: its plain config modules load without torch."""
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(_EXPORTS[name]), name)
