"""The training loop: random ray batches across images, Adam with exponential decay, budgets,
checkpoints every N steps, an exact ``resume`` and a JSON-lines log.

The loop is model-agnostic: it builds a model from the registry, asks it to ``render_rays`` a
batch and minimises ``losses.radiance_loss`` of the result. On the CPU, a run from a seed is
reproducible bit for bit, including across an interruption and ``resume``: the optimiser and both
random generators are checkpointed with the weights.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from nerftwin.device import torch_device
from nerftwin.errors import CheckpointError, InputError
from nerftwin.field.registry import build_model, model_config
from nerftwin.io.atomic import write_text_atomic
from nerftwin.io.runfile import CHECKPOINT_NAME
from nerftwin.render.frame import SceneFrame, make_frame
from nerftwin.scene.dataset import Dataset
from nerftwin.train.bounds import CoarsePass
from nerftwin.train.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from nerftwin.train.config import TrainConfig
from nerftwin.train.distributed import SINGLE, DistContext
from nerftwin.train.interrupt import DeferredInterrupt
from nerftwin.train.losses import psnr_from_mse
from nerftwin.train.rays import build_ray_pool
from nerftwin.train.step import border_colour, train_step
from nerftwin.train.warm_start import can_warm_start, warm_start

LOG_NAME = "train_log.jsonl"
CURVES_NAME = "curves.png"


RESUME_OVERRIDES = (
    "max_steps",
    "max_seconds",
    "device",
    "checkpoint_every",
    "checkpoint_minutes",
    "log_every",
    "chunk",
)
"""Settings a resumed run takes from the new call; everything else comes from the checkpoint."""


@dataclass
class TrainResult:
    """What a training run did."""

    run: Path
    step: int
    elapsed_s: float
    loss: float
    psnr: float
    stopped: str
    """"max_steps", "max_seconds" or "interrupted"."""


PACE_SMOOTHING = 0.8
"""Weight of the previous pace in the smoothed seconds a step (about the last 5 steps count)."""


def steps_after_growth(seconds_left: float, pace: float, growth: float) -> float:
    """Steps a budget of ``seconds_left`` holds after a grid growth ×``growth`` at ``pace`` seconds a step before it:
    a step is taken to cost √growth times more after it (samples grow with the resolution only where the occupancy
    holds something: 1.34–1.44× for a ×1.8 growth, measured on two tabletops)."""
    return max(seconds_left, 0.0) / (pace * math.sqrt(growth))


def learning_rate(config: TrainConfig, step: int) -> float:
    """lr · factor^(step / decay_steps) (NeRF's exponential decay)."""
    return config.lr * config.lr_decay_factor ** (step / config.lr_decay_steps)


def _image_names(dataset: Dataset) -> list[str]:
    names = []
    for path in dataset.image_paths:
        try:
            names.append(str(Path(path).resolve().relative_to(Path(dataset.root).resolve())))
        except ValueError:
            names.append(str(path))
    return names


def _read_log(path: Path, upto_step: int) -> list[str]:
    """Log lines with step ≤ ``upto_step`` (a torn last line is dropped)."""
    if not path.is_file():
        return []
    lines = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line)["step"] <= upto_step:
                lines.append(line)
        except (ValueError, KeyError, TypeError):
            continue
    return lines


def _collects_garbage(function: Callable[..., TrainResult]) -> Callable[..., TrainResult]:
    """``function`` followed by a garbage collection: training's pool, model and optimiser sit in reference cycles,
    and are freed before the caller goes on (an evaluation in the same process)."""

    @functools.wraps(function)
    def wrapped(*args: Any, **kwargs: Any) -> TrainResult:
        try:
            return function(*args, **kwargs)
        finally:
            gc.collect()

    return wrapped


