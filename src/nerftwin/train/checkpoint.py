"""The self-contained run checkpoint: ``run/checkpoint.pt`` plus a readable ``run/config.json`` (the file itself —
payload, checksum, previous copy, checks — is ``io.runfile``; here it becomes a model).

The checkpoint holds the model weights and config, the training config, the cameras (world frame),
the image names and splits, the scene frame (similarity world → model, scene box, ray bounds), the
optimiser and random-number states (for an exact resume) and the step. Only tensors and plain
Python values are stored, and it is loaded with ``torch.load(weights_only=True)`` and a schema check.

Integrity: the payload carries a SHA-256 of its own contents (``payload_sha256``), verified on
load, so a flipped bit or a half-copied file is detected. Each save keeps the checkpoint it replaces
as ``checkpoint.prev.pt`` (a hard link, so no copy); when ``checkpoint.pt`` is corrupt, loading a
run folder falls back to the previous one with a ``CheckpointFallbackWarning``.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nerftwin import __version__
from nerftwin.cameras import Cameras
from nerftwin.errors import CheckpointError, NerftwinError, NerftwinWarning
from nerftwin.field.registry import build_model, model_config
from nerftwin.io.atomic import write_json_atomic
from nerftwin.io.runfile import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    CHECKPOINT_VERSION,
    CONFIG_NAME,
    PREVIOUS_NAME,
    cameras_from_dict,
    cameras_to_dict,
    checkpoint_path,
    read_run_file,
    write_run_file,
)
from nerftwin.render.frame import SceneFrame
from nerftwin.render.model import RadianceModel


class CheckpointFallbackWarning(NerftwinWarning):
    """``checkpoint.pt`` was unusable and the previous checkpoint was loaded instead."""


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
    write_run_file(path, payload)
    write_json_atomic(
        path.parent / CONFIG_NAME,
        {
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
        },
    )
    return path


def load_checkpoint(run: str | os.PathLike[str], device: torch.device | str = "cpu") -> Checkpoint:
    """Load a run's checkpoint (a run folder or the ``.pt`` file) with ``weights_only=True``.

    The stored SHA-256 and the layout are checked. When ``checkpoint.pt`` is unusable and
    ``checkpoint.prev.pt`` lies beside it, that one is loaded with a ``CheckpointFallbackWarning``.

    Raises:
        CheckpointError: the file is missing, corrupt, refused (a pickle holding more than tensors
            and plain values), not a nerftwin checkpoint, or of another version.
    """
    path = checkpoint_path(run)
    previous = path.with_name(PREVIOUS_NAME)
    if not path.is_file():
        if path.name == CHECKPOINT_NAME and previous.is_file():
            return _fallback(previous, device, f"{path} is missing")
        raise CheckpointError(f"no checkpoint at {path}; train first (nerftwin train DATA -o RUN)")
    try:
        return _load_file(path, device)
    except CheckpointError as exc:
        if path.name != CHECKPOINT_NAME or not previous.is_file():
            raise
        try:
            return _fallback(previous, device, str(exc))
        except CheckpointError:
            raise exc from None


def _fallback(previous: Path, device: torch.device | str, why: str) -> Checkpoint:
    """Load ``checkpoint.prev.pt``, warning that the newer checkpoint was not used."""
    checkpoint = _load_file(previous, device)
    warnings.warn(
        f"{why}; loaded the previous checkpoint {previous} (step {checkpoint.step}) instead",
        CheckpointFallbackWarning,
        stacklevel=3,
    )
    return checkpoint


def _load_file(path: Path, device: torch.device | str) -> Checkpoint:
    """Load and check one checkpoint file (no fallback) and rebuild its model."""
    payload = read_run_file(path)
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
        raise CheckpointError(
            f"{path} is incomplete or does not match its model ({type(exc).__name__}: {exc}); retrain"
        ) from exc
    return checkpoint
