"""Images as base64 data URIs for the self-contained report (Pillow), shrunk to what a page needs."""

from __future__ import annotations

import base64
import io
import os
from pathlib import Path
from typing import Any

import numpy as np

from nerftwin.errors import FormatError, InputError


def bytes_uri(data: bytes, mime: str) -> str:
    """``data:<mime>;base64,...`` of raw bytes."""
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def _encode(image: Any, fmt: str, max_side: int | None) -> str:
    """Encode a PIL image (shrunk so its longest side is at most ``max_side``) as a data URI."""
    if max_side and max(image.size) > max_side:
        image = image.copy()
        image.thumbnail((max_side, max_side))
    buffer = io.BytesIO()
    if fmt == "jpeg":
        image.convert("RGB").save(buffer, format="JPEG", quality=85)
    else:
        image.save(buffer, format="PNG", optimize=True)
    return bytes_uri(buffer.getvalue(), f"image/{fmt}")


def image_file_uri(path: str | os.PathLike[str], max_side: int | None = None, fmt: str = "png") -> str:
    """Data URI of an image file, shrunk to ``max_side`` px (longest side) and re-encoded as PNG or JPEG.

    Raises:
        InputError: the file does not exist.
        FormatError: Pillow cannot read it.
    """
    from PIL import Image

    path = Path(path)
    if not path.is_file():
        raise InputError(f"image not found: {path}")
    try:
        with Image.open(path) as im:
            im.load()
            if im.mode not in ("RGB", "RGBA", "L"):
                im = im.convert("RGBA" if "A" in im.getbands() else "RGB")
            return _encode(im, fmt, max_side)
    except (OSError, ValueError) as exc:
        raise FormatError(f"{path} is not a readable image ({exc})") from exc


def array_uri(image: np.ndarray, max_side: int | None = None, fmt: str = "png") -> str:
    """Data URI of an (H, W, 3) or (H, W) uint8 image (float input is taken to be in [0, 1])."""
    from PIL import Image

    image = np.asarray(image)
    if image.dtype != np.uint8:
        image = np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8)
    return _encode(Image.fromarray(image), fmt, max_side)


def figure_uri(fig: Any, dpi: int = 100) -> str:
    """Data URI (PNG) of a matplotlib ``Figure``."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    return bytes_uri(buffer.getvalue(), "image/png")