@_collects_garbage
def train(
    dataset: Dataset,
    run: str | os.PathLike[str],
    config: TrainConfig | None = None,
    model_overrides: dict[str, Any] | None = None,
    resume: bool = False,
    overwrite: bool = False,
    on_step: Callable[[int, int, dict[str, float]], None] | None = None,
    on_status: Callable[[str], None] | None = None,
    distributed: DistContext | None = None,
    on_state: Callable[[int, dict[str, float], Checkpoint], None] | None = None,
) -> TrainResult:
    """Train a radiance model on ``dataset``'s train split; write checkpoint, config, log and curves into ``run``.

    Args:
        dataset: the posed images (``scene.dataset.load_dataset``).
        run: output folder (``checkpoint.pt``, ``config.json``, ``train_log.jsonl``, ``curves.png``).
        config: training settings (defaults: ``TrainConfig()``).
        model_overrides: model config values (e.g. {"n_layers": 4}); see the model's config class.
        resume: continue from ``run/checkpoint.pt`` with its settings (``RESUME_OVERRIDES`` come
            from ``config``); the result equals an uninterrupted run on the CPU.
        overwrite: start afresh even if ``run`` already holds a checkpoint.
        on_step: called after every step with (step, max_steps, {"loss", "psnr", "lr", "time"}).
        on_status: called with short status messages (loading, checkpoints).
        distributed: this process's rank in a data-parallel run (``train.distributed``); each rank
            draws its share of ``batch_size``, gradients are all-reduced, rank 0 writes the run.
        on_state: called after every step (after ``on_step``) with (step, metrics, the run as a
            ``Checkpoint`` would hold it now: the live model, in training mode, no optimiser state),
            in the training thread between steps, so it may render the model under ``torch.no_grad``
            (a live view); it must not change the weights or the random generators.

    Raises:
        DatasetError / PoseError: missing or mis-sized images, NaN poses, an empty train split.
        CheckpointError: ``resume`` without a usable checkpoint.
    """
    config = config or TrainConfig()
    ctx = distributed or SINGLE
    run = Path(run)
    status = on_status or (lambda message: None)
    ckpt_file = run / CHECKPOINT_NAME
    previous = None
    if resume:
        if not ckpt_file.is_file():
            raise CheckpointError(f"nothing to resume: {ckpt_file} does not exist; run without --resume")
        previous = load_checkpoint(ckpt_file)
        saved = {
            k: v for k, v in previous.train_config.items() if k in {f.name for f in dataclasses.fields(TrainConfig)}
        }
        saved.update({k: getattr(config, k) for k in RESUME_OVERRIDES})
        config = TrainConfig(**saved)
    elif ckpt_file.is_file() and not overwrite:
        raise InputError(
            f"{run} already holds a checkpoint; pass --resume to continue it or --overwrite to start again"
        )
    device = torch_device(config.device)

    train_index = dataset.split("train")
    dataset.check_images()
    coarse = None  # the coarse pass the box came from, if any: the fine grid starts from its field
    if previous is not None:
        frame: SceneFrame = previous.frame
        if len(previous.cameras) != len(dataset):
            raise CheckpointError(
                f"{ckpt_file} was trained on {len(previous.cameras)} images but the data set has {len(dataset)}; "
                "resume on the same data"
            )
        mconfig = previous.model_config
    else:
        frame, mconfig, coarse = _choose_frame(dataset, config, model_overrides, device, status, ctx)
    if config.background == "auto":  # resolved once; the checkpoint keeps the choice (and a resume reuses it)
        chosen = auto_background(dataset, config.mask_mode, frame.contraction, frame.is_ndc)
        config = dataclasses.replace(config, background=chosen)
    if config.background == "random" and not _has_alpha(dataset, config.mask_mode):
        raise InputError(
            "background 'random' needs images with alpha or masks with mask_mode 'alpha'; use white, black or learned"
        )

    status(f"loading {len(train_index)} training images")
    pool = build_ray_pool(dataset, train_index, frame, config.downscale, config.mask_mode, device)

    torch.manual_seed(config.seed)
    model = build_model(config.model, mconfig, frame.contraction)
    model.set_box(frame.box_min, frame.box_max)
    model = model.to(device)
    if coarse is not None and can_warm_start(model, frame, coarse.model, coarse.frame):
        warm_start(model, frame, coarse.model, coarse.frame)
        frame.choice["warm_start"] = "coarse_pass"
        status("the fine grid starts from the coarse pass's field")
    coarse = None
    if previous is None and config.background == "learned":  # start from the images' border colour, not grey
        with torch.no_grad():
            model.background_logit.copy_(torch.logit(border_colour(pool).clamp(0.02, 0.98)))
    optimizer = model.make_optimizer(config.lr)
    batch_gen = torch.Generator().manual_seed(ctx.rank_seed(config.seed))
    sample_gen = torch.Generator(device=device).manual_seed(ctx.rank_seed(config.seed) + 1)
    start_step, elapsed0 = 0, float(frame.choice.get("seconds", 0.0))  # the time finding the scene counts
    if previous is not None:
        model.load_state_dict(previous.model.state_dict())
        optimizer = model.make_optimizer(config.lr)  # loading may replace parameters (grids grown coarse-to-fine)
        if previous.optimizer_state is not None:
            optimizer.load_state_dict(previous.optimizer_state)
        ctx.restore_rng(batch_gen, previous.rng_state, "batch", config.seed, previous.step)
        ctx.restore_rng(sample_gen, previous.rng_state, f"sample_{device.type}", config.seed, previous.step)
        start_step, elapsed0 = previous.step, previous.elapsed_s
        status(f"resumed from {ckpt_file.name} at step {previous.step:,} ({previous.elapsed_s:.0f} s of training)")
    model.train()
    ctx.broadcast_model(model)

    log_path = run / LOG_NAME
    if ctx.is_main:  # other ranks of a distributed run write nothing
        run.mkdir(parents=True, exist_ok=True)
        log_lines = _read_log(log_path, start_step) if previous is not None else []
        write_text_atomic(log_path, "".join(line + "\n" for line in log_lines))
    log_file = open(log_path if ctx.is_main else os.devnull, "a", encoding="utf-8")

    cfg_dict = dataclasses.asdict(config)
    image_names = _image_names(dataset)

    # what a checkpoint holds of the run, besides the step, the time and the optimiser and generator states
    run_state = {
        "model": model,
        "model_name": config.model,
        "train_config": cfg_dict,
        "frame": frame,
        "cameras": dataset.cameras,
        "image_names": image_names,
        "splits": dataset.splits,
        "data_root": str(dataset.root),
        "dataset_background": dataset.background,
    }

    saved_at = [elapsed0]  # training time of the last checkpoint written

    def checkpoint(step: int, elapsed: float, collective: bool = True) -> None:
        saved_at[0] = elapsed
        rng = {"batch": batch_gen.get_state(), f"sample_{device.type}": sample_gen.get_state()}
        if collective:  # every rank's generators; rank 0's weights (re-broadcast if the ranks drifted)
            rng = ctx.gather_rng(rng)
            if not ctx.check_in_sync(model):
                status("training processes had drifted apart; continuing from rank 0's weights")
        if not ctx.is_main:
            return
        save_checkpoint(
            ckpt_file,
            **run_state,
            model_config_obj=mconfig,
            step=step,
            elapsed_s=elapsed,
            optimizer_state=optimizer.state_dict(),
            rng_state=rng,
        )
        status(f"checkpoint at step {step}")

    def live_state(step: int, elapsed: float) -> Checkpoint:
        return Checkpoint(**run_state, model_config=mconfig, step=step, elapsed_s=elapsed)

    central = pool.where_centrality(0.0, config.precrop_fraction) if start_step < config.precrop_steps else None
    if central is not None and len(central) == 0:
        central = None
    step, loss_value, psnr_value, stopped = start_step, float("nan"), float("nan"), "max_steps"
    clock = time.perf_counter()
    elapsed = elapsed0
    agreed_stop = False
    pace = None  # seconds a step, smoothed over the last steps
    interrupt = DeferredInterrupt().install()  # Ctrl-C stops between steps, so the last checkpoint is consistent
    try:
        while step < config.max_steps:
            if ctx.agree(interrupt.requested):  # every rank stops at the same step
                agreed_stop = True
                raise KeyboardInterrupt
            if config.max_seconds and ctx.agree(elapsed >= config.max_seconds):
                stopped = "max_seconds"
                break
            grow = True
            growth = model.growth_at(step)
            if growth > 1.0 and config.max_seconds and pace is not None:
                after = steps_after_growth(config.max_seconds - elapsed, pace, growth)
                grow = not ctx.agree(after < config.growth_min_steps)
                if not grow:
                    status(f"step {step}: grid growth ×{growth:.2f} skipped, ~{after:.0f} steps of the budget left")
            if model.before_step(step, grow):
                optimizer = model.make_optimizer(config.lr)
            lr = learning_rate(config, step)
            for group in optimizer.param_groups:
                group["lr"] = group.get("base_lr", config.lr) * lr / config.lr
            if step >= config.precrop_steps:
                central = None  # the warm-up is over: its index list is let go
            candidates = central
            loss, terms = train_step(
                model,
                optimizer,
                pool,
                candidates,
                config.batch_size,
                config.background,
                frame,
                batch_gen,
                sample_gen,
                device,
                ctx,
            )
            step += 1
            before, elapsed = elapsed, elapsed0 + time.perf_counter() - clock
            took = elapsed - before
            pace = took if pace is None else PACE_SMOOTHING * pace + (1 - PACE_SMOOTHING) * took
            loss_value, rgb_mse = ctx.average(
                (float(loss), terms["rgb"]), ctx.local_batch(config.batch_size) / config.batch_size
            )
            psnr_value = psnr_from_mse(rgb_mse)
            metrics = {"loss": loss_value, "psnr": psnr_value, "lr": lr, "time": elapsed}
            if step % config.log_every == 0 or step == config.max_steps:
                log_file.write(json.dumps({"step": step, **metrics}) + "\n")
                log_file.flush()
            if on_step is not None:
                on_step(step, config.max_steps, metrics)
            if on_state is not None:
                on_state(step, metrics, live_state(step, elapsed))
            due = config.checkpoint_minutes > 0 and elapsed - saved_at[0] >= 60.0 * config.checkpoint_minutes
            if (step % config.checkpoint_every == 0 or ctx.agree(due)) and step < config.max_steps:
                checkpoint(step, elapsed)
    except KeyboardInterrupt:
        stopped = "interrupted"
        log_file.close()
        if not interrupt.forced:  # a second Ctrl-C may have cut a step short: keep the last good checkpoint
            checkpoint(step, elapsed, collective=agreed_stop or not ctx.active)
        if ctx.is_main:
            _plot(run)
        raise
    finally:
        interrupt.restore()
        if not log_file.closed:
            log_file.close()
    checkpoint(step, elapsed)
    if ctx.is_main:
        _plot(run)
    return TrainResult(run, step, elapsed, loss_value, psnr_value, stopped)


