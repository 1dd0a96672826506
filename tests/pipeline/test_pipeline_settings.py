"""Each run stage's key hashes the configs it builds: plain settings by hand, JSON without a fallback, and an option
reaching exactly the stages whose configs hold it."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from nerftwin.capture.frames import FramesConfig
from nerftwin.pipeline.config import RunConfig, resolve
from nerftwin.pipeline.stages import STAGE_LIST, RunContext, plain_settings

NEEDS_FILES = {"isolate", "cloud"}
"""Stages whose settings read earlier outputs (the trained field's box, the poses' summary)."""


@dataclass
class _Inner:
    box: tuple[float, float] = (1.0, 2.0)


@dataclass
class _Outer:
    path: Path = Path("a/b")
    inner: _Inner = dataclasses.field(default_factory=_Inner)


def test_plain_settings_by_hand():
    assert plain_settings({"x": _Outer(), "n": 3, "names": ("a", "b")}) == {
        "x": {"path": "a/b", "inner": {"box": [1.0, 2.0]}},
        "n": 3,
        "names": ["a", "b"],
    }


def _context(tmp_path: Path, **options) -> RunContext:
    config = resolve(RunConfig(**options))
    return RunContext(tmp_path / "in.mp4", tmp_path, "video", tmp_path, tmp_path / "transforms.json", config)


def _settings(ctx: RunContext) -> dict[str, str]:
    return {
        s.name: json.dumps(plain_settings(s.settings(ctx)), sort_keys=True)  # no default=: every value is JSON
        for s in STAGE_LIST
        if s.name not in NEEDS_FILES
    }


def test_an_option_reaches_exactly_the_stages_whose_configs_hold_it(tmp_path):
    base = _settings(_context(tmp_path))
    assert json.loads(base["frames"]) == dataclasses.asdict(FramesConfig(num_frames=120, max_size=1600))
    changed = {
        "num_frames": (60, {"frames"}),
        "max_features": (1024, {"poses"}),
        "marker_size": (0.05, {"scale"}),
        "downscale": (2, {"train"}),
        "train_steps": (700, set()),  # a budget: it enters the train key through Stage.budget instead
        "lpips_weights": ("w.pt", {"eval"}),
        "mesh_format": ("obj", {"meshes"}),
        "keep": ("wall", {"remove"}),
        "seed": (5, {"poses", "train"}),  # and cloud and isolate, whose configs hold it as well
    }
    for option, (value, stages) in changed.items():
        other = _settings(_context(tmp_path, **{option: value}))
        assert {name for name in base if other[name] != base[name]} == stages, option

    train = next(s for s in STAGE_LIST if s.name == "train")
    assert train.budget(_context(tmp_path, train_steps=700)) != train.budget(_context(tmp_path))
