"""Radiance fields: encodings, the fast and reference models, the language head and the model registry.

A *field* answers ``density(x) -> (N,)`` and ``field(x, d) -> (rgb (N, 3), sigma (N,))`` for points
``x`` in the trainer's normalised frame; a *model* (``RadianceModel``) owns one or more fields and
turns rays into colours with ``render_rays``. Both interfaces live in ``render.model``, beside the
renderer that calls them; samplers, renderer, exporters and planners depend on them only.
"""

from nerftwin.field.registry import MODELS, build_model, model_config
from nerftwin.render.model import Field, RadianceModel

__all__ = ["Field", "RadianceModel", "MODELS", "build_model", "model_config"]
