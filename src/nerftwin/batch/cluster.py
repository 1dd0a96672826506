"""Run many captures' jobs as Ray tasks: locally (all cores) or on an existing Ray cluster.

Each capture is one task that runs ``nerftwin run`` in a subprocess (``batch.jobs.run_job``) with
``cpus_per_job`` / ``gpus_per_job`` reserved. A task whose process crashed (a signal, a killed Ray
worker) is retried by Ray up to ``max_retries`` times and the rerun resumes where the crashed
attempt stopped, because ``nerftwin run`` skips the stages it already completed. A capture that
fails with a nerftwin error is not retried; the others go on. Tasks report their attempt and stage
to a small progress actor the driver polls, so the progress table works on a cluster too.

On a cluster every node needs nerftwin installed and the captures and OUT on storage they all see
(the paths are passed as given, made absolute on the driver).
"""

from __future__ import annotations

import logging
import time
import uuid
from pathlib import Path
from typing import Any, Callable

from nerftwin.batch.jobs import JobCrashed, JobResult, job_names, run_job, write_summary
from nerftwin.errors import InputError, NotAvailableError

RETRYABLE = (JobCrashed,)


def import_ray() -> Any:
    """The ``ray`` module, or NotAvailableError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise NotAvailableError(
            "nerftwin batch needs Ray: pip install 'nerftwin[scale]' (or pip install 'ray>=2.9')"
        ) from None
    return ray


def connect(address: str | None = "local") -> tuple[Any, bool]:
    """Join Ray: a session this process already started, a new local one ("local"), or a cluster
    ("auto": the one `ray start --head` runs on this machine; "ray://HOST:PORT": Ray Client).

    Returns:
        (the ray module, whether this call started the connection and should shut it down).
    """
    ray = import_ray()
    if ray.is_initialized():
        return ray, False
    try:
        if address in (None, "", "local"):
            ray.init(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
        else:
            ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise InputError(
            f"could not reach a Ray cluster at {address!r} ({exc}); start one with `ray start --head`, "
            "or use --address local"
        ) from None
    return ray, True


class _Board:
    """Latest attempt and stage of every job (a Ray actor: tasks write, the driver reads)."""

    def __init__(self) -> None:
        self.rows: dict[str, dict[str, Any]] = {}

    def update(self, name: str, fields: dict[str, Any]) -> None:
        self.rows.setdefault(name, {}).update(fields)

    def snapshot(self) -> dict[str, dict[str, Any]]:
        return self.rows


def _task(capture: str, run_dir: str, run_args: list[str], batch_id: str, name: str, board: Any) -> dict[str, Any]:
    """The Ray task body: one attempt of one capture's job, reporting progress to ``board``."""

    def on_stage(attempt: int, stage: str | None) -> None:
        board.update.remote(name, {"status": "running", "attempt": attempt, "stage": stage})

    board.update.remote(name, {"status": "running", "stage": None})
    return run_job(capture, run_dir, run_args, batch_id, on_stage)


def _failure_text(exc: Exception) -> str:
    cause = getattr(exc, "cause", None)
    if isinstance(cause, JobCrashed):
        return f"crashed on every attempt; last: {cause}"
    text = str(cause or exc).strip().splitlines()
    return text[-1] if text else type(exc).__name__


