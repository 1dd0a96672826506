"""Training the language head of a run (``nerftwin train DATA --language``), and loading it.

After the radiance field is trained, every training pixel the field renders opaque is placed at
its rendered median depth (the surface point the exported cloud holds too). Each step draws a
batch of those pixels and, per pixel, a crop fraction f uniformly in the pyramid's range; the
target is the pyramid embedding at that pixel and fraction, the head's input the surface point
and the crop's size in the scene, f · min(H, W) / f_y · depth (LERF's scale). The loss is
1 − cosine. LERF trains the language field beside the radiance field on detached weights, so the
geometry it sees is the radiance field's either way; training it second, on the finished
geometry, leaves the radiance trainer untouched. The head is written to ``RUN/language.pt``
(loaded with ``weights_only=True``) and ``RUN/language.json``.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from nerftwin.errors import CheckpointError, InputError
from nerftwin.field.fast import MultiOptimizer
from nerftwin.field.language import LanguageField
from nerftwin.field.language_config import LanguageConfig
from nerftwin.field.sparse_grid import LazyAdam
from nerftwin.io.atomic import atomic_path, write_json_atomic
from nerftwin.io.runfile import checkpoint_path
from nerftwin.semantic.config import LanguageTrainConfig
from nerftwin.semantic.encoders import ImageTextEncoder
from nerftwin.semantic.pyramid import CropPyramid, PyramidConfig, dataset_pyramid
from nerftwin.train.checkpoint import Checkpoint, load_checkpoint

LANGUAGE_NAME = "language.pt"
LANGUAGE_FORMAT = "nerftwin-language"
LANGUAGE_VERSION = 1
Progress = Callable[[int, int], None]


@dataclass
class SurfacePixels:
    """Training pixels with a surface: P entries.

    Attributes:
        image_ids: (P,) frame index. u, v: (P,) pixel-centre coordinates at training resolution.
        points: (P, 3) surface points in the model frame. depth: (P,) distance along the ray, model units.
        crop_scale: (P,) min(H, W) / f_y of the pixel's camera: crop fraction × this × depth = crop size.
    """

    image_ids: np.ndarray
    u: np.ndarray
    v: np.ndarray
    points: np.ndarray
    depth: np.ndarray
    crop_scale: np.ndarray


def surface_pixels(
    ckpt: Checkpoint,
    indices: np.ndarray,
    downscale: int,
    min_accumulation: float = 0.5,
    on_view: Progress | None = None,
) -> SurfacePixels:
    """Render frames ``indices`` at training resolution and keep each opaque pixel's median-depth point."""
    from nerftwin.render.renderer import render_camera
    from nerftwin.scene.rays import camera_rays, pixel_grid

    cameras = ckpt.cameras.scaled(1.0 / downscale) if downscale != 1 else ckpt.cameras
    background = ckpt.render_background()
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("i", "u", "v", "p", "d", "s")}
    for n, i in enumerate(indices):
        i = int(i)
        out = render_camera(ckpt.model, ckpt.frame, cameras, i, background)
        origins, directions = camera_rays(cameras, i)
        depth = out["depth_median"].reshape(-1)
        keep = (out["accumulation"].reshape(-1) >= min_accumulation) & np.isfinite(depth)
        uv = pixel_grid(int(cameras.width[i]), int(cameras.height[i]))[keep]
        world = origins[keep] + directions[keep] * depth[keep, None]
        parts["i"].append(np.full(int(keep.sum()), i, dtype=np.int64))
        parts["u"].append(uv[:, 0])
        parts["v"].append(uv[:, 1])
        parts["p"].append(ckpt.frame.points_to_model(world).astype(np.float32))
        parts["d"].append((depth[keep] * ckpt.frame.scale).astype(np.float32))
        short = min(float(cameras.width[i]), float(cameras.height[i]))
        parts["s"].append(np.full(int(keep.sum()), short / float(cameras.fy[i]), dtype=np.float32))
        if on_view is not None:
            on_view(n + 1, len(indices))
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in parts.items()}
    if len(cat["i"]) == 0:
        raise InputError(
            "the trained field renders no opaque pixel in the training views; train longer or lower min_accumulation"
        )
    return SurfacePixels(cat["i"], cat["u"], cat["v"], cat["p"].reshape(-1, 3), cat["d"], cat["s"])


