"""The run manifest (``OUT/manifest.json``): per stage, a hash of its inputs and options, for resume.

A stage is complete when the manifest records it as done under the same key (hash of the content of
its input files and of its options) and every output it listed still exists. Re-running
``nerftwin run`` therefore skips finished stages, reruns a stage whose inputs or options changed, and
everything downstream of it (their inputs change in turn).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any, Iterable

from nerftwin.errors import InputError
from nerftwin.io.atomic import write_json_atomic
from nerftwin.io.digest import file_sha256

MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "nerftwin-manifest"
MANIFEST_VERSION = 1


def _walk(path: Path) -> Iterable[Path]:
    if path.is_dir():
        for child in sorted(path.iterdir()):
            if not child.name.startswith("."):
                yield from _walk(child)
    elif path.is_file():
        yield path


def inputs_digest(paths: Iterable[Path], root: Path) -> str:
    """One sha256 over the content and relative names of ``paths`` (files or folders, recursively).

    A missing path counts as its name with no content, so an input appearing or vanishing changes it.
    """
    digest = hashlib.sha256()
    for path in paths:
        path = Path(path)
        name = os.path.relpath(path, root) if path.is_absolute() else str(path)
        digest.update(f"<{name}>".encode())
        if not path.exists():
            digest.update(b"<missing>")
            continue
        for file in _walk(path):
            digest.update(f"{os.path.relpath(file, path)}:{file_sha256(file)};".encode())
    return digest.hexdigest()


def stage_key(inputs: str, options: dict[str, Any]) -> str:
    """The key of a stage run: its inputs' digest and its options (JSON, sorted)."""
    text = json.dumps({"inputs": inputs, "options": options}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


class Manifest:
    """The stages of one run folder, read from and written to ``OUT/manifest.json`` atomically."""

    def __init__(self, out: Path, data: dict[str, Any] | None = None) -> None:
        self.path = Path(out) / MANIFEST_NAME
        self.data = data or {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "stages": {}}

    @classmethod
    def load(cls, out: str | os.PathLike[str]) -> "Manifest":
        """The run folder's manifest, or an empty one when there is none yet.

        Raises:
            InputError: the file exists but is not a nerftwin manifest (say how to start afresh).
        """
        path = Path(out) / MANIFEST_NAME
        if not path.is_file():
            return cls(Path(out))
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{path} is not readable JSON ({exc}); delete it to rerun every stage") from None
        if (
            not isinstance(data, dict)
            or data.get("format") != MANIFEST_FORMAT
            or not isinstance(data.get("stages"), dict)
        ):
            raise InputError(f"{path} is not a nerftwin run manifest; delete it to rerun every stage")
        return cls(Path(out), data)

    @property
    def stages(self) -> dict[str, dict[str, Any]]:
        return self.data["stages"]

    def is_done(self, name: str, key: str, out: Path) -> bool:
        """True when stage ``name`` finished under ``key`` and its outputs are all there."""
        entry = self.stages.get(name)
        if not entry or entry.get("status") != "done" or entry.get("key") != key:
            return False
        return all((out / rel).exists() for rel in entry.get("outputs", []))

    def started_key(self, name: str) -> str | None:
        """The key under which stage ``name`` last started (done or not), or None."""
        entry = self.stages.get(name)
        return None if not entry else entry.get("key")

    def resume_key(self, name: str) -> str | None:
        """The key, budget left out, under which stage ``name`` last started (done or not), or None."""
        entry = self.stages.get(name)
        return None if not entry else entry.get("resume_key", entry.get("key"))

    def mark_started(self, name: str, key: str, resume_key: str | None = None) -> None:
        """Record that stage ``name`` starts under ``key`` (kept if it is interrupted); ``resume_key``
        is the key without the stage's budget (work under the same one can be continued)."""
        self.stages[name] = {"status": "running", "key": key, "resume_key": resume_key or key, "started": time.time()}
        self.save()

    def mark_done(self, name: str, key: str, outputs: list[str], seconds: float, summary: dict[str, Any]) -> None:
        """Record that stage ``name`` finished under ``key``, with its outputs (relative paths)."""
        self.stages[name] = {
            "status": "done",
            "key": key,
            "resume_key": self.resume_key(name) or key,
            "outputs": outputs,
            "seconds": round(seconds, 3),
            "summary": summary,
            "finished": time.time(),
        }
        self.save()

    def mark_failed(self, name: str, key: str, error: str) -> None:
        """Record that stage ``name`` failed (the error's one-line message)."""
        self.stages[name] = {
            "status": "failed",
            "key": key,
            "resume_key": self.resume_key(name) or key,
            "error": error,
            "finished": time.time(),
        }
        self.save()

    def forget(self, names: Iterable[str]) -> None:
        """Drop stages (for ``--from STAGE``), so they run again."""
        for name in names:
            self.stages.pop(name, None)
        self.save()

    def save(self) -> None:
        write_json_atomic(self.path, self.data)
