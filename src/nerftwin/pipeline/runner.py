"""``nerftwin run``: chain the stages in one run folder, skipping those already complete.

A stage's key hashes the settings it builds (``Stage.settings``: the configs its function works from), the keys
of the stages it depends on and the content of any outside file it reads (the user's input); ``manifest.json``
records each stage's key when it starts
and when it finishes. A rerun skips stages finished under the same key whose outputs are present,
continues an interrupted training from its checkpoint, and reruns the rest.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

from nerftwin.errors import InputError, NerftwinError
from nerftwin.pipeline.config import RunConfig, resolve
from nerftwin.pipeline.manifest import Manifest, inputs_digest, stage_key
from nerftwin.pipeline.stages import STAGE_LIST, STAGES, Progress, RunContext, Stage, plain_settings


@dataclass
class StageReport:
    """One stage of a run: ran, skipped (complete already) or failed."""

    name: str
    status: str
    seconds: float = 0.0
    summary: dict[str, Any] = field(default_factory=dict)


@dataclass
class RunReport:
    """What ``run_pipeline`` did."""

    out: Path
    kind: str
    stages: list[StageReport]
    quality: str = "standard"
    """The budget that ran (``pipeline.config.QUALITIES``)."""

    def summary(self, name: str) -> dict[str, Any]:
        """The summary of stage ``name`` (empty when it did not run)."""
        return next((s.summary for s in self.stages if s.name == name), {})


def detect_input(path: Path, out: Path) -> tuple[str, Path, Path]:
    """What the input is: (kind, posed data folder, transforms file or folder).

    Raises:
        InputError: the input does not exist or is neither a video, a folder of photos nor a posed data set.
    """
    if not path.exists():
        raise InputError(
            f"{path} does not exist; give a video, a folder of photos or a posed data set (transforms.json)"
        )
    if path.is_file():
        if path.suffix.lower() == ".json":
            return "posed", path.parent, path
        return "video", out, out / "transforms.json"  # the frames stage says so when FFmpeg cannot read it
    if (path / "transforms.json").is_file() and path.resolve() != out.resolve():
        return "posed", path, path / "transforms.json"
    if (path / "transforms_train.json").is_file():
        return "posed", path, path
    return "photos", out, out / "transforms.json"


def plan_stages(ctx: RunContext) -> list[Stage]:
    """The stages this input and configuration need, in order."""
    return [stage for stage in STAGE_LIST if stage.enabled(ctx)]


def _check_stage_name(name: str | None, option: str, stages: list[Stage]) -> None:
    if name is None:
        return
    if name not in STAGES:
        raise InputError(f"{option} must be one of {', '.join(STAGES)}, got {name!r}")
    if name not in [s.name for s in stages]:
        raise InputError(
            f"{option} {name}: this run has no {name} stage (its stages: {', '.join(s.name for s in stages)})"
        )


def run_pipeline(
    input_path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    config: RunConfig | None = None,
    until: str | None = None,
    from_stage: str | None = None,
    on_stage: Callable[[str, int, int], None] | None = None,
    on_progress: Progress | None = None,
    on_done: Callable[[StageReport], None] | None = None,
    on_warning: Callable[[str], None] | None = None,
) -> RunReport:
    """Run every stage the input needs into ``out``, resuming where an earlier run stopped.

    Args:
        until: stop after this stage.
        from_stage: rerun this stage and every later one even if complete.
        on_stage: called as (name, index, number of stages) when a stage starts or is skipped.
        on_progress: (done, total, description) within the running stage.
        on_done: called with each stage's report (ran or skipped).
    Raises:
        NerftwinError: a stage failed (recorded in manifest.json; rerunning retries it).
        KeyboardInterrupt: interrupted; rerunning continues (training from its last checkpoint).
    """
    config = resolve(config or RunConfig())
    input_path, out = Path(input_path), Path(out)
    kind, data, transforms = detect_input(input_path, out)
    if kind == "posed" and config.marker_size is not None:
        raise InputError(
            f"{input_path} is already posed; scale it with `nerftwin scale {data} --marker-size M` first "
            "(nerftwin run never edits its input)"
        )
    out.mkdir(parents=True, exist_ok=True)
    ctx = RunContext(
        input=input_path.resolve(),
        out=out,
        kind=kind,
        data=data,
        transforms=transforms,
        config=config,
        progress=on_progress or (lambda done, total, text: None),
        warn=on_warning or (lambda message: None),
    )
    stages = plan_stages(ctx)
    _check_stage_name(until, "--until", stages)
    _check_stage_name(from_stage, "--from", stages)
    manifest = Manifest.load(out)
    manifest.data.update({"input": str(ctx.input), "kind": kind, "config": asdict(config)})
    if from_stage is not None:
        names = [s.name for s in stages]
        manifest.forget(names[names.index(from_stage) :])
    manifest.save()
    keys: dict[str, str] = {}
    reports: list[StageReport] = []
    for index, stage in enumerate(stages):
        external = inputs_digest(stage.external(ctx), out)
        identity = {
            "stage": stage.name,
            "settings": plain_settings(stage.settings(ctx)),
            "depends": [keys[d] for d in stage.depends if d in keys],
        }
        resume_key = stage_key(external, identity)
        budget = stage.budget(ctx)
        key = stage_key(external, {**identity, "budget": budget}) if budget else resume_key
        keys[stage.name] = key
        if on_stage is not None:
            on_stage(stage.name, index, len(stages))
        if manifest.is_done(stage.name, key, out):
            report = StageReport(stage.name, "skipped", 0.0, manifest.stages[stage.name].get("summary", {}))
        else:
            if manifest.started_key(stage.name) == key or manifest.resume_key(stage.name) == resume_key:
                ctx.resume.add(stage.name)  # same stage, inputs and options (another budget, maybe): continue its work
            manifest.mark_started(stage.name, key, resume_key)
            start = time.perf_counter()
            try:
                result = stage.run(ctx)
            except NerftwinError as exc:
                manifest.mark_failed(stage.name, key, str(exc))
                raise
            seconds = time.perf_counter() - start
            manifest.mark_done(stage.name, key, result.outputs, seconds, result.summary)
            report = StageReport(stage.name, "ran", seconds, result.summary)
        ctx.results[stage.name] = report.summary
        reports.append(report)
        if on_done is not None:
            on_done(report)
        if stage.name == until:
            break
    return RunReport(out=out, kind=kind, stages=reports, quality=config.quality)