def _choose_frame(
    dataset: Dataset,
    config: TrainConfig,
    model_overrides: dict[str, Any] | None,
    device: torch.device,
    status: Callable[[str], None],
    ctx: DistContext = SINGLE,
) -> tuple[SceneFrame, Any, CoarsePass | None]:
    """The normalised frame (box found by ``train.bounds.find_bounds``) and the model config, whose
    grid resolution follows the pixel footprint unless the user set it; both recorded in ``frame.choice``;
    and the last coarse pass where the box came from one. In a distributed run every rank takes rank 0's box
    (a coarse pass on a GPU need not repeat exactly) and, through the model's broadcast, rank 0's warm start."""
    from nerftwin.train.bounds import CoarseSearch, find_bounds, grid_memory_bytes, grid_resolution, ndc_resolution

    given = None if config.scene_box is None else np.reshape(np.asarray(config.scene_box, dtype=np.float64), (2, 3))

    coarse = CoarseSearch(dataset, config.mask_mode, config.background, device, config.seed)
    passes = coarse.passes
    choice = find_bounds(dataset, config.mask_mode, given, coarse, status)
    found = [p for p in passes if p.box is not None] if choice.method == "coarse_pass" else []
    last = found[-1] if found else None
    passes.clear()
    if choice.box is not None:
        choice.box = ctx.broadcast_array(choice.box)
    near_far = dataset.near_far if choice.method == "near_far" else None
    cams = dataset.cameras
    reference = (
        float(np.median(cams.fx)),
        float(np.median(cams.fy)),
        int(np.median(cams.width)),
        int(np.median(cams.height)),
    )
    frame = make_frame(
        cams.c2w,
        choice.box,
        near_far,
        config.contraction,
        config.near_plane,
        config.far_plane,
        ndc_camera=reference if choice.layout == "forward" and near_far is not None else None,
    )
    mconfig = model_config(config.model, model_overrides)
    record = choice.to_dict()
    user_set = "resolution" in (model_overrides or {})
    automatic = hasattr(mconfig, "resolution") and not user_set and frame.contraction == "none"
    n_sh = (int(getattr(mconfig, "sh_degree", 1)) + 1) ** 2
    resolution = None
    if automatic and frame.is_ndc:
        width = int(round(reference[2] / config.downscale))
        resolution, why = ndc_resolution(width, frame.box_max, grid_memory_bytes(config.max_memory), n_sh)
    elif automatic and choice.box is not None:
        resolution, why = grid_resolution(
            choice.box, dataset.cameras, config.downscale, grid_memory_bytes(config.max_memory), n_sh
        )
    if resolution is not None:
        start = min(getattr(mconfig, "resolution_start", resolution), resolution)
        mconfig = dataclasses.replace(mconfig, resolution=resolution, resolution_start=start)
        record.update(resolution=resolution, resolution_reason=why)
    if hasattr(mconfig, "resolution") and (choice.box is not None or frame.is_ndc):
        steps = max(int(mconfig.resolution) - 1, 1)
        if frame.is_ndc:
            record["voxel_size_px"] = reference[2] / config.downscale / steps
        else:
            record["voxel_size"] = float((choice.box[1] - choice.box[0]).max()) / steps
        record.setdefault("resolution", int(mconfig.resolution))
        record.setdefault("resolution_reason", "set by the user" if user_set else "the model's default")
    frame.choice = record
    if "voxel_size" in record:
        grid = (
            f"; grid {record['resolution']} along its longest side, voxel {record['voxel_size']:.3g}"
            f" ({record['resolution_reason']})"
        )
    elif "voxel_size_px" in record:
        grid = (
            f"; NDC grid {record['resolution']} across the image, {record['voxel_size_px']:.2g} px a voxel"
            f" ({record['resolution_reason']})"
        )
    else:
        grid = ""
    status(choice.describe() + grid)
    return frame, mconfig, last


def auto_background(dataset: Dataset, mask_mode: str, contraction: str = "none", ndc: bool = False) -> str:
    """``background="auto"``: "learned" for opaque images of an unbounded (contracted or NDC) scene, whose
    background lies at infinity; "white" otherwise — images with alpha (or masks used as alpha), and
    opaque images of a bounded scene, where the world beyond the box is painted on its faces.

    A learned colour in a bounded scene takes the colour of its largest surface (a green screen's
    floor), which then goes transparent: measured on the synthetic tabletop, the floor's opacity
    stays below 0.5 over most of it while the test PSNR looks good (34.4 dB against 30.1 dB white).
    """
    if _has_alpha(dataset, mask_mode) or (contraction == "none" and not ndc):
        return "white"
    return "learned"


def _has_alpha(dataset: Dataset, mask_mode: str) -> bool:
    index = dataset.split("train")
    if mask_mode == "alpha" and any(dataset.mask_paths[i] is not None for i in index):
        return True
    return dataset.alpha(int(index[0])) is not None


def _plot(run: Path) -> None:
    """Write ``curves.png`` from the log (nothing when the log is empty)."""
    from nerftwin.train.curves import plot_curves

    plot_curves(run / LOG_NAME, run / CURVES_NAME)
