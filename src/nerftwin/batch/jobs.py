"""One batch job: ``nerftwin run CAPTURE -o OUT/<name> [run options]`` in a subprocess, and what it left.

Nothing here knows about Ray: ``run_job`` is what a Ray task (``batch.cluster``) executes on a
worker. Every attempt is recorded in ``OUT/<name>/batch_job.json`` (pid, start, exit code) and its
output appended to ``OUT/<name>/batch_log.txt``. A run that ends with a nerftwin error (exit 1 or 2)
failed for a reason a rerun would not change; one that dies by a signal or another exit code
crashed (a killed worker, the OOM killer) and raises ``JobCrashed`` so the scheduler retries it,
and ``nerftwin run`` resumes from what the crashed attempt finished.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

from nerftwin.errors import InputError
from nerftwin.io.atomic import write_json_atomic

JOB_FILE = "batch_job.json"
LOG_FILE = "batch_log.txt"
SUMMARY_FILE = "batch_summary.json"
FAILED_CODES = (1, 2, 130)
"""Exit codes of ``nerftwin`` that mean the run itself failed (error, usage / not available, interrupted): not
retried."""


class JobCrashed(Exception):
    """The job's process died without a nerftwin error (signal, crash); the scheduler retries it."""


@dataclass
class JobResult:
    """What one capture's job did (a row of ``batch_summary.json``)."""

    capture: str
    name: str
    run: str
    status: str
    """"done" or "failed"."""
    attempts: int = 0
    seconds: float = 0.0
    returncode: int | None = None
    figures: dict[str, Any] = field(default_factory=dict)
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict."""
        return asdict(self)


def capture_name(path: str | os.PathLike[str]) -> str:
    """The run-folder name of a capture: a video's or folder's stem; a transforms file's folder."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        path = path.absolute().parent
    return path.stem if path.is_file() or path.suffix else path.name


def job_names(captures: list[str]) -> list[str]:
    """Run-folder names of ``captures``, in order. Raises InputError on none or on two with one name."""
    if not captures:
        raise InputError("no captures given; pass one or more videos, photo folders or posed data sets")
    names = [capture_name(c) for c in captures]
    seen: dict[str, str] = {}
    for capture, name in zip(captures, names):
        if name in seen:
            raise InputError(f"{seen[name]} and {capture} would both write OUT/{name}; rename one of them")
        seen[name] = capture
    return names


def run_command(capture: str, run_dir: str, run_args: list[str]) -> list[str]:
    """``python -m nerftwin run CAPTURE -o RUN [run options]`` with this worker's Python (no shell)."""
    return [sys.executable, "-m", "nerftwin", "run", str(capture), "-o", str(run_dir), *run_args]


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def current_stage(run_dir: Path) -> str | None:
    """The stage ``nerftwin run`` is in (from its manifest), or None before it wrote one."""
    manifest = _read_json(run_dir / "manifest.json")
    if not isinstance(manifest, dict):
        return None
    stages = manifest.get("stages") or {}
    running = [name for name, entry in stages.items() if isinstance(entry, dict) and entry.get("status") == "running"]
    return running[-1] if running else (list(stages)[-1] if stages else None)


def read_figures(run_dir: Path) -> dict[str, Any]:
    """Figures of a run folder: eval PSNR / SSIM (``run/eval.json``), the number of objects
    (``objects/summary.json``) and each stage's status (``manifest.json``); absent ones are left out."""
    figures: dict[str, Any] = {}
    evaluation = _read_json(run_dir / "run" / "eval.json")
    if isinstance(evaluation, dict):
        for key in ("psnr", "ssim", "lpips"):
            if isinstance(evaluation.get(key), dict):
                figures[key] = evaluation[key].get("mean")
    objects = _read_json(run_dir / "objects" / "summary.json")
    if isinstance(objects, dict) and isinstance(objects.get("objects"), list):
        figures["n_objects"] = len(objects["objects"])
    manifest = _read_json(run_dir / "manifest.json")
    if isinstance(manifest, dict) and isinstance(manifest.get("stages"), dict):
        figures["stages"] = {
            name: entry.get("status") for name, entry in manifest["stages"].items() if isinstance(entry, dict)
        }
    return figures


