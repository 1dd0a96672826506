"""The masks stage: HSV masks for every image of a data folder, recorded where the trainer finds them.

Images are those of ``DATA/transforms.json`` (in its frame order) when it exists, else every image
in ``DATA/images/``. For each image ``masks/<stem>.png`` (255 = target, 0 = background) is
written and, unless ``background`` is ``keep``, a background-filled copy ``masked/<stem>.png``.
``mask_path`` is then written into ``transforms.json`` (all its other keys kept), and
``masks.json`` records the thresholds used and every image's mask, so the masks survive until
poses are estimated (when there is no ``transforms.json`` yet).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from nerftwin.capture.hsv_masks import (
    MasksConfig,
    auto_hsv_range,
    fill_background,
    image_mask,
    rgb_to_hsv,
    sample_pixels,
)
from nerftwin.errors import FormatError, InputError
from nerftwin.io.atomic import write_json_atomic
from nerftwin.io.images import IMAGE_SUFFIXES, read_image, to_uint8, write_image
from nerftwin.io.paths import relative_to_root, resolve_inside


@dataclass
class MasksResult:
    """What the masks stage wrote."""

    root: Path
    lower: tuple[int, int, int]
    upper: tuple[int, int, int]
    auto: bool
    n_images: int
    kept_fraction: float
    index: Path
    transforms: Path | None
    hue_histogram: np.ndarray | None = None
    plot: Path | None = None


def data_images(data: Path) -> tuple[list[Path], dict[str, Any] | None]:
    """The images to mask and the transforms.json dict (None when the folder has none).

    Raises:
        InputError: the folder is missing or has neither transforms.json nor images/.
    """
    if not data.is_dir():
        raise InputError(f"data folder not found: {data}")
    transforms_path = data / "transforms.json"
    if transforms_path.is_file():
        try:
            transforms = json.loads(transforms_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise FormatError(f"{transforms_path} is not valid JSON ({exc})") from exc
        if (
            not isinstance(transforms, dict)
            or not isinstance(transforms.get("frames"), list)
            or not transforms["frames"]
        ):
            raise FormatError(f"{transforms_path} has no frames list")
        paths = []
        for i, frame in enumerate(transforms["frames"]):
            if not isinstance(frame, dict) or "file_path" not in frame:
                raise FormatError(f"{transforms_path}: frame {i} has no file_path")
            path = resolve_inside(data, str(frame["file_path"]), what=f"frame {i} file_path")
            if path.suffix.lower() not in IMAGE_SUFFIXES and not path.exists():
                path = path.with_name(path.name + ".png")
            paths.append(path)
        return paths, transforms
    images = data / "images"
    if not images.is_dir():
        raise InputError(
            f"{data} has no transforms.json and no images/ folder; run `nerftwin frames VIDEO -o {data}` first"
        )
    from nerftwin.capture.photos import natural_key

    paths = sorted(
        (
            p
            for p in images.iterdir()
            if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in IMAGE_SUFFIXES
        ),
        key=lambda p: natural_key(p.name),
    )
    if not paths:
        raise InputError(f"{images} holds no images")
    return paths, None


def _load_rgb(path: Path) -> np.ndarray:
    if not path.is_file():
        raise InputError(f"image not found: {path}")
    return to_uint8(read_image(path)[:, :, :3])


def write_masks(
    data: str | os.PathLike[str],
    config: MasksConfig | None = None,
    on_progress: Callable[[int, int], None] | None = None,
) -> MasksResult:
    """Mask every image of a data folder by HSV colour; see the module docstring for the outputs.

    Raises:
        InputError: bad options, a missing folder or image, duplicate image names, or auto
            thresholds that cannot be found.
    """
    config = config or MasksConfig()
    config.validate()
    data = Path(data)
    paths, transforms = data_images(data)
    stems = [p.stem for p in paths]
    if len(set(stems)) != len(stems):
        duplicate = next(s for s in stems if stems.count(s) > 1)
        raise InputError(f"two images are named {duplicate!r} (in different folders); masks/<name>.png would collide")

    auto = config.hsv_lower is None
    histogram = None
    if auto:
        # the histogram needs every image; each is read once here and once below
        per_image = max(1, config.auto_max_pixels // len(paths))
        samples = [sample_pixels([rgb_to_hsv(_load_rgb(p))], per_image) for p in paths]
        lower, upper, details = auto_hsv_range(np.concatenate(samples), config)
        histogram = details["hue_histogram"]
    else:
        lower, upper = config.hsv_lower, config.hsv_upper  # type: ignore[assignment]

    entries = []
    kept = 0.0
    example = None
    for i, path in enumerate(paths):
        rgb = _load_rgb(path)
        mask = image_mask(rgb, lower, upper, invert=config.invert, dilate=config.dilate)
        if example is None:
            example = (rgb, mask)
        mask_file = data / "masks" / f"{path.stem}.png"
        write_image(mask_file, mask.astype(np.uint8) * 255)
        masked_rel = None
        if config.background != "keep":
            masked_file = data / "masked" / f"{path.stem}.png"
            write_image(masked_file, fill_background(rgb, mask, config.background))
            masked_rel = relative_to_root(data, masked_file)
        fraction = float(mask.mean())
        kept += fraction
        entries.append(
            {
                "file": relative_to_root(data, path),
                "mask_path": relative_to_root(data, mask_file),
                "masked_path": masked_rel,
                "kept_fraction": round(fraction, 6),
            }
        )
        if on_progress is not None:
            on_progress(i + 1, len(paths))

    transforms_path = None
    if transforms is not None:
        for frame, entry in zip(transforms["frames"], entries):
            frame["mask_path"] = entry["mask_path"]
        transforms_path = write_json_atomic(data / "transforms.json", transforms)
    settings = asdict(config)
    settings.update({"hsv_lower": list(lower), "hsv_upper": list(upper)})
    index = write_json_atomic(
        data / "masks.json",
        {
            "hsv": {
                "lower": list(lower),
                "upper": list(upper),
                "auto": auto,
                "scale": "opencv (H 0-179, S 0-255, V 0-255)",
            },
            "invert": config.invert,
            "dilate": config.dilate,
            "background": config.background,
            "config": settings,
            "frames": entries,
        },
    )
    plot = None
    if config.plot and example is not None:
        from nerftwin.capture.plots import plot_hsv

        rgb, mask = example
        filled = fill_background(rgb, mask, "black" if config.background == "keep" else config.background)
        plot = plot_hsv(histogram, lower, upper, rgb, mask, filled, data / "masks_hsv.png")
    return MasksResult(
        root=data,
        lower=tuple(lower),
        upper=tuple(upper),
        auto=auto,
        n_images=len(paths),
        kept_fraction=kept / len(paths),
        index=index,
        transforms=transforms_path,
        hue_histogram=histogram,
        plot=plot,
    )
