"""Read-only access to a run folder (DESIGN.md, "The run folder") for the report and the viewer."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nerftwin.errors import InputError
from nerftwin.io.paths import resolve_inside

JSON_FILES = (
    "frames.json",
    "transforms.json",
    "masks.json",
    "run/config.json",
    "run/eval.json",
    "objects/summary.json",
    "removal.json",
    "demo.json",
    "manifest.json",
)
"""The run folder's JSON outputs, in pipeline order (their numbers are the report's figures of merit)."""


@dataclass
class RunFolder:
    """A run folder: paths inside it, and its JSON files parsed once.

    Attributes:
        root: the folder.
        problems: one line per file that exists but could not be read (shown in the report).
    """

    root: Path
    problems: list[str] = field(default_factory=list)
    _json: dict[str, Any] = field(default_factory=dict, repr=False)

    @classmethod
    def open(cls, root: str | os.PathLike[str]) -> "RunFolder":
        """The run folder at ``root``.

        Raises:
            InputError: ``root`` is not a folder.
        """
        root = Path(root)
        if not root.is_dir():
            raise InputError(
                f"run folder not found: {root} "
                "(give the -o folder of `nerftwin run`, or a folder with the stages' outputs)"
            )
        return cls(root=root)

    def path(self, relative: str) -> Path:
        """``root / relative``, refusing paths that leave the folder (``relative`` may come from a file)."""
        return resolve_inside(self.root, relative, what="path")

    def exists(self, relative: str) -> bool:
        """Whether ``relative`` is a file in the folder."""
        return self.path(relative).is_file()

    def json(self, relative: str) -> Any | None:
        """The parsed JSON file ``relative``, or None when it is absent or unreadable (noted in ``problems``)."""
        if relative in self._json:
            return self._json[relative]
        path = self.path(relative)
        value = None
        if path.is_file():
            try:
                value = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                self.problems.append(f"{relative}: not valid JSON ({exc})")
        self._json[relative] = value
        return value

    def json_lines(self, relative: str) -> list[dict[str, Any]]:
        """The objects of a JSON-lines file (unparsable lines skipped), or [] when it is absent."""
        path = self.path(relative)
        if not path.is_file():
            return []
        rows = []
        for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(row, dict):
                rows.append(row)
        return rows

    def glob(self, pattern: str) -> list[Path]:
        """Files matching ``pattern`` (relative to the root), in name order."""
        return sorted(p for p in self.root.glob(pattern) if p.is_file())