def error_text(log: str) -> str:
    """The one-line error ``nerftwin`` printed (its last "error:" / "not available:" line), else the log's last line."""
    lines = [line.strip() for line in log.splitlines() if line.strip()]
    for line in reversed(lines):
        for prefix in ("error:", "not available:"):
            if line.startswith(prefix):
                return line[len(prefix) :].strip()
    return lines[-1] if lines else "no output"


def _record_attempt(run_dir: Path, entry: dict[str, Any]) -> int:
    """Append (or update, same attempt) an attempt in ``batch_job.json``; returns the attempt number."""
    data = _read_json(run_dir / JOB_FILE)
    attempts = data.get("attempts", []) if isinstance(data, dict) else []
    if attempts and attempts[-1].get("attempt") == entry.get("attempt"):
        attempts[-1].update(entry)
    else:
        attempts.append(entry)
    write_json_atomic(run_dir / JOB_FILE, {"attempts": attempts})
    return len(attempts)


def previous_attempts(run_dir: Path) -> list[dict[str, Any]]:
    """The attempts recorded for a run folder (oldest first)."""
    data = _read_json(run_dir / JOB_FILE)
    return list(data.get("attempts", [])) if isinstance(data, dict) else []


def run_job(
    capture: str,
    run_dir: str,
    run_args: list[str],
    batch_id: str,
    on_stage: Callable[[int, str | None], None] | None = None,
    poll_s: float = 0.5,
) -> dict[str, Any]:
    """Run one attempt of a capture's job and wait for it.

    Args:
        capture: the video, photo folder or posed data set.
        run_dir: its run folder (``OUT/<name>``).
        run_args: options passed on to ``nerftwin run``.
        batch_id: identifies this batch call: attempts of an earlier call do not count as retries.
        on_stage: called as (attempt, stage) while the run goes on.

    Returns:
        {"attempt", "returncode", "seconds" (all attempts of this batch), "figures", "error"} (error None on success).

    Raises:
        JobCrashed: the process died by a signal or an unexpected exit code (retry it).
    """
    folder = Path(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    attempt = 1 + sum(1 for a in previous_attempts(folder) if a.get("batch_id") == batch_id)
    command = run_command(capture, run_dir, run_args)
    start = time.time()
    with open(folder / LOG_FILE, "a", encoding="utf-8") as log:
        log.write(
            f"\n=== attempt {attempt} on {socket.gethostname()} at {time.strftime('%Y-%m-%d %H:%M:%S')}: "
            f"{' '.join(command)}\n"
        )
        log.flush()
        env = {**os.environ, "COLUMNS": "200"}  # one-line errors stay on one line
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)
        _record_attempt(
            folder,
            {
                "attempt": attempt,
                "batch_id": batch_id,
                "pid": process.pid,
                "host": socket.gethostname(),
                "started": start,
            },
        )
        while True:
            try:
                returncode = process.wait(timeout=poll_s)
                break
            except subprocess.TimeoutExpired:
                if on_stage is not None:
                    on_stage(attempt, current_stage(folder))
    seconds = time.time() - start
    _record_attempt(folder, {"attempt": attempt, "returncode": returncode, "seconds": round(seconds, 3)})
    if returncode != 0 and returncode not in FAILED_CODES:
        reason = f"killed by signal {-returncode}" if returncode < 0 else f"exit code {returncode}"
        raise JobCrashed(f"{capture}: nerftwin run {reason} (attempt {attempt})")
    log_text = (folder / LOG_FILE).read_text(encoding="utf-8", errors="replace").rsplit("\n=== attempt ", 1)[-1]
    total = sum(float(a.get("seconds", 0.0)) for a in previous_attempts(folder) if a.get("batch_id") == batch_id)
    return {
        "attempt": attempt,
        "returncode": returncode,
        "seconds": total,
        "figures": read_figures(folder),
        "error": None if returncode == 0 else error_text(log_text),
    }


def write_summary(out: Path, results: list[JobResult], extra: dict[str, Any]) -> Path:
    """Write ``OUT/batch_summary.json``: every job's status, attempts, seconds, figures and error."""
    failed = [r for r in results if r.status != "done"]
    payload = {
        **extra,
        "n_captures": len(results),
        "n_done": len(results) - len(failed),
        "n_failed": len(failed),
        "failed": [r.name for r in failed],
        "jobs": [r.to_dict() for r in results],
    }
    path = Path(out) / SUMMARY_FILE
    write_json_atomic(path, payload)
    return path
