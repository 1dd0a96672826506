"""The self-contained run checkpoint: ``run/checkpoint.pt`` plus a readable ``run/config.json``.

The checkpoint holds the model weights and config, the training config, the cameras (world frame),
the image names and splits, the scene frame (similarity world → model, scene box, ray bounds), the
optimiser and random-number states (for an exact resume) and the step. Only tensors and plain
Python values are stored, and it is loaded with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nerftwin import __version__
from nerftwin.errors import CheckpointError, NerftwinError
from nerftwin.field.base import RadianceModel
from nerftwin.field.registry import build_model, model_config
from nerftwin.io.atomic import atomic_path, write_json_atomic
from nerftwin.render.frame import SceneFrame
from nerftwin.scene.cameras import Cameras

CHECKPOINT_FORMAT = "nerftwin-checkpoint"
CHECKPOINT_VERSION = 1
"""Bumped whenever the stored layout changes; other versions are refused with a clear error."""
CHECKPOINT_NAME = "checkpoint.pt"
CONFIG_NAME = "config.json"


def cameras_to_dict(cameras: Cameras) -> dict[str, Any]:
    """Cameras as tensors (float64) and the model name."""
    return {
        "c2w": torch.from_numpy(cameras.c2w.copy()),
        "fx": torch.from_numpy(cameras.fx.copy()),
        "fy": torch.from_numpy(cameras.fy.copy()),
        "cx": torch.from_numpy(cameras.cx.copy()),
        "cy": torch.from_numpy(cameras.cy.copy()),
        "width": torch.from_numpy(cameras.width.copy()),
        "height": torch.from_numpy(cameras.height.copy()),
        "distortion": torch.from_numpy(cameras.distortion.copy()),
        "camera_model": cameras.camera_model,
    }


def cameras_from_dict(data: dict[str, Any]) -> Cameras:
    """Inverse of ``cameras_to_dict``."""
    arrays = {k: data[k].numpy() for k in ("c2w", "fx", "fy", "cx", "cy", "width", "height", "distortion")}
    return Cameras(**arrays, camera_model=data["camera_model"])


@dataclass
class Checkpoint:
    """A loaded run.

    Attributes:
        model: the radiance model, on ``device``, in eval mode.
        model_name: registry name ("vanilla", ...).
        model_config: the model's config dataclass.
        train_config: the training configuration as a dict (``TrainConfig`` fields).
        frame: the normalised scene frame.
        cameras: every data-set camera, world frame, at the original image resolution.
        image_names: (N) image paths relative to the data folder.
        splits: split name → frame indices.
        data_root: the data folder the run was trained on.
        step: optimisation steps done.
        elapsed_s: training time so far.
        dataset_background: (3,) colour the training images were composited on.
        optimizer_state, rng_state: for resuming (None when not stored).
        path: the file it came from.
    """

    model: RadianceModel
    model_name: str
    model_config: Any
    train_config: dict[str, Any]
    frame: SceneFrame
    cameras: Cameras
    image_names: list[str]
    splits: dict[str, np.ndarray]
    data_root: str
    step: int
    elapsed_s: float
    dataset_background: np.ndarray
    optimizer_state: dict[str, Any] | None = None
    rng_state: dict[str, torch.Tensor] = field(default_factory=dict)
    path: Path | None = None

    @property
    def device(self) -> torch.device:
        """Where the model lives."""
        return self.model.background_logit.device

    def render_background(self) -> torch.Tensor:
        """(3,) background colour for rendering: the trained fixed or learned colour; the
        training images' background for a run trained on random backgrounds."""
        kind = self.train_config.get("background", "white")
        if kind == "learned":
            return self.model.learned_background().detach()
        if kind == "black":
            return torch.zeros(3, device=self.device)
        if kind == "white":
            return torch.ones(3, device=self.device)
        return torch.as_tensor(self.dataset_background, dtype=torch.float32, device=self.device)

    @torch.no_grad()
    def density_world(self, points: np.ndarray, chunk: int = 65536) -> np.ndarray:
        """σ at world points, in world units (per metre when poses are metric).

        Args:
            points: (N, 3) world coordinates.

        Returns:
            (N,) float32 densities.
        """
        model_points = torch.as_tensor(self.frame.points_to_model(points), dtype=torch.float32, device=self.device)
        out = [self.model.field.density(model_points[i : i + chunk]) for i in range(0, len(model_points), chunk)]
        sigma = torch.cat(out) if out else torch.zeros(0, device=self.device)
        return (sigma * self.frame.scale).cpu().numpy().astype(np.float32)