@dataclass
class LanguageHead:
    """A loaded language head.

    Attributes:
        field: the head (eval mode). encoder: identity of the encoder it was trained with.
        encoder_kind: "openclip" or "test". pyramid: the crop pyramid settings used.
        scale_range: (2,) 5th and 95th percentile of the training crop scales, world units.
        info: the rest of ``language.json`` (steps, loss, timings).
    """

    field: LanguageField
    encoder: str
    encoder_kind: str
    pyramid: PyramidConfig
    scale_range: np.ndarray
    info: dict[str, Any]


def language_path(run: str | os.PathLike[str]) -> Path:
    """``RUN/language.pt`` for a run folder or its checkpoint file."""
    return checkpoint_path(run).parent / LANGUAGE_NAME


def train_language(
    run: str | os.PathLike[str],
    dataset: Any,
    encoder: ImageTextEncoder,
    encoder_kind: str,
    config: LanguageTrainConfig | None = None,
    device: str | torch.device = "cpu",
    on_step: Callable[[int, int, float], None] | None = None,
    on_progress: Callable[[str, int, int], None] | None = None,
    on_status: Callable[[str], None] | None = None,
) -> LanguageHead:
    """Train the language head of a trained run on ``dataset`` (its training split) and save it.

    Args:
        run: the run folder (``checkpoint.pt`` must exist).
        dataset: the data set the run was trained on (``scene.dataset.Dataset``).
        encoder: crops → embeddings for the pyramid; ``encoder_kind`` is recorded with it.
        on_step: (step, steps, loss) after each step. on_progress: (stage, done, total) while the
            pyramid is built ("pyramid") and the surfaces rendered ("surfaces").
    """
    config = config or LanguageTrainConfig()
    status = on_status or (lambda message: None)
    progress = on_progress or (lambda stage, done, total: None)
    ckpt = load_checkpoint(run, device=device)
    if len(ckpt.cameras) != len(dataset):
        raise CheckpointError(
            f"{run} was trained on {len(ckpt.cameras)} images but the data set has {len(dataset)}; "
            "use the run's data set"
        )
    downscale = int(ckpt.train_config.get("downscale", 1))
    pyramid_config = dataclasses.replace(config.pyramid, downscale=downscale)
    train_index = np.asarray(ckpt.splits.get("train", np.arange(len(ckpt.cameras))))
    clock = time.perf_counter()
    pyramid = dataset_pyramid(
        dataset, train_index, encoder, pyramid_config, on_image=lambda d, t: progress("pyramid", d, t), on_status=status
    )
    pyramid_s = time.perf_counter() - clock
    pixels = surface_pixels(
        ckpt, train_index, downscale, config.min_accumulation, on_view=lambda d, t: progress("surfaces", d, t)
    )
    head = fit_language_head(pixels, pyramid, ckpt, config, device, on_step)
    world_scales = pixels.crop_scale * pixels.depth / ckpt.frame.scale
    fractions = pyramid_config.fractions
    scale_range = np.array(
        [np.percentile(world_scales * fractions[0], 5), np.percentile(world_scales * fractions[-1], 95)]
    )
    info = {
        "steps": config.steps,
        "batch_size": config.batch_size,
        "loss": head["loss"],
        "pixels": len(pixels.image_ids),
        "images": len(train_index),
        "pyramid_seconds": pyramid_s,
        "train_seconds": head["seconds"],
    }
    save_language(
        language_path(run), head["field"], encoder.identity(), encoder_kind, pyramid_config, scale_range, info
    )
    status(f"language head written to {language_path(run)}")
    return load_language(run, device)


