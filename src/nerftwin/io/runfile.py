"""The run file (``run/checkpoint.pt``) as stored: a payload of tensors and plain values, written atomically with a
SHA-256 of its own contents and the previous file kept, read back with ``torch.load(weights_only=True)`` and checked
(format, version, checksum, layout). Turning a payload into a model is ``train.checkpoint``'s job; this layer only
knows the file, so every stage can rely on the same checks.
"""

from __future__ import annotations

import hashlib
import os
import pickle
from pathlib import Path
from typing import Any

import torch

from nerftwin import __version__
from nerftwin.cameras import Cameras
from nerftwin.errors import CheckpointError
from nerftwin.io.atomic import atomic_path

CHECKPOINT_FORMAT = "nerftwin-checkpoint"
CHECKPOINT_VERSION = 1
"""Bumped whenever the stored layout changes; other versions are refused with a clear error."""
CHECKPOINT_NAME = "checkpoint.pt"
PREVIOUS_NAME = "checkpoint.prev.pt"
"""The checkpoint a save replaced: the fallback when ``checkpoint.pt`` is corrupt."""
CONFIG_NAME = "config.json"
CHECKSUM_KEY = "payload_sha256"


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


def write_run_file(path: str | os.PathLike[str], payload: dict[str, Any]) -> Path:
    """Write a checkpoint payload atomically, with its SHA-256 (``payload_sha256``), keeping the file it replaces as
    ``checkpoint.prev.pt``; returns the path."""
    path = Path(path)
    payload = {**payload, CHECKSUM_KEY: payload_digest(payload)}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
        _keep_previous(path)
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


def read_run_file(path: Path) -> dict[str, Any]:
    """The payload of one checkpoint file, loaded with ``torch.load(weights_only=True)``; its format, version,
    SHA-256 and layout checked (no model is built: ``train.checkpoint.load_checkpoint`` does that).

    Raises:
        CheckpointError: corrupt, truncated, refused (Python objects other than tensors and plain values), not a
            nerftwin checkpoint, of another version, or malformed.
    """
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
    return payload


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
