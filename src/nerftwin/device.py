"""Device choice: the torch device for training and rendering, the pycolmap device for SfM."""

from __future__ import annotations

from typing import TYPE_CHECKING

from nerftwin.errors import InputError, NotAvailableError

if TYPE_CHECKING:
    import torch


def torch_device(name: str) -> "torch.device":
    """The torch device for "auto", "cpu" or "cuda" (raises when CUDA is asked for but absent)."""
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise InputError("--device cuda: no CUDA GPU is available to PyTorch here; use --device cpu or auto")
    if name not in ("cpu", "cuda"):
        raise InputError(f"device must be auto, cpu or cuda, got {name!r}")
    return torch.device(name)


def colmap_device(name: str) -> str:
    """ "cpu" or "cuda" for a requested SfM device; "cuda" needs a CUDA build of pycolmap."""
    import pycolmap

    if name == "auto":
        return "cuda" if pycolmap.has_cuda else "cpu"
    if name == "cuda" and not pycolmap.has_cuda:
        raise NotAvailableError(
            "this pycolmap build has no CUDA support; use --device cpu (or auto), or install a CUDA build of pycolmap"
        )
    return name
