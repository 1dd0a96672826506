"""The model registry: a name → a config dataclass and a constructor (``--model NAME``).

A new model registers itself with ``register_model``; the trainer, checkpoint and CLI only go
through ``build_model`` / ``model_config``, so they never import a model by name.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

from nerftwin.errors import InputError
from nerftwin.render.model import RadianceModel


@dataclass(frozen=True)
class ModelSpec:
    """How to make one kind of model."""

    name: str
    config_class: type
    build: Callable[[Any, str], RadianceModel]
    """(config, contraction) → model."""
    description: str = ""
    train_defaults: dict[str, Any] = dataclasses.field(default_factory=dict)
    """Training settings this model wants unless the user says otherwise (e.g. batch_size)."""


MODELS: dict[str, ModelSpec] = {}


def register_model(spec: ModelSpec) -> None:
    """Add (or replace) a model kind."""
    MODELS[spec.name] = spec


def _spec(name: str) -> ModelSpec:
    if name not in MODELS:
        raise InputError(f"unknown model {name!r}; choose one of {', '.join(sorted(MODELS))}")
    return MODELS[name]


def _coerce(value: Any, kind: Any, key: str) -> Any:
    if not isinstance(value, str):
        return value
    kind = {"int": int, "float": float, "bool": bool, "str": str}.get(kind, kind)
    if isinstance(kind, str):  # another annotation (e.g. "tuple[int, ...]"): the config parses the text itself
        return value
    try:
        if kind is bool:
            if value.lower() not in ("1", "0", "true", "false", "yes", "no"):
                raise ValueError(value)
            return value.lower() in ("1", "true", "yes")
        return kind(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"model option {key}={value!r} is not a valid {getattr(kind, '__name__', kind)}") from exc


def model_config(name: str, overrides: dict[str, Any] | None = None) -> Any:
    """The config dataclass of model ``name`` with ``overrides`` (strings are converted to the field types)."""
    spec = _spec(name)
    fields = {f.name: f for f in dataclasses.fields(spec.config_class)}
    values = {}
    for key, value in (overrides or {}).items():
        if key not in fields:
            raise InputError(f"model {name!r} has no option {key!r}; options: {', '.join(fields)}")
        values[key] = _coerce(value, fields[key].type, key)
    return spec.config_class(**values)


def train_defaults(name: str) -> dict[str, Any]:
    """The training settings model ``name`` overrides by default (``TrainConfig`` field → value)."""
    return dict(_spec(name).train_defaults)


def build_model(name: str, config: Any = None, contraction: str = "none") -> RadianceModel:
    """A new, untrained model of kind ``name``."""
    spec = _spec(name)
    if config is None:
        config = spec.config_class()
    return spec.build(config, contraction)


def _register_builtin() -> None:
    from nerftwin.field.fast import FastConfig, FastModel
    from nerftwin.field.vanilla import VanillaConfig, VanillaNeRF

    register_model(
        ModelSpec(
            "fast",
            FastConfig,
            lambda config, contraction: FastModel(config, contraction),
            "voxel grids + occupancy grid, coarse-to-fine, sparse updates: minutes on a CPU",
            train_defaults={"batch_size": 4096, "max_steps": 5000, "lr_decay_steps": 10_000, "precrop_steps": 0},
        )
    )
    register_model(
        ModelSpec(
            "vanilla",
            VanillaConfig,
            lambda config, contraction: VanillaNeRF(config, contraction),
            "reference NeRF: 8×256 coarse + fine MLPs",
        )
    )


_register_builtin()