def save_checkpoint(
    path: str | os.PathLike[str],
    *,
    model: RadianceModel,
    model_name: str,
    model_config_obj: Any,
    train_config: dict[str, Any],
    frame: SceneFrame,
    cameras: Cameras,
    image_names: list[str],
    splits: dict[str, np.ndarray],
    data_root: str,
    step: int,
    elapsed_s: float,
    dataset_background: np.ndarray,
    optimizer_state: dict[str, Any] | None = None,
    rng_state: dict[str, torch.Tensor] | None = None,
) -> Path:
    """Write ``checkpoint.pt`` atomically and ``config.json`` beside it; returns the checkpoint path."""
    path = Path(path)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "nerftwin_version": __version__,
        "model_name": model_name,
        "model_config": dataclasses.asdict(model_config_obj),
        "train_config": dict(train_config),
        "model_state": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "frame": frame.to_dict(),
        "cameras": cameras_to_dict(cameras),
        "image_names": list(image_names),
        "splits": {k: torch.as_tensor(np.asarray(v, dtype=np.int64)) for k, v in splits.items()},
        "data_root": str(data_root),
        "step": int(step),
        "elapsed_s": float(elapsed_s),
        "dataset_background": [float(v) for v in dataset_background],
        "optimizer_state": optimizer_state,
        "rng_state": {k: v.cpu() for k, v in (rng_state or {}).items()},
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    write_json_atomic(path.parent / CONFIG_NAME, {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "nerftwin_version": __version__,
        "model": model_name,
        "model_config": payload["model_config"],
        "train_config": payload["train_config"],
        "frame": payload["frame"],
        "scene_box": frame.scene_box_world.tolist(),
        "world_to_model": frame.world_to_model.tolist(),
        "data": str(data_root),
        "n_images": len(image_names),
        "splits": {k: int(len(v)) for k, v in splits.items()},
        "step": int(step),
        "elapsed_s": float(elapsed_s),
    })
    return path


def checkpoint_path(run: str | os.PathLike[str]) -> Path:
    """The checkpoint file of a run folder (or the file itself when given one)."""
    run = Path(run)
    return run if run.suffix == ".pt" else run / CHECKPOINT_NAME


def load_checkpoint(run: str | os.PathLike[str], device: torch.device | str = "cpu") -> Checkpoint:
    """Load a run's checkpoint (a run folder or the ``.pt`` file) with ``weights_only=True``.

    Raises:
        CheckpointError: the file is missing, corrupt, not a nerftwin checkpoint, or of another version.
    """
    path = checkpoint_path(run)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}; train first (nerftwin train DATA -o RUN)")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises RuntimeError, EOFError, UnpicklingError, ... on bad files
        raise CheckpointError(f"{path} is corrupt, truncated or not a PyTorch file ({type(exc).__name__}); retrain or restore it") from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not a nerftwin checkpoint")
    version = payload.get("version")
    if version != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{path} is checkpoint version {version} (nerftwin {payload.get('nerftwin_version', '?')}); this nerftwin "
            f"({__version__}) reads version {CHECKPOINT_VERSION}: retrain, or use the nerftwin that wrote it"
        )
    try:
        name = payload["model_name"]
        config = model_config(name, payload["model_config"])
        frame = SceneFrame.from_dict(payload["frame"])
        model = build_model(name, config, frame.contraction)
        model.load_state_dict(payload["model_state"])
        cameras = cameras_from_dict(payload["cameras"])
        splits = {k: v.numpy() for k, v in payload["splits"].items()}
        checkpoint = Checkpoint(
            model=model.to(device).eval(),
            model_name=name,
            model_config=config,
            train_config=dict(payload["train_config"]),
            frame=frame,
            cameras=cameras,
            image_names=list(payload["image_names"]),
            splits=splits,
            data_root=payload["data_root"],
            step=int(payload["step"]),
            elapsed_s=float(payload["elapsed_s"]),
            dataset_background=np.asarray(payload["dataset_background"], dtype=np.float32),
            optimizer_state=payload.get("optimizer_state"),
            rng_state=dict(payload.get("rng_state") or {}),
            path=path,
        )
    except NerftwinError as exc:
        raise CheckpointError(f"{path} cannot be used: {exc}") from exc
    except (KeyError, RuntimeError, TypeError, ValueError, AttributeError) as exc:
        raise CheckpointError(f"{path} is incomplete or does not match its model ({type(exc).__name__}: {exc}); retrain") from exc
    return checkpoint
