"""Reading JSON documents that hold a list of frames (transforms files, frames.json)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from nerftwin.errors import FormatError


def read_frames_document(path: Path, hint: str = "") -> dict[str, Any]:
    """A JSON object with a ``frames`` list.

    Raises:
        FormatError: not valid JSON, not an object, or no ``frames`` list (``hint`` is appended).
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path} is not valid JSON ({exc})") from exc
    if not isinstance(data, dict) or not isinstance(data.get("frames"), list):
        raise FormatError(f"{path} has no 'frames' list{hint}")
    return data
