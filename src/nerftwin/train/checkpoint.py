"""The self-contained run checkpoint: ``run/checkpoint.pt`` plus a readable ``run/config.json``.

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
import hashlib
import os
import pickle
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
from nerftwin.io.atomic import atomic_path, write_json_atomic
from nerftwin.render.frame import SceneFrame
from nerftwin.render.model import RadianceModel

CHECKPOINT_FORMAT = "nerftwin-checkpoint"
CHECKPOINT_VERSION = 1
"""Bumped whenever the stored layout changes; other versions are refused with a clear error."""
CHECKPOINT_NAME = "checkpoint.pt"
PREVIOUS_NAME = "checkpoint.prev.pt"
"""The checkpoint a save replaced: the fallback when ``checkpoint.pt`` is corrupt."""
CONFIG_NAME = "config.json"
CHECKSUM_KEY = "payload_sha256"


class CheckpointFallbackWarning(NerftwinWarning):
    """``checkpoint.pt`` was unusable and the previous checkpoint was loaded instead."""


def payload_digest(payload: Any) -> str:
    """SHA-256 (hex) of a checkpoint payload's contents: keys, plain values and tensor bytes, in a
    fixed order (the ``payload_sha256`` entry itself left out)."""
    digest = hashlib.sha256()
    _feed(digest, {k: v for k, v in payload.items() if k != CHECKSUM_KEY} if isinstance(payload, dict) else payload)
    return digest.hexdigest()


def _feed(digest: Any, value: Any) -> None:
    """Add ``value`` to ``digest`` with a type tag, recursing into containers."""
    if isinstance(value, torch.Tensor):
        t = value.detach().cpu().contiguous()
        digest.update(f"T{t.dtype}{tuple(t.shape)}".encode())
        digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    elif isinstance(value, dict):
        digest.update(f"D{len(value)}".encode())
        for key in sorted(value, key=repr):
            _feed(digest, key)
            _feed(digest, value[key])
    elif isinstance(value, (list, tuple)):
        digest.update(f"L{len(value)}".encode())
        for item in value:
            _feed(digest, item)
    else:
        digest.update(f"V{type(value).__name__}:{value!r};".encode())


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
    payload[CHECKSUM_KEY] = payload_digest(payload)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
        _keep_previous(path)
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


def _keep_previous(path: Path) -> None:
    """Keep the checkpoint about to be replaced as ``checkpoint.prev.pt`` (hard link; copy where links fail)."""
    if not path.is_file():
        return
    previous = path.with_name(PREVIOUS_NAME)
    staged = path.with_name(f".{PREVIOUS_NAME}.tmp")
    if staged.exists():
        staged.unlink()
    try:
        os.link(path, staged)
    except OSError:
        import shutil

        shutil.copyfile(path, staged)
    os.replace(staged, previous)


def checkpoint_path(run: str | os.PathLike[str]) -> Path:
    """The checkpoint file of a run folder (or the file itself when given one)."""
    run = Path(run)
    return run if run.suffix == ".pt" else run / CHECKPOINT_NAME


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
    """Load and check one checkpoint file (no fallback)."""
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "unsupported global" not in str(exc).lower():  # a refused class, not a damaged byte stream
            raise CheckpointError(
                f"{path} is corrupt, truncated or not a PyTorch file (UnpicklingError); retrain or restore it"
            ) from exc
        raise CheckpointError(
            f"{path} was refused: it holds Python objects other than tensors and plain values, which could run code; "
            "nerftwin never unpickles those, so use a checkpoint written by nerftwin train"
        ) from exc
    except Exception as exc:  # torch raises RuntimeError, EOFError, ... on bad files
        raise CheckpointError(
            f"{path} is corrupt, truncated or not a PyTorch file ({type(exc).__name__}); retrain or restore it"
        ) from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not a nerftwin checkpoint")
    version = payload.get("version")
    if version != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{path} is checkpoint version {version} (nerftwin {payload.get('nerftwin_version', '?')}); this nerftwin "
            f"({__version__}) reads version {CHECKPOINT_VERSION}: retrain, or use the nerftwin that wrote it"
        )
    stored = payload.get(CHECKSUM_KEY)  # absent only in checkpoints written before checksums were added
    if stored is not None and stored != payload_digest(payload):
        raise CheckpointError(
            f"{path} is corrupt or incomplete: its contents do not match the SHA-256 stored with them; "
            f"restore it, or resume from {PREVIOUS_NAME} / retrain"
        )
    _check_schema(payload, path)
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


_SCHEMA: dict[str, type | tuple[type, ...]] = {
    "model_name": str,
    "model_config": dict,
    "train_config": dict,
    "model_state": dict,
    "frame": dict,
    "cameras": dict,
    "image_names": list,
    "splits": dict,
    "data_root": str,
    "step": int,
    "elapsed_s": (int, float),
    "dataset_background": list,
}
"""Required top-level entries of a checkpoint payload and their types."""


def _check_schema(payload: dict[str, Any], path: Path) -> None:
    """Refuse payloads whose entries are missing or of the wrong kind (before anything is built from them)."""
    for key, kind in _SCHEMA.items():
        if key not in payload:
            raise CheckpointError(f"{path} is incomplete: it has no {key!r}; retrain")
        if not isinstance(payload[key], kind) or isinstance(payload[key], bool):
            raise CheckpointError(
                f"{path} is incomplete or malformed: {key!r} is a {type(payload[key]).__name__}; retrain"
            )
    if not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in payload["model_state"].items()):
        raise CheckpointError(f"{path} is malformed: model_state must map names to tensors; retrain")
    if not all(isinstance(v, torch.Tensor) for v in payload["splits"].values()) or not all(
        isinstance(n, str) for n in payload["image_names"]
    ):
        raise CheckpointError(f"{path} is malformed: splits must be tensors and image_names strings; retrain")
    if payload["step"] < 0:
        raise CheckpointError(f"{path} is malformed: step {payload['step']} is negative; retrain")
