"""A folder of photos as a capture: listing in natural order, EXIF orientation, sharpest photo per window.

Photos are taken in file-name order (``img2`` before ``img10``), which for burst shots and
extracted frames is the filming order; when there are more than ``num_frames`` of them they are
split into ``num_frames`` equal runs and each run contributes its sharpest photo, as for a video.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from nerftwin.errors import DatasetError, FormatError, InputError
from nerftwin.io.images import IMAGE_SUFFIXES, read_image, to_uint8

_EXIF_ORIENTATION = 0x0112


def natural_key(name: str) -> list:
    """Sort key that orders digit runs by value (``img2`` < ``img10``)."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def list_photos(folder: str | os.PathLike[str]) -> list[Path]:
    """Image files directly inside ``folder`` (not hidden), in natural name order.

    Raises:
        InputError: the folder is missing or holds no image files.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"photo folder not found: {folder}")
    photos = [
        p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in IMAGE_SUFFIXES
    ]
    if not photos:
        raise InputError(f"{folder} holds no images ({', '.join(IMAGE_SUFFIXES)}); pass a video or a folder of photos")
    return sorted(photos, key=lambda p: natural_key(p.name))


def exif_orientation(path: str | os.PathLike[str]) -> int:
    """The EXIF orientation tag (1–8) of an image file; 1 when it has none."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            value = im.getexif().get(_EXIF_ORIENTATION, 1)
    except Exception:
        return 1
    return int(value) if value in range(1, 9) else 1


def apply_orientation(image: np.ndarray, orientation: int) -> np.ndarray:
    """Turn a stored image upright as its EXIF orientation tag says.

    Args:
        image: (H, W, ...) array as stored in the file.
        orientation: EXIF orientation 1–8 (1 = upright, 6 = turn 90° clockwise, 8 = 90°
            counter-clockwise, 3 = 180°, 2/4/5/7 the mirrored variants).
    """
    ops = {
        1: lambda a: a,
        2: lambda a: a[:, ::-1],
        3: lambda a: a[::-1, ::-1],
        4: lambda a: a[::-1],
        5: lambda a: a.swapaxes(0, 1),
        6: lambda a: np.rot90(a, k=-1),
        7: lambda a: a[::-1, ::-1].swapaxes(0, 1),
        8: lambda a: np.rot90(a, k=1),
    }
    if orientation not in ops:
        raise InputError(f"EXIF orientation must be 1–8, got {orientation}")
    return np.ascontiguousarray(ops[orientation](image))


def read_photo(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a photo upright (EXIF orientation applied) as uint8.

    Returns:
        (H, W, 3) RGB or (H, W, 4) RGBA uint8 (16-bit and float files are rounded to 8 bits).
    """
    image = read_image(path)
    return to_uint8(apply_orientation(image, exif_orientation(path)))


@dataclass
class PhotoCandidate:
    """The sharpest photo of one run of photos.

    Attributes:
        window: index of the run (0-based).
        index: index of the photo in natural name order.
        path: the photo file.
        n_compared: how many photos of the run were compared.
        image: (H, W, 3|4) uint8, upright.
    """

    window: int
    index: int
    path: Path
    n_compared: int
    image: np.ndarray


def photo_windows(n_photos: int, num_frames: int) -> np.ndarray:
    """(n_photos,) window index of each photo: ``num_frames`` equal runs (0 = each photo its own)."""
    if num_frames < 0:
        raise InputError(f"num_frames must be 0 (every frame) or positive, got {num_frames}")
    if num_frames == 0 or num_frames >= n_photos:
        return np.arange(n_photos)
    return (np.arange(n_photos) * num_frames) // n_photos


def select_sharpest_photos(
    paths: list[Path],
    num_frames: int,
    on_progress: Callable[[int, int | None], None] | None = None,
    unreadable: list[Path] | None = None,
) -> Iterator[PhotoCandidate]:
    """Yield, per run of consecutive photos, the sharpest one (variance of the Laplacian).

    Args:
        paths: the photos, in order.
        num_frames: runs to split them into (0: every photo its own).
        on_progress: called with (photos read, total).
        unreadable: where given, photos that cannot be read are appended to it and skipped, as COLMAP
            and nerfstudio do; None raises on the first.

    Raises:
        FormatError: a photo cannot be read and ``unreadable`` is None (named in the message).
    """
    from nerftwin.capture.quality import sharpness

    windows = photo_windows(len(paths), num_frames)
    best: PhotoCandidate | None = None
    best_score = -1.0
    first: tuple[Path, tuple[int, ...]] | None = None
    for i, path in enumerate(paths):
        try:
            image = read_photo(path)
        except FormatError as exc:
            if unreadable is None:
                raise FormatError(f"{exc}; remove it from the folder or replace it") from exc
            unreadable.append(path)
            if on_progress is not None:
                on_progress(i + 1, len(paths))
            continue
        if first is None:
            first = (path, image.shape[:2])
        elif image.shape[:2] != first[1]:  # one shared camera: structure from motion and training need one size
            raise DatasetError(
                f"{path} is {image.shape[1]}×{image.shape[0]} but {first[0].name} is {first[1][1]}×{first[1][0]}; "
                "photos of one capture must all be the same size: resize or remove the odd ones"
            )
        if best is not None and windows[i] != best.window:
            yield best
            best = None
        score = sharpness(image[:, :, :3])
        if best is None:
            best, best_score = PhotoCandidate(int(windows[i]), i, path, 1, image), score
        else:
            best.n_compared += 1
            if score > best_score:
                best.index, best.path, best.image, best_score = i, path, image, score
        if on_progress is not None:
            on_progress(i + 1, len(paths))
    if best is not None:
        yield best
