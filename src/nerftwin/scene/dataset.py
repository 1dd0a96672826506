"""The in-memory posed data set: cameras, lazily loaded images and masks, splits, scene bounds.

``load_dataset`` reads nerfstudio / instant-ngp ``transforms.json``, Blender
``transforms_{train,val,test}.json`` and LLFF ``poses_bounds.npy`` folders.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.errors import DatasetError, InputError
from nerftwin.io.images import composite, read_image, read_mask
from nerftwin.io.llff import read_llff
from nerftwin.io.transforms import SPLITS, TransformsData, read_blender, read_transforms

BACKGROUNDS = {"white": (1.0, 1.0, 1.0), "black": (0.0, 0.0, 0.0)}
IMAGE_CACHE_BYTES = 512 * 2**20
"""Decoded images a data set keeps (least recently used first out): 20 full-HD frames, all of a small capture."""
HOLDOUT_EVERY = 8
"""Without a split in the file, every 8th image (0, 8, 16, ...) is held out for test and val."""


def background_colour(background: str | Sequence[float]) -> np.ndarray:
    """(3,) float32 RGB for "white", "black" or an explicit (r, g, b) in [0, 1]."""
    if isinstance(background, str):
        if background not in BACKGROUNDS:
            raise InputError(f"background must be one of {', '.join(BACKGROUNDS)} or r,g,b; got {background!r}")
        return np.array(BACKGROUNDS[background], dtype=np.float32)
    colour = np.asarray(background, dtype=np.float32)
    if colour.shape != (3,) or (colour < 0).any() or (colour > 1).any():
        raise InputError(f"background colour must be three values in [0, 1], got {background!r}")
    return colour


def holdout_splits(n: int, every: int = HOLDOUT_EVERY) -> dict[str, np.ndarray]:
    """Every ``every``-th image held out as test (and val); the rest train."""
    index = np.arange(n)
    held = index[index % every == 0] if n > 1 else np.zeros(0, dtype=np.int64)
    train = np.setdiff1d(index, held)
    return {"train": train, "val": held.copy(), "test": held.copy()}


@dataclass
class Dataset:
    """A posed image set.

    Attributes:
        root: the data folder.
        cameras: (N) cameras.
        image_paths: (N) image files.
        mask_paths: (N) mask files or None (mask: non-zero = pixel used).
        splits: "train" / "val" / "test" -> frame indices.
        background: (3,) RGB that RGBA images are composited on.
        scene_box: (2, 3) world box (min, max) when known, else None.
        near_far: (N, 2) per-image depth bounds when known (LLFF), else None.
        metric: True when poses are in metres, False when not, None when unknown.
        format: "nerfstudio", "blender" or "llff".
        metadata: format-specific extra keys.
        frame_extras: (N) per-frame extra keys (e.g. instant-ngp's ``sharpness``).
    """

    root: Path
    cameras: Cameras
    image_paths: list[Path]
    mask_paths: list[Path | None]
    splits: dict[str, np.ndarray]
    background: np.ndarray = field(default_factory=lambda: np.ones(3, dtype=np.float32))
    scene_box: np.ndarray | None = None
    near_far: np.ndarray | None = None
    metric: bool | None = None
    format: str = "nerfstudio"
    metadata: dict[str, Any] = field(default_factory=dict)
    frame_extras: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        n = len(self.cameras)
        if len(self.image_paths) != n or len(self.mask_paths) != n:
            raise DatasetError(
                f"{n} cameras but {len(self.image_paths)} images and {len(self.mask_paths)} mask entries"
            )
        for name, index in self.splits.items():
            if len(index) and (index.min() < 0 or index.max() >= n):
                raise DatasetError(f"split {name!r} refers to frames outside 0..{n - 1}")
        self._image_cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._no_alpha: set[int] = set()  # frames whose file was decoded and has no alpha channel

    def __len__(self) -> int:
        return len(self.cameras)

    @property
    def scene_box_is_loose(self) -> bool:
        """True when ``scene_box`` is a format's default region rather than the scene's own box:
        Blender's [−1.5, 1.5]³ (the format has none) or instant-ngp's ``aabb_scale`` cube."""
        if self.scene_box is None:
            return False
        return self.format == "blender" or ("aabb_scale" in self.metadata and "scene_box" not in self.metadata)

    def split(self, name: str) -> np.ndarray:
        """(K,) frame indices of split ``name``; raises when the split is unknown or empty."""
        if name not in SPLITS:
            raise InputError(f"split must be one of {', '.join(SPLITS)}, got {name!r}")
        index = self.splits.get(name)
        if index is None or len(index) == 0:
            raise DatasetError(f"the {name} split of {self.root} is empty")
        return index

    def _load_image(self, index: int) -> np.ndarray:
        path = self.image_paths[index]
        if not path.is_file():
            raise DatasetError(f"image {index} is missing: {path}")
        decoded = read_image(path)
        if decoded.shape[2] != 4:
            self._no_alpha.add(index)
        image = composite(decoded, self.background)
        expected = (int(self.cameras.height[index]), int(self.cameras.width[index]))
        if image.shape[:2] != expected:
            raise DatasetError(
                f"{path} is {image.shape[1]}×{image.shape[0]}, but its camera says {expected[1]}×{expected[0]}"
            )
        return image

    def image(self, index: int, cache: bool = True) -> np.ndarray:
        """(H, W, 3) float32 RGB of frame ``index`` (RGBA composited on ``background``), cached unless ``cache`` is
        False (a pass over more frames than the cache holds, which would only push out what others reuse)."""
        index = int(index)
        if index in self._image_cache:
            self._image_cache.move_to_end(index)
            return self._image_cache[index]
        image = self._load_image(index)
        if not cache:
            return image
        self._image_cache[index] = image
        while sum(a.nbytes for a in self._image_cache.values()) > IMAGE_CACHE_BYTES and len(self._image_cache) > 1:
            self._image_cache.popitem(last=False)
        return image

    def alpha(self, index: int) -> np.ndarray | None:
        """(H, W) float32 alpha of frame ``index`` when the file has one, else None (without decoding the file
        again when ``image`` found it has none)."""
        index = int(index)
        if index in self._no_alpha:
            return None
        image = read_image(self.image_paths[index])
        if image.shape[2] != 4:
            self._no_alpha.add(index)
            return None
        return image[:, :, 3]

    def mask(self, index: int) -> np.ndarray | None:
        """(H, W) bool mask of frame ``index`` (True = use the pixel), or None when it has none."""
        path = self.mask_paths[index]
        if path is None:
            return None
        if not path.is_file():
            raise DatasetError(f"mask of frame {index} is missing: {path}")
        mask = read_mask(path)
        expected = (int(self.cameras.height[index]), int(self.cameras.width[index]))
        if mask.shape != expected:
            raise DatasetError(
                f"mask {path} is {mask.shape[1]}×{mask.shape[0]}, but its image is {expected[1]}×{expected[0]}"
            )
        return mask

    def missing_images(self) -> list[int]:
        """Indices of frames whose image file does not exist (no image is decoded)."""
        return [i for i, path in enumerate(self.image_paths) if not path.is_file()]

    def check_images(self) -> None:
        """Raise ``DatasetError`` naming the first missing image and how many are missing."""
        missing = self.missing_images()
        if missing:
            raise DatasetError(
                f"{len(missing)} of {len(self)} images are missing, first {self.image_paths[missing[0]]}; "
                "restore them, or leave those frames out (--drop-missing; missing_images='drop')"
            )

    def subset(self, keep: np.ndarray) -> "Dataset":
        """The data set restricted to frames ``keep`` (sorted indices), splits remapped."""
        keep = np.asarray(keep, dtype=np.int64)
        new_index = np.full(len(self), -1, dtype=np.int64)
        new_index[keep] = np.arange(len(keep))
        splits = {name: new_index[index][new_index[index] >= 0] for name, index in self.splits.items()}
        return Dataset(
            root=self.root,
            cameras=self.cameras[keep],
            image_paths=[self.image_paths[i] for i in keep],
            mask_paths=[self.mask_paths[i] for i in keep],
            splits=splits,
            background=self.background,
            scene_box=self.scene_box,
            near_far=None if self.near_far is None else self.near_far[keep],
            metric=self.metric,
            format=self.format,
            metadata=dict(self.metadata),
            frame_extras=[self.frame_extras[i] for i in keep] if self.frame_extras else [],
        )

    def summary(self) -> dict[str, Any]:
        """A JSON-ready description (format, counts, resolution, splits, scene box)."""
        return {
            "root": str(self.root),
            "format": self.format,
            "n_images": len(self),
            "resolution": sorted({(int(w), int(h)) for w, h in zip(self.cameras.width, self.cameras.height)}),
            "camera_model": self.cameras.camera_model,
            "splits": {k: int(len(v)) for k, v in self.splits.items()},
            "n_masks": sum(p is not None for p in self.mask_paths),
            "metric": self.metric,
            "scene_box": None if self.scene_box is None else self.scene_box.tolist(),
        }


def _from_transforms(data: TransformsData, background: np.ndarray) -> Dataset:
    splits = data.splits if data.splits is not None else holdout_splits(len(data.cameras))
    return Dataset(
        root=data.root,
        cameras=data.cameras,
        image_paths=data.image_paths,
        mask_paths=data.mask_paths,
        splits={k: np.asarray(v, dtype=np.int64) for k, v in splits.items()},
        background=background,
        scene_box=data.scene_box,
        metric=data.metric,
        format=data.format,
        metadata=data.metadata,
        frame_extras=data.frame_extras,
    )


def load_dataset(
    path: str | os.PathLike[str], background: str | Sequence[float] = "white", missing_images: str = "error"
) -> Dataset:
    """Load a posed data set from a folder or a transforms file.

    Looks for, in order: ``transforms.json`` (nerfstudio / instant-ngp), Blender
    ``transforms_train.json`` (+ val, test), LLFF ``poses_bounds.npy``.

    Args:
        path: a data folder, or the path of a transforms JSON file.
        background: colour that RGBA images are composited on ("white", "black" or (r, g, b)).
        missing_images: "error" raises when a listed image file does not exist; "drop" leaves
            those frames out (their indices are in ``metadata["dropped_missing"]``).
    """
    if missing_images not in ("error", "drop"):
        raise InputError(f"missing_images must be 'error' or 'drop', got {missing_images!r}")
    dataset = _load(Path(path), background_colour(background))
    missing = dataset.missing_images()
    if not missing:
        return dataset
    if missing_images == "error":
        dataset.check_images()
    if len(missing) == len(dataset):
        raise DatasetError(f"none of the {len(dataset)} images listed in {dataset.root} exist")
    kept = dataset.subset(np.setdiff1d(np.arange(len(dataset)), missing))
    kept.metadata["dropped_missing"] = missing
    kept.metadata["dropped_missing_files"] = [str(dataset.image_paths[i]) for i in missing]
    return kept


def dropped_missing_message(dataset: Dataset, limit: int = 8) -> str | None:
    """ "left out N frames whose image is missing: a.png, b.png, …" for a data set loaded with
    ``missing_images="drop"``; None when none was left out."""
    files = dataset.metadata.get("dropped_missing_files") or []
    if not files:
        return None
    names = ", ".join(Path(f).name for f in files[:limit]) + (", …" if len(files) > limit else "")
    return f"left out {len(files)} frame{'s' if len(files) > 1 else ''} whose image is missing: {names}"


def _load(path: Path, bg: np.ndarray) -> Dataset:
    """Load without checking that images exist."""
    if path.is_file():
        if path.name.startswith("transforms_") and path.suffix == ".json":
            return _from_transforms(read_blender(path.parent), bg)
        if path.suffix == ".json":
            return _from_transforms(read_transforms(path), bg)
        if path.name == "poses_bounds.npy":
            path = path.parent
        else:
            raise InputError(f"{path} is not a transforms JSON file or a data folder")
    if not path.exists():
        raise InputError(f"data set not found: {path}")
    if (path / "transforms.json").is_file():
        return _from_transforms(read_transforms(path / "transforms.json"), bg)
    if any((path / f"transforms_{s}.json").is_file() for s in SPLITS):
        return _from_transforms(read_blender(path), bg)
    if (path / "poses_bounds.npy").is_file():
        llff = read_llff(path)
        n = len(llff.cameras)
        return Dataset(
            root=path,
            cameras=llff.cameras,
            image_paths=llff.image_paths,
            mask_paths=[None] * n,
            splits=holdout_splits(n),
            background=bg,
            near_far=llff.bounds,
            format="llff",
            metadata={"image_folder": llff.image_folder.name},
        )
    raise InputError(
        f"{path} holds no transforms.json, transforms_train.json or poses_bounds.npy; run `nerftwin poses` first"
    )
