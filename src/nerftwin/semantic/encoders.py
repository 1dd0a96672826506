"""Image-text encoders: the protocol the pyramid and the relevancy use, and the OpenCLIP adapter.

An encoder maps image crops and phrases into one embedding space of unit vectors. LERF (and 001)
use OpenCLIP ViT-B/16; nerftwin never downloads weights, so the adapter loads them from a local
file (``--encoder-weights PATH`` or ``$NERFTWIN_CLIP_WEIGHTS``). ``encoder="test"`` selects the
deterministic calibration encoder of ``synthetic.encoder`` (synthetic scenes only).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from nerftwin.errors import InputError, NotAvailableError
from nerftwin.io.digest import file_sha256

WEIGHTS_ENV = "NERFTWIN_CLIP_WEIGHTS"
"""Environment variable naming the local OpenCLIP weights file."""
DEFAULT_ARCH = "ViT-B-16"
"""LERF's OpenCLIP architecture."""
ENCODERS = ("openclip", "test")

WEIGHTS_HELP = (
    "OpenCLIP weights are never downloaded by nerftwin. On a machine with internet, fetch the file of LERF's model "
    "(ViT-B-16, laion2b_s34b_b88k): open_clip_pytorch_model.bin (or open_clip_model.safetensors) from "
    "https://huggingface.co/laion/CLIP-ViT-B-16-laion2B-s34B-b88K, copy it here and pass --encoder-weights PATH "
    f"(or set {WEIGHTS_ENV}=PATH); for synthetic scenes, --encoder test needs no weights"
)


@runtime_checkable
class ImageTextEncoder(Protocol):
    """Crops and phrases → unit embeddings of one space."""

    dim: int
    """Embedding width D."""

    def identity(self) -> str:
        """A string that changes whenever the embeddings would (model, weights): the pyramid cache key."""

    def encode_images(self, crops: np.ndarray) -> np.ndarray:
        """crops: (N, h, w, 3) float RGB in [0, 1] (one crop size per call) → (N, D) unit float32."""

    def encode_text(self, phrases: Sequence[str]) -> np.ndarray:
        """phrases: M strings → (M, D) unit float32."""


def unit_rows(x: np.ndarray) -> np.ndarray:
    """Rows of ``x`` (N, D) scaled to unit length (zero rows stay zero), float32."""
    x = np.asarray(x, dtype=np.float32)
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    return np.where(norm > 0, x / np.maximum(norm, 1e-12), 0.0).astype(np.float32)


def weights_path(explicit: str | os.PathLike[str] | None = None) -> Path:
    """The OpenCLIP weights file: ``explicit`` or ``$NERFTWIN_CLIP_WEIGHTS``.

    Raises:
        InputError: neither is set, or the file does not exist (the message says where to get it).
    """
    value = explicit if explicit not in (None, "") else os.environ.get(WEIGHTS_ENV, "")
    if not value:
        raise InputError(f"no OpenCLIP weights given. {WEIGHTS_HELP}")
    path = Path(value).expanduser()
    if not path.is_file():
        raise InputError(f"OpenCLIP weights file {path} does not exist. {WEIGHTS_HELP}")
    return path


def read_state_dict(path: Path) -> dict:
    """Tensors of an OpenCLIP checkpoint (.safetensors, or a torch file read with ``weights_only=True``).

    Accepts a bare state dict or one under ``state_dict`` (training checkpoints), and strips a
    ``module.`` prefix (DistributedDataParallel).
    """
    import torch

    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(path))
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch / safetensors raise many kinds on a bad file
        raise InputError(
            f"{path} is not a readable OpenCLIP weights file ({type(exc).__name__}: {exc}). {WEIGHTS_HELP}"
        ) from exc
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not state or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise InputError(f"{path} holds no OpenCLIP state dict (a mapping of names to tensors)")
    if all(k.startswith("module.") for k in state):
        state = {k[len("module.") :]: v for k, v in state.items()}
    return state


def _import_open_clip():  # noqa: ANN202 - the module
    try:
        import open_clip
    except Exception as exc:  # ImportError, or a broken torchvision raising RuntimeError on import
        raise NotAvailableError(
            f"the OpenCLIP encoder needs open_clip_torch (and a torchvision matching your torch): "
            f"pip install 'nerftwin[language]' "
            f"({type(exc).__name__}: {exc}); synthetic scenes can use --encoder test"
        ) from exc
    return open_clip


