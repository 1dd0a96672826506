"""Resolving file paths written inside data files, refusing those that escape their folder."""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath, PureWindowsPath

from nerftwin.errors import UnsafePathError


def resolve_inside(root: str | os.PathLike[str], relative: str, what: str = "path") -> Path:
    """Join ``relative`` onto ``root`` and refuse results outside ``root``.

    Absolute paths (POSIX or Windows drive paths) and paths whose ``..`` parts climb out of
    ``root`` are refused. The check is lexical, so a data folder may itself be a symlink.

    Raises:
        UnsafePathError: the path is absolute or escapes ``root``.
    """
    text = str(relative).replace("\\", "/")
    if not text or text.startswith("/") or PureWindowsPath(str(relative)).drive or PurePosixPath(text).is_absolute():
        raise UnsafePathError(f"{what} {relative!r} is absolute; paths in a data file must be relative to {root}")
    root_abs = os.path.normpath(os.path.abspath(root))
    joined = os.path.normpath(os.path.join(root_abs, text))
    if joined != root_abs and not joined.startswith(root_abs + os.sep):
        raise UnsafePathError(f"{what} {relative!r} escapes the data folder {root}; refusing to read outside it")
    return Path(joined)


def relative_to_root(root: str | os.PathLike[str], path: str | os.PathLike[str]) -> str:
    """``path`` relative to ``root`` with forward slashes, as written into data files."""
    return Path(os.path.relpath(os.path.abspath(path), os.path.abspath(root))).as_posix()
