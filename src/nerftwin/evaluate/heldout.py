"""Evaluate a trained run on held-out views: PSNR, SSIM and LPIPS (mean ± std, 004 Table 1).

Writes ``RUN/eval.json`` and ``RUN/eval/<split>_<frame>.png`` (truth | render | error).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from nerftwin.errors import DatasetError
from nerftwin.evaluate.config import EvalConfig
from nerftwin.evaluate.images import psnr, ssim
from nerftwin.evaluate.lpips import LPIPS, load_lpips, lpips_weights_path
from nerftwin.io.atomic import write_json_atomic
from nerftwin.io.images import write_image
from nerftwin.render.renderer import render_camera
from nerftwin.scene.dataset import Dataset
from nerftwin.train.checkpoint import Checkpoint
from nerftwin.train.rays import load_frame, training_cameras

ERROR_SCALE = 0.25
"""Absolute errors of this size or more show at the top of the error colour map."""


def _stats(values: list[float]) -> dict[str, float]:
    array = np.asarray(values, dtype=np.float64)
    return {"mean": float(array.mean()), "std": float(array.std())}


def error_image(truth: np.ndarray, render: np.ndarray) -> np.ndarray:
    """(H, W, 3) colour map (magma) of the mean absolute error per pixel, saturating at ``ERROR_SCALE``."""
    from matplotlib import colormaps

    err = np.abs(truth - render).mean(axis=-1) / ERROR_SCALE
    return colormaps["magma"](np.clip(err, 0.0, 1.0))[..., :3].astype(np.float32)


def evaluate_run(
    checkpoint: Checkpoint,
    dataset: Dataset,
    run: str | os.PathLike[str],
    config: EvalConfig | None = None,
    lpips_model: LPIPS | None = None,
    on_image: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Render every view of ``config.split`` and compare it with its image.

    The truth is composited over the background the model renders with, at the training
    resolution (``downscale``). LPIPS uses ``lpips_model`` or the weights file of
    ``config.lpips_weights`` / ``$NERFTWIN_LPIPS_WEIGHTS``; without one it is null with a reason.

    Returns:
        the ``eval.json`` content (also written to ``run/eval.json``).
    """
    config = config or EvalConfig()
    run = Path(run)
    if len(dataset) != len(checkpoint.cameras):
        raise DatasetError(
            f"the run was trained on {len(checkpoint.cameras)} images but {dataset.root} has {len(dataset)}; "
            "evaluate on the same data set"
        )
    index = dataset.split(config.split)
    dataset.check_images()
    reason = ""
    if lpips_model is None:
        path, reason = lpips_weights_path(config.lpips_weights)
        if path is not None:
            lpips_model = load_lpips(path, checkpoint.device)
    downscale = int(checkpoint.train_config.get("downscale", 1))
    cameras = training_cameras(dataset.cameras, downscale)
    smallest = int(min(cameras.width[index].min(), cameras.height[index].min()))
    if lpips_model is not None and smallest < lpips_model.min_size:
        reason = (
            f"images are {smallest} px, LPIPS ({lpips_model.net}) needs at least {lpips_model.min_size} px per side"
        )
        lpips_model = None
    background = checkpoint.render_background()
    truth_bg = (
        background.cpu().numpy() if checkpoint.train_config.get("background") != "learned" else dataset.background
    )
    mask_mode = checkpoint.train_config.get("mask_mode", "loss")
    per_image = []
    start = time.perf_counter()
    for done, i in enumerate(index):
        premultiplied, alpha, _ = load_frame(dataset, int(i), downscale, "alpha" if mask_mode == "alpha" else "ignore")
        truth = np.clip(premultiplied + (1.0 - alpha)[..., None] * truth_bg[None, None, :], 0.0, 1.0)
        rendered = render_camera(checkpoint.model, checkpoint.frame, cameras, int(i), background, config.chunk)["rgb"]
        if truth.shape != rendered.shape:
            raise DatasetError(
                f"frame {i}: image {truth.shape[1]}×{truth.shape[0]} but render {rendered.shape[1]}×{rendered.shape[0]}"
            )
        entry = {
            "index": int(i),
            "file": str(dataset.image_paths[i].name),
            "psnr": psnr(truth, rendered),
            "ssim": ssim(truth, rendered),
        }
        entry["lpips"] = lpips_model.distance(truth, rendered) if lpips_model is not None else None
        per_image.append(entry)
        if config.write_images:
            panel = np.concatenate([truth, rendered, error_image(truth, rendered)], axis=1)
            write_image(run / "eval" / f"{config.split}_{int(i):05d}.png", panel)
        if on_image is not None:
            on_image(done + 1, len(index))
    seconds = time.perf_counter() - start
    result: dict[str, Any] = {
        "split": config.split,
        "n_images": len(per_image),
        "psnr": _stats([e["psnr"] for e in per_image]),
        "ssim": _stats([e["ssim"] for e in per_image]),
        "lpips": _stats([e["lpips"] for e in per_image]) if lpips_model is not None else None,
        "lpips_net": lpips_model.net if lpips_model is not None else None,
        "lpips_reason": None if lpips_model is not None else reason,
        "per_image": per_image,
        "step": checkpoint.step,
        "model": checkpoint.model_name,
        "data": str(dataset.root),
        "resolution": [int(cameras.width[index[0]]), int(cameras.height[index[0]])],
        "seconds_per_image": seconds / max(len(per_image), 1),
        "std": "population standard deviation over the split's images",
    }
    write_json_atomic(run / "eval.json", result)
    return result