class OpenClipEncoder:
    """OpenCLIP image and text towers with weights from a local file.

    Args:
        weights: the weights file (else ``$NERFTWIN_CLIP_WEIGHTS``).
        arch: an OpenCLIP model name (``open_clip.list_models()``); LERF's ViT-B-16 by default.
        device: torch device for the towers.
        batch_size: crops per forward pass.
    """

    def __init__(
        self,
        weights: str | os.PathLike[str] | None = None,
        arch: str = DEFAULT_ARCH,
        device: str = "cpu",
        batch_size: int = 64,
    ) -> None:
        import torch

        self.weights = weights_path(weights)  # first: a missing file is the likelier problem, and says what to do
        open_clip = _import_open_clip()
        if arch not in open_clip.list_models():
            raise InputError(
                f"unknown OpenCLIP architecture {arch!r}; "
                f"choose one of open_clip.list_models() (LERF uses {DEFAULT_ARCH})"
            )
        state = read_state_dict(self.weights)
        model = open_clip.create_model(arch, pretrained=None, device="cpu")
        try:
            model.load_state_dict(state, strict=True)
        except RuntimeError as exc:
            first = str(exc).splitlines()[0]
            raise InputError(
                f"{self.weights} does not fit OpenCLIP {arch} ({first}); "
                "pass the weights of that architecture or --encoder-arch"
            ) from exc
        self.model = model.to(device).eval()
        self.arch = arch
        self.device = torch.device(device)
        self.batch_size = batch_size
        self.tokenizer = open_clip.get_tokenizer(arch)
        size = model.visual.image_size
        self.image_size = tuple(size) if isinstance(size, (tuple, list)) else (int(size), int(size))
        getter = getattr(open_clip, "get_model_preprocess_cfg", None)  # open_clip ≥ 2.24; older: CLIP's constants
        cfg = (getter(model) if getter is not None else None) or {}
        self.mean = torch.tensor(cfg.get("mean", open_clip.OPENAI_DATASET_MEAN), dtype=torch.float32).view(1, 3, 1, 1)
        self.std = torch.tensor(cfg.get("std", open_clip.OPENAI_DATASET_STD), dtype=torch.float32).view(1, 3, 1, 1)
        with torch.no_grad():
            self.dim = int(self.model.encode_text(self.tokenizer(["a"]).to(self.device)).shape[-1])
        self._sha = file_sha256(self.weights)

    def identity(self) -> str:
        """``openclip:<arch>:<sha256 of the weights>``."""
        return f"openclip:{self.arch}:{self._sha}"

    def encode_images(self, crops: np.ndarray) -> np.ndarray:
        """(N, h, w, 3) crops → (N, D): bicubic resize to the tower's input, CLIP normalisation, unit rows."""
        import torch
        import torch.nn.functional as F

        crops = np.asarray(crops, dtype=np.float32)
        if crops.ndim != 4 or crops.shape[-1] != 3:
            raise InputError(f"crops must be (N, h, w, 3), got {crops.shape}")
        out = []
        with torch.no_grad():
            for s in range(0, len(crops), self.batch_size):
                x = torch.from_numpy(crops[s : s + self.batch_size]).permute(0, 3, 1, 2)
                x = F.interpolate(x, size=self.image_size, mode="bicubic", align_corners=False).clamp(0.0, 1.0)
                x = ((x - self.mean) / self.std).to(self.device)
                out.append(self.model.encode_image(x).float().cpu().numpy())
        return unit_rows(np.concatenate(out) if out else np.zeros((0, self.dim), np.float32))

    def encode_text(self, phrases: Sequence[str]) -> np.ndarray:
        """M phrases → (M, D) unit rows."""
        import torch

        with torch.no_grad():
            tokens = self.tokenizer(list(phrases)).to(self.device)
            return unit_rows(self.model.encode_text(tokens).float().cpu().numpy())


def build_encoder(
    kind: str, weights: str | os.PathLike[str] | None = None, arch: str = DEFAULT_ARCH, device: str = "cpu"
) -> ImageTextEncoder:
    """The encoder called ``kind``: "openclip" (local weights) or "test" (synthetic calibration encoder).

    Raises:
        InputError: unknown kind, missing or unusable weights. NotAvailableError: open_clip not installed.
    """
    if kind == "openclip":
        return OpenClipEncoder(weights, arch=arch, device=device)
    if kind == "test":
        from nerftwin.synthetic.encoder import SyntheticColourEncoder

        return SyntheticColourEncoder()
    raise InputError(f"unknown encoder {kind!r}; choose one of {', '.join(ENCODERS)}")
