"""LERF's multi-scale crop pyramid: embeddings of overlapping crops at several sizes, per image.

For each of ``n_scales`` crop sizes, evenly spaced from ``min_fraction`` to ``max_fraction`` of
the image's shorter side (LERF: 5 % to 50 %, 7 scales), square crops are taken on a regular grid
of centres ``stride = size · (1 − overlap)`` apart (50 % overlap), shifted inside the image at the
borders so every crop has the same size, and embedded by the encoder. A pixel's target at a crop
fraction f is interpolated bilinearly between the crop centres around it and linearly between
the two scales that bracket f, then scaled to unit length.

Embeddings are computed once and cached beside the data set in
``DATA/language/pyramid_<key>.npz``; the key hashes the encoder's identity, the pyramid settings
and the bytes of every image used, so a changed image, encoder or setting recomputes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from nerftwin.errors import InputError
from nerftwin.io.atomic import atomic_path
from nerftwin.semantic.encoders import ImageTextEncoder, unit_rows

CACHE_FOLDER = "language"
CACHE_VERSION = 1
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class PyramidConfig:
    """Crop pyramid settings (LERF's defaults)."""

    min_fraction: float = 0.05
    """Smallest crop side as a fraction of the image's shorter side."""
    max_fraction: float = 0.5
    """Largest crop side as a fraction of the image's shorter side."""
    n_scales: int = 7
    """Number of crop sizes, evenly spaced from the smallest to the largest."""
    overlap: float = 0.5
    """Overlap of neighbouring crops (stride = size · (1 − overlap))."""
    downscale: int = 1
    """Images are shrunk by this factor first (the training resolution)."""
    min_pixels: int = 2
    """Crops are never smaller than this many pixels."""

    def __post_init__(self) -> None:
        if not 0 < self.min_fraction <= self.max_fraction <= 1:
            raise InputError(
                f"need 0 < min_fraction ≤ max_fraction ≤ 1, got {self.min_fraction} and {self.max_fraction}"
            )
        if self.n_scales < 1 or (self.n_scales == 1 and self.min_fraction != self.max_fraction):
            raise InputError("n_scales must be ≥ 1 (1 only when min_fraction = max_fraction)")
        if not 0 <= self.overlap < 1:
            raise InputError(f"overlap must be in [0, 1), got {self.overlap}")
        if self.downscale < 1 or self.min_pixels < 1:
            raise InputError("downscale and min_pixels must be ≥ 1")

    @property
    def fractions(self) -> np.ndarray:
        """(S,) crop fractions, smallest first."""
        return np.linspace(self.min_fraction, self.max_fraction, self.n_scales)


def crop_layout(
    height: int, width: int, fraction: float, config: PyramidConfig
) -> tuple[int, float, np.ndarray, np.ndarray]:
    """Crop size, stride and the top-left corners of the crops of one scale.

    Returns:
        size (pixels), stride (pixels between centres), y0 (ny,) and x0 (nx,) integer corners of
        the crops whose centres are at j · stride (j = 0 … n − 1, the last centre at most at the
        border), shifted inside the image.
    """
    size = int(min(max(config.min_pixels, round(fraction * min(height, width))), height, width))
    stride = max(1.0, size * (1.0 - config.overlap))
    corners = []
    for extent in (height, width):
        centres = np.arange(int(np.floor(extent / stride)) + 1) * stride
        corners.append(np.clip(np.round(centres - size / 2.0).astype(np.int64), 0, extent - size))
    return size, stride, corners[0], corners[1]


def embed_image(image: np.ndarray, encoder: ImageTextEncoder, config: PyramidConfig) -> list[np.ndarray]:
    """Embeddings of every crop of one image, per scale: a list of S arrays (ny, nx, D) float32."""
    from numpy.lib.stride_tricks import sliding_window_view

    image = np.ascontiguousarray(image[..., :3], dtype=np.float32)
    h, w = image.shape[:2]
    levels = []
    for fraction in config.fractions:
        size, _, y0, x0 = crop_layout(h, w, float(fraction), config)
        windows = sliding_window_view(image, (size, size), axis=(0, 1))  # (h-size+1, w-size+1, 3, size, size)
        crops = windows[y0][:, x0].transpose(0, 1, 3, 4, 2).reshape(len(y0) * len(x0), size, size, 3)
        emb = np.asarray(encoder.encode_images(crops), dtype=np.float32)
        levels.append(emb.reshape(len(y0), len(x0), -1))
    return levels


@dataclass
class CropPyramid:
    """Crop embeddings of a set of images, and per-pixel targets interpolated from them.

    Attributes:
        image_ids: (I,) data-set frame index of each stored image.
        sizes: (I, 2) height, width of each image (after ``config.downscale``).
        levels: per scale, (I, NY, NX, D) float16 embeddings, padded to the largest grid.
        config: the settings used.
        encoder: the encoder's identity.
    """

    image_ids: np.ndarray
    sizes: np.ndarray
    levels: list[np.ndarray]
    config: PyramidConfig
    encoder: str

    @property
    def dim(self) -> int:
        """Embedding width D."""
        return int(self.levels[0].shape[-1])

    def rows(self, image_ids: np.ndarray) -> np.ndarray:
        """Row of each data-set frame index (raises for frames not in the pyramid)."""
        lookup = {int(i): r for r, i in enumerate(self.image_ids)}
        try:
            return np.array([lookup[int(i)] for i in np.asarray(image_ids).ravel()], dtype=np.int64)
        except KeyError as exc:
            raise InputError(f"frame {exc.args[0]} is not in the crop pyramid") from exc

    def level_targets(self, level: int, rows: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of scale ``level`` at pixel coordinates (u, v) (N,) of images ``rows`` → (N, D)."""
        fraction = float(self.config.fractions[level])
        table = self.levels[level]
        out = np.zeros((len(rows), table.shape[-1]), dtype=np.float32)
        for h, w in {tuple(s) for s in self.sizes[np.unique(rows)].tolist()}:
            sel = np.nonzero((self.sizes[rows, 0] == h) & (self.sizes[rows, 1] == w))[0]
            _, stride, y0, x0 = crop_layout(int(h), int(w), fraction, self.config)
            gy = np.clip(np.asarray(v, np.float64)[sel] / stride, 0, len(y0) - 1)
            gx = np.clip(np.asarray(u, np.float64)[sel] / stride, 0, len(x0) - 1)
            iy = np.minimum(np.floor(gy).astype(np.int64), max(len(y0) - 2, 0))
            ix = np.minimum(np.floor(gx).astype(np.int64), max(len(x0) - 2, 0))
            fy, fx = (gy - iy)[:, None], (gx - ix)[:, None]
            iy1, ix1 = np.minimum(iy + 1, len(y0) - 1), np.minimum(ix + 1, len(x0) - 1)
            r = rows[sel]
            value = (
                (1 - fy) * (1 - fx) * table[r, iy, ix]
                + (1 - fy) * fx * table[r, iy, ix1]
                + fy * (1 - fx) * table[r, iy1, ix]
                + fy * fx * table[r, iy1, ix1]
            )
            out[sel] = value
        return out

    def targets(self, image_ids: np.ndarray, u: np.ndarray, v: np.ndarray, fraction: np.ndarray) -> np.ndarray:
        """Unit targets (N, D) at pixels (u, v) (N,) of frames ``image_ids`` (N,) for crop fractions (N,).

        Fractions outside [min_fraction, max_fraction] are clamped; between two scales the targets
        are mixed linearly.
        """
        rows = self.rows(image_ids)
        fractions = self.config.fractions
        f = np.clip(np.asarray(fraction, np.float64).ravel(), fractions[0], fractions[-1])
        if len(fractions) == 1:
            return unit_rows(self.level_targets(0, rows, u, v))
        pos = (f - fractions[0]) / (fractions[-1] - fractions[0]) * (len(fractions) - 1)
        lo = np.minimum(np.floor(pos).astype(np.int64), len(fractions) - 2)
        t = (pos - lo)[:, None].astype(np.float32)
        out = np.zeros((len(rows), self.dim), dtype=np.float32)
        for level in np.unique(lo):
            sel = np.nonzero(lo == level)[0]
            a = self.level_targets(int(level), rows[sel], np.asarray(u)[sel], np.asarray(v)[sel])
            b = self.level_targets(int(level) + 1, rows[sel], np.asarray(u)[sel], np.asarray(v)[sel])
            out[sel] = (1 - t[sel]) * a + t[sel] * b
        return unit_rows(out)


def build_pyramid(
    images: Sequence[np.ndarray] | Callable[[int], np.ndarray],
    image_ids: Sequence[int],
    encoder: ImageTextEncoder,
    config: PyramidConfig = PyramidConfig(),
    on_image: Progress | None = None,
) -> CropPyramid:
    """Embed the crops of every image.

    Args:
        images: (H, W, 3) float images in [0, 1] (already at the wanted resolution), or a function
            frame index → image (so only one is in memory at a time).
        image_ids: the frame index of each image.
        on_image: progress, called with (done, total) after each image.
    """
    ids = [int(i) for i in image_ids]
    if not ids:
        raise InputError("no images to build a crop pyramid from")
    if callable(images):
        get = images
    else:
        listed, position = list(images), {i: n for n, i in enumerate(ids)}
        if len(listed) != len(ids):
            raise InputError(f"{len(listed)} images but {len(ids)} frame indices")
        get = lambda k: listed[position[k]]  # noqa: E731
    per_image, sizes = [], []
    for done, i in enumerate(ids):
        image = np.asarray(get(i))
        per_image.append(embed_image(image, encoder, config))
        sizes.append(image.shape[:2])
        if on_image is not None:
            on_image(done + 1, len(ids))
    levels = []
    for k in range(config.n_scales):
        ny = max(p[k].shape[0] for p in per_image)
        nx = max(p[k].shape[1] for p in per_image)
        table = np.zeros((len(ids), ny, nx, per_image[0][k].shape[-1]), dtype=np.float16)
        for r, p in enumerate(per_image):
            table[r, : p[k].shape[0], : p[k].shape[1]] = p[k]
        levels.append(table)
    return CropPyramid(
        np.asarray(ids, dtype=np.int64), np.asarray(sizes, dtype=np.int64), levels, config, encoder.identity()
    )


def cache_key(encoder: ImageTextEncoder, config: PyramidConfig, image_files: Sequence[str | os.PathLike[str]]) -> str:
    """SHA-256 of the encoder identity, the settings and the bytes of the images, in order."""
    from nerftwin.io.digest import file_sha256

    digest = hashlib.sha256()
    digest.update(
        json.dumps(
            {"version": CACHE_VERSION, "encoder": encoder.identity(), "config": dataclasses.asdict(config)},
            sort_keys=True,
        ).encode()
    )
    for path in image_files:
        digest.update(file_sha256(path).encode())
    return digest.hexdigest()


def save_pyramid(path: str | os.PathLike[str], pyramid: CropPyramid, key: str) -> Path:
    """Write the pyramid as one .npz atomically."""
    arrays = {f"level_{k}": table for k, table in enumerate(pyramid.levels)}
    meta = json.dumps({"key": key, "encoder": pyramid.encoder, "config": dataclasses.asdict(pyramid.config)})
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, image_ids=pyramid.image_ids, sizes=pyramid.sizes, meta=np.array(meta), **arrays)
    return Path(path)


def load_pyramid(path: str | os.PathLike[str], key: str | None = None) -> CropPyramid | None:
    """A cached pyramid, or None when the file is missing, unreadable or was made for another key."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if key is not None and meta.get("key") != key:
                return None
            config = PyramidConfig(**meta["config"])
            levels = [data[f"level_{k}"] for k in range(config.n_scales)]
            return CropPyramid(data["image_ids"], data["sizes"], levels, config, meta["encoder"])
    except (OSError, KeyError, ValueError, TypeError):
        return None


def dataset_pyramid(
    dataset,
    indices: Sequence[int],
    encoder: ImageTextEncoder,
    config: PyramidConfig = PyramidConfig(),  # noqa: ANN001
    cache: bool = True,
    on_image: Progress | None = None,
    on_status: Callable[[str], None] | None = None,
) -> CropPyramid:
    """The crop pyramid of frames ``indices`` of a ``scene.dataset.Dataset``, from the cache when it matches.

    The cache lives in ``DATA/language/``; when that folder cannot be written the pyramid is
    computed and used without caching (``on_status`` says so).
    """
    from nerftwin.io.images import resize_image

    status = on_status or (lambda message: None)
    ids = [int(i) for i in indices]
    files = [dataset.image_paths[i] for i in ids]
    key = cache_key(encoder, config, files)
    path = Path(dataset.root) / CACHE_FOLDER / f"pyramid_{key[:24]}.npz"
    if cache:
        found = load_pyramid(path, key)
        if found is not None and [int(i) for i in found.image_ids] == ids:
            status(f"crop pyramid from the cache {path}")
            return found
    pyramid = build_pyramid(lambda i: resize_image(dataset.image(i), config.downscale), ids, encoder, config, on_image)
    if cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            save_pyramid(path, pyramid, key)
            status(f"crop pyramid cached in {path}")
        except OSError as exc:
            status(f"crop pyramid not cached ({exc}); it will be recomputed next time")
    return pyramid
