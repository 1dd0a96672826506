"""Options made from config dataclasses: docstrings as help, comment lines as sections, names and types, and the
config a command receives; and `run`, whose every RunConfig field is an option."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from nerftwin.cli import app
from nerftwin.cli_options import Flag, field_docs, field_sections, with_config
from nerftwin.pipeline.config import RunConfig


@dataclass
class _Base:
    size: int = 3
    """Edge in pixels,
    on two lines."""


@dataclass
class _Settings(_Base):
    name: str = "cube"
    """What it is."""
    # optimisation
    rate: float | None = None
    """Step size (None: automatic, from ``size``; see ``notes``)."""
    fast: bool = False
    weights: str | None = None
    """A file."""
    # output
    keep: bool | None = None
    """Keep or drop (None: decide)."""


def _app(**kwargs) -> tuple[typer.Typer, list]:
    app = typer.Typer()
    seen: list = []

    @app.command()
    @with_config(_Settings, **kwargs)
    def go(target: str = typer.Argument(...), config: _Settings = _Settings()) -> None:
        seen.append((target, config))

    return app, seen


def test_docstrings_and_sections_are_read_from_the_source():
    assert field_docs(_Settings) == {
        "size": "Edge in pixels, on two lines.",
        "name": "What it is.",
        "rate": "Step size (None: automatic, from ``size``; see ``notes``).",
        "weights": "A file.",
        "keep": "Keep or drop (None: decide).",
    }
    assert field_sections(_Settings) == {
        "rate": "optimisation",
        "fast": "optimisation",
        "weights": "optimisation",
        "keep": "output",
    }


def test_the_command_gets_the_config_of_its_options(tmp_path):
    flags = {"keep": Flag(("--keep/--drop",)), "weights": Flag(path=True)}
    app, seen = _app(flags=flags)
    result = CliRunner().invoke(app, ["there"])
    assert result.exit_code == 0, result.output
    assert seen[-1] == ("there", _Settings())
    args = [
        "here",
        "--size",
        "7",
        "--name",
        "ball",
        "--rate",
        "0.5",
        "--fast",
        "--weights",
        str(tmp_path / "w.pt"),
        "--drop",
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert seen[-1] == (
        "here",
        _Settings(size=7, name="ball", rate=0.5, fast=True, weights=str(tmp_path / "w.pt"), keep=False),
    )
    assert isinstance(seen[-1][1].weights, str)
    result = CliRunner().invoke(app, ["x", "--size", "seven"])
    assert result.exit_code == 2 and "--size" in result.output and "integer" in result.output


def test_help_shows_the_docstrings_in_their_sections():
    app, _ = _app()
    text = CliRunner().invoke(app, ["--help"], env={"COLUMNS": "200"}).output
    assert "Edge in pixels, on two lines." in text and "Step size (None: automatic, from --size; see notes)." in text
    assert text.index("optimisation") < text.index("--rate") < text.index("output") < text.index("--keep")


@dataclass
class _Live:
    port: int = 80
    """Port (see ``side``)."""
    side: int = 5
    """Longest side."""


def test_stacked_configs_with_a_prefix_each_get_their_own_options():
    app = typer.Typer()
    seen: list = []

    @app.command()
    @with_config(_Live, parameter="live", prefix="view_", flags={"side": Flag(("--view-px",))}, panel="live view")
    @with_config(_Settings)
    def go(target: str = typer.Argument(...), config: _Settings = None, live: _Live = None) -> None:
        seen.append((target, config, live))

    result = CliRunner().invoke(app, ["t", "--size", "4", "--view-port", "81", "--view-px", "9"])
    assert result.exit_code == 0, result.output
    assert seen[-1] == ("t", _Settings(size=4), _Live(port=81, side=9))
    assert CliRunner().invoke(app, ["t", "--port", "81"]).exit_code == 2  # only the prefixed name exists
    text = CliRunner().invoke(app, ["--help"], env={"COLUMNS": "200"}).output
    assert "Port (see --view-px)." in text  # a field named in a docstring is shown as its option, renamed or not
    assert text.index("live view") < text.index("--view-port") and text.index("--size") < text.index("live view")
    with pytest.raises(TypeError, match="also fields"):
        with_config(_Live, parameter="live")(with_config(_Settings)(lambda config=None, live=None, port=1: None))


def test_mistakes_in_the_declaration_fail_at_once():
    with pytest.raises(TypeError, match="no field colour"):
        _app(flags={"colour": Flag(("--colour",))})

    @dataclass
    class NoDefault:
        size: int

    with pytest.raises(TypeError, match="has no default"):
        with_config(NoDefault)(lambda config=None: None)
    with pytest.raises(TypeError, match="also fields"):
        with_config(_Settings)(lambda size=1, config=None: None)


def test_run_has_an_option_for_every_run_config_field(monkeypatch, tmp_path):
    import nerftwin.cli as cli

    received = []
    monkeypatch.setattr(cli, "_run_with_progress", lambda *args: received.append(args) or None)
    monkeypatch.setattr(cli, "_print_run", lambda result: None)
    changed = {
        "preset": "object",
        "quality": "draft",
        "num_frames": 40,
        "max_size": 640,
        "drop_misaligned": False,
        "matcher": "exhaustive",
        "mapper": "global",
        "camera_model": "PINHOLE",
        "max_features": 1024,
        "accept_suspect": True,
        "marker_size": 0.05,
        "masks": True,
        "model": "vanilla",
        "train_steps": 7,
        "train_seconds": 9.5,
        "background": "black",
        "view_dependent": False,
        "downscale": 2,
        "device": "cpu",
        "checkpoint_every": 3,
        "drop_missing": False,
        "seed": 4,
        "lpips_weights": str(tmp_path / "l.pt"),
        "num_points": 123,
        "min_accumulation": 0.25,
        "objects_step": "none",
        "eps": 0.01,
        "min_points": 5,
        "eps_density": 1.5,
        "objects": "largest",
        "drop_on_planes": False,
        "keep": "wall",
        "remove": "chair",
        "encoder": "test",
        "encoder_weights": str(tmp_path / "c.pt"),
        "mesh_resolution": 64,
        "mesh_format": "obj",
        "texture": True,
        "target_faces": 500,
        "report": False,
    }
    assert set(changed) == {f.name for f in dataclasses.fields(RunConfig)}  # a new field needs a line here
    switches = {
        "drop_misaligned": "--keep-misaligned",
        "view_dependent": "--view-independent",
        "drop_on_planes": "--keep-on-planes",
        "drop_missing": "--no-drop-missing",
        "report": "--no-report",
        "accept_suspect": "--accept-suspect",
        "masks": "--masks",
        "texture": "--texture",
    }
    args = ["run", "video.mp4", "-o", str(tmp_path / "out"), "--until", "train"]
    for name, value in changed.items():
        args += [switches[name]] if name in switches else [f"--{name.replace('_', '-')}", str(value)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    source, output, config, until, from_stage = received[0]
    assert (source, output, until, from_stage) == (Path("video.mp4"), tmp_path / "out", "train", None)
    assert config == RunConfig(**changed)