def run_batch(
    captures: list[str],
    out: str | Path,
    run_args: list[str] | None = None,
    address: str | None = "local",
    cpus_per_job: float = 1.0,
    gpus_per_job: float = 0.0,
    max_retries: int = 2,
    on_update: Callable[[dict[str, dict[str, Any]]], None] | None = None,
    poll_s: float = 0.5,
) -> list[JobResult]:
    """Run ``nerftwin run CAPTURE -o OUT/<name> [run_args]`` for every capture as Ray tasks.

    Args:
        captures: videos, photo folders or posed data sets (one run folder each, named after them).
        out: batch folder: ``OUT/<name>/`` per capture and ``OUT/batch_summary.json``.
        run_args: ``nerftwin run`` options, passed on unchanged.
        address: "local" (start Ray here), "auto" or "ray://HOST:PORT" (an existing cluster).
        cpus_per_job, gpus_per_job: resources each job reserves (jobs wait for free ones).
        max_retries: reruns of a job whose process crashed (nerftwin errors are not retried).
        on_update: called with {name: {"capture", "status", "attempt", "stage", ...}} while jobs run.

    Returns:
        one ``JobResult`` per capture, in the order given; ``OUT/batch_summary.json`` holds the same.
    """
    run_args = list(run_args or [])
    if cpus_per_job <= 0 or gpus_per_job < 0 or max_retries < 0:
        raise InputError("need --cpus-per-job > 0, --gpus-per-job ≥ 0 and --max-retries ≥ 0")
    names = job_names(captures)
    out = Path(out).absolute()
    out.mkdir(parents=True, exist_ok=True)
    ray, owned = connect(address)
    started = time.time()
    extra = {
        "out": str(out),
        "address": address,
        "run_args": run_args,
        "cpus_per_job": cpus_per_job,
        "gpus_per_job": gpus_per_job,
        "max_retries": max_retries,
        "started": started,
    }
    rows = {
        name: {"capture": str(capture), "status": "queued", "attempt": 0, "stage": None}
        for capture, name in zip(captures, names)
    }
    results: dict[str, JobResult] = {}
    pending: list[Any] = []
    try:
        _check_resources(ray, cpus_per_job, gpus_per_job)
        board = ray.remote(num_cpus=0)(_Board).remote()
        task = ray.remote(_task).options(
            num_cpus=cpus_per_job, num_gpus=gpus_per_job, max_retries=max_retries, retry_exceptions=list(RETRYABLE)
        )
        batch_id = uuid.uuid4().hex
        refs = {}
        for capture, name in zip(captures, names):
            ref = task.remote(str(Path(capture).absolute()), str(out / name), run_args, batch_id, name, board)
            refs[ref] = name
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=len(pending), timeout=poll_s)
            for ref in ready:
                name = refs[ref]
                results[name] = _collect(ray, ref, name, rows[name]["capture"], out, batch_id)
                rows[name].update(
                    {
                        "status": results[name].status,
                        "attempt": results[name].attempts,
                        "stage": None,
                        "seconds": results[name].seconds,
                        "error": results[name].error,
                        **results[name].figures,
                    }
                )
            for name, fields in ray.get(board.snapshot.remote()).items():
                if name not in results:
                    rows[name].update(fields)
            if ready:
                write_summary(
                    out,
                    [results[n] for n in names if n in results],
                    {**extra, "seconds": time.time() - started, "complete": False},
                )
            if on_update is not None:
                on_update(rows)
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if owned:
            ray.shutdown()
    ordered = [results[name] for name in names]
    write_summary(out, ordered, {**extra, "seconds": time.time() - started, "complete": True})
    return ordered


def _check_resources(ray: Any, cpus: float, gpus: float) -> None:
    """Refuse jobs no node of the cluster could ever run (Ray would leave them pending forever)."""
    nodes = [n.get("Resources", {}) for n in ray.nodes() if n.get("Alive")]
    if nodes and not any(r.get("CPU", 0) >= cpus and r.get("GPU", 0) >= gpus for r in nodes):
        most = max(nodes, key=lambda r: (r.get("GPU", 0), r.get("CPU", 0)))
        raise InputError(
            f"no Ray node has {cpus:g} CPUs and {gpus:g} GPUs for a job (the largest has {most.get('CPU', 0):g} CPUs, "
            f"{most.get('GPU', 0):g} GPUs); lower --cpus-per-job / --gpus-per-job or add a larger node"
        )


def _collect(ray: Any, ref: Any, name: str, capture: str, out: Path, batch_id: str) -> JobResult:
    """A finished task's ``JobResult`` (failed with the reason when the task raised)."""
    from nerftwin.batch.jobs import previous_attempts, read_figures

    run_dir = out / name
    try:
        outcome = ray.get(ref)
    except ray.exceptions.RayError as exc:  # crashed max_retries + 1 times, or the worker / node died
        attempts = [a for a in previous_attempts(run_dir) if a.get("batch_id") == batch_id]
        return JobResult(
            capture,
            name,
            str(run_dir),
            "failed",
            attempts=len(attempts),
            figures=read_figures(run_dir),
            returncode=attempts[-1].get("returncode") if attempts else None,
            error=_failure_text(exc),
            seconds=float(sum(a.get("seconds", 0.0) for a in attempts)),
        )
    status = "done" if outcome["returncode"] == 0 else "failed"
    return JobResult(
        capture,
        name,
        str(run_dir),
        status,
        attempts=outcome["attempt"],
        seconds=round(outcome["seconds"], 3),
        returncode=outcome["returncode"],
        figures=outcome["figures"],
        error=outcome["error"],
    )
