"""`run --quality`: budgets for the options left unset; explicit options win; the training takes them."""

from __future__ import annotations

import pytest

from nerftwin.errors import InputError
from nerftwin.field.registry import train_defaults
from nerftwin.pipeline.config import RunConfig, resolve


def test_each_quality_fills_what_is_left_unset():
    draft = resolve(RunConfig(quality="draft"))
    assert (draft.train_steps, draft.train_seconds, draft.max_size, draft.num_points, draft.mesh_resolution) == (
        500,
        150.0,
        800,
        300_000,
        128,
    )
    standard = resolve(RunConfig())
    assert (standard.quality, standard.train_steps, standard.train_seconds, standard.max_size) == (
        "standard",
        1300,
        300.0,
        1600,
    )
    best = resolve(RunConfig(quality="best"))
    assert (best.train_steps, best.train_seconds, best.mesh_resolution) == (0, 0.0, 256)


def test_explicit_options_win_over_the_quality():
    config = resolve(RunConfig(quality="draft", train_steps=42, max_size=640, train_seconds=0.0))
    assert (config.train_steps, config.max_size, config.train_seconds, config.num_points) == (42, 640, 0.0, 300_000)


def test_the_training_takes_the_quality_and_best_the_models_full_schedule(tmp_path):
    from nerftwin.pipeline.stages import RunContext, _train_config

    def trained(quality: str):
        config = resolve(RunConfig(quality=quality))
        ctx = RunContext(config=config, input=tmp_path, out=tmp_path, kind="posed", data=tmp_path, transforms=tmp_path)
        return _train_config(ctx)

    assert (trained("draft").max_steps, trained("draft").max_seconds) == (500, 150.0)
    assert trained("best").max_steps == train_defaults("fast")["max_steps"] and trained("best").max_seconds == 0.0


def test_an_unknown_quality_is_refused():
    with pytest.raises(InputError, match="draft, standard, best"):
        resolve(RunConfig(quality="ultra"))