def fit_language_head(
    pixels: SurfacePixels,
    pyramid: CropPyramid,
    ckpt: Checkpoint,
    config: LanguageTrainConfig,
    device: str | torch.device = "cpu",
    on_step: Callable[[int, int, float], None] | None = None,
) -> dict[str, Any]:
    """The optimisation loop: returns {"field", "loss" (mean of the last 10 % of steps), "seconds"}."""
    device = torch.device(device)
    torch.manual_seed(config.seed)
    frame = ckpt.frame
    head = LanguageField(config.head, pyramid.dim, frame.box_min, frame.box_max, frame.contraction).to(device)
    fractions = pyramid.config.fractions
    points = torch.as_tensor(pixels.points, device=device)
    size_per_fraction = torch.as_tensor(pixels.crop_scale * pixels.depth, device=device)
    mid = torch.log(size_per_fraction * float(np.mean(fractions)))
    head.set_scale_stats(
        torch.cat(
            [
                mid + float(np.log(fractions[0] / np.mean(fractions))),
                mid + float(np.log(fractions[-1] / np.mean(fractions))),
            ]
        )
    )
    optimizer = MultiOptimizer(
        [
            LazyAdam([{"params": head.grid_parameters(), "lr": config.grid_lr}], betas=(0.9, 0.99), eps=1e-15),
            torch.optim.Adam([{"params": head.mlp_parameters(), "lr": config.mlp_lr}]),
        ]
    )
    rng = np.random.default_rng(config.seed)
    losses: list[float] = []
    clock = time.perf_counter()
    head.train()
    for step in range(config.steps):
        index = rng.integers(0, len(pixels.image_ids), config.batch_size)
        fraction = rng.uniform(fractions[0], fractions[-1], config.batch_size)
        target = torch.as_tensor(
            pyramid.targets(pixels.image_ids[index], pixels.u[index], pixels.v[index], fraction), device=device
        )
        idx = torch.as_tensor(index, device=device)
        scale = size_per_fraction[idx] * torch.as_tensor(fraction, dtype=torch.float32, device=device)
        pred = head(points[idx], scale)
        loss = (1.0 - (pred * target).sum(dim=-1)).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
        if on_step is not None:
            on_step(step + 1, config.steps, losses[-1])
    head.eval()
    tail = losses[-max(1, len(losses) // 10) :]
    return {"field": head, "loss": float(np.mean(tail)), "seconds": time.perf_counter() - clock}


def save_language(
    path: Path,
    head: LanguageField,
    encoder: str,
    encoder_kind: str,
    pyramid: PyramidConfig,
    scale_range: np.ndarray,
    info: dict[str, Any],
) -> Path:
    """Write ``language.pt`` (tensors and plain values only) and ``language.json`` atomically."""
    meta = {
        "format": LANGUAGE_FORMAT,
        "version": LANGUAGE_VERSION,
        "encoder": encoder,
        "encoder_kind": encoder_kind,
        "dim": head.dim,
        "contraction": head.contraction,
        "head": dataclasses.asdict(head.config),
        "pyramid": dataclasses.asdict(pyramid),
        "scale_range": [float(s) for s in scale_range],
        "info": info,
    }
    payload = {**meta, "state": {k: v.detach().cpu() for k, v in head.state_dict().items()}}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    write_json_atomic(path.with_suffix(".json"), meta)
    return path


def load_language(run: str | os.PathLike[str], device: str | torch.device = "cpu") -> LanguageHead:
    """Load ``RUN/language.pt``.

    Raises:
        CheckpointError: the run has no language head (trained without ``--language``), or the file is unusable.
    """
    path = language_path(run)
    if not path.is_file():
        raise CheckpointError(
            f"{checkpoint_path(run).parent} has no language head ({LANGUAGE_NAME}): it was trained without --language. "
            f"Add one with `nerftwin train DATA -o RUN --resume --max-steps <the run's steps> --language` "
            f"(the radiance field is kept), "
            f"or use `nerftwin remove --mode project`, which needs no language training"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        if payload.get("format") != LANGUAGE_FORMAT or payload.get("version") != LANGUAGE_VERSION:
            raise CheckpointError(
                f"{path} is not a nerftwin language head of version {LANGUAGE_VERSION}; retrain with --language"
            )
        state = payload["state"]
        head = LanguageField(
            LanguageConfig(**payload["head"]),
            int(payload["dim"]),
            state["box_min"],
            state["box_max"],
            payload["contraction"],
        )
        head.load_state_dict(state)
    except CheckpointError:
        raise
    except Exception as exc:  # torch.load and load_state_dict raise many kinds on bad files
        raise CheckpointError(
            f"{path} is corrupt or does not match ({type(exc).__name__}: {exc}); retrain with --language"
        ) from exc
    return LanguageHead(
        head.to(device).eval(),
        payload["encoder"],
        payload["encoder_kind"],
        PyramidConfig(**payload["pyramid"]),
        np.asarray(payload["scale_range"], dtype=np.float64),
        dict(payload["info"]),
    )
