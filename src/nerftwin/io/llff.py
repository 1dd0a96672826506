"""LLFF's ``poses_bounds.npy``: (N, 17) = a 3×5 matrix per image (rotation columns down, right,
back; translation; height, width, focal) flattened row-major, then near and far depth bounds."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.errors import FormatError, InputError
from nerftwin.io.images import IMAGE_SUFFIXES, read_image_size


@dataclass
class LLFFData:
    """An LLFF capture.

    Attributes:
        cameras: (N) OpenGL cameras, intrinsics scaled to the chosen image folder.
        image_paths: (N) image files, sorted by name (the order of ``poses_bounds.npy``).
        bounds: (N, 2) near and far scene depth per image, in world units.
        image_folder: the folder the images came from (``images``, ``images_4``, ``images_8``, ...).
    """

    cameras: Cameras
    image_paths: list[Path]
    bounds: np.ndarray
    image_folder: Path


def llff_to_opengl(poses: np.ndarray) -> np.ndarray:
    """(N, 3, 4) LLFF [down, right, back | t] matrices to OpenGL [right, up, back | t]."""
    return np.concatenate([poses[:, :, 1:2], -poses[:, :, 0:1], poses[:, :, 2:4]], axis=2)


def _image_folder(root: Path, n: int, folder: str | None) -> tuple[Path, list[Path]]:
    """The image folder to use: ``folder`` if given, else ``images`` or the least downscaled ``images_K``."""
    if folder is not None:
        candidates = [root / folder]
    else:

        def factor(p: Path) -> int:
            suffix = p.name[len("images_") :]
            return int(suffix) if suffix.isdigit() else 1_000_000

        candidates = sorted((p for p in root.glob("images_*") if p.is_dir()), key=factor)
        if (root / "images").is_dir():
            candidates.insert(0, root / "images")
    for candidate in candidates:
        files = (
            sorted(p for p in candidate.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES) if candidate.is_dir() else []
        )
        if len(files) == n:
            return candidate, files
    names = ", ".join(c.name for c in candidates) or "none"
    raise FormatError(f"{root}: no image folder holds the {n} images poses_bounds.npy describes (looked in: {names})")


def read_llff(root: str | os.PathLike[str], image_folder: str | None = None) -> LLFFData:
    """Read an LLFF capture folder (``poses_bounds.npy`` plus an ``images*`` folder)."""
    root = Path(root)
    path = root / "poses_bounds.npy"
    if not path.is_file():
        raise InputError(f"{root} has no poses_bounds.npy")
    try:
        raw = np.load(path, allow_pickle=False)
    except ValueError as exc:
        raise FormatError(f"{path} is not a numeric .npy array ({exc})") from exc
    if raw.ndim != 2 or raw.shape[1] != 17 or len(raw) == 0:
        raise FormatError(f"{path} must have shape (N, 17), got {raw.shape}")
    if not np.isfinite(raw).all():
        raise FormatError(f"{path} contains NaN or inf")
    mats = raw[:, :15].reshape(-1, 3, 5)
    height, width, focal = mats[:, 0, 4], mats[:, 1, 4], mats[:, 2, 4]
    folder, files = _image_folder(root, len(raw), image_folder)
    img_w, img_h = read_image_size(files[0])
    factor = img_w / width[0]
    if not np.isclose(img_h / height[0], factor, rtol=0.02):
        raise FormatError(
            f"{folder} images are {img_w}×{img_h}, not a uniform downscale of {width[0]:.0f}×{height[0]:.0f}"
        )
    c2w = llff_to_opengl(mats[:, :, :4])
    cameras = Cameras(c2w, focal * factor, focal * factor, img_w / 2.0, img_h / 2.0, img_w, img_h)
    return LLFFData(cameras=cameras, image_paths=files, bounds=raw[:, 15:17].copy(), image_folder=folder)
