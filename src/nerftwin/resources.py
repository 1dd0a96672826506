"""What the machine gives nerftwin: memory limits (how many points a stage may hold for a given
``--max-memory``) and the cache folder.

The per-point costs are measured peaks (``benchmarks/memory_peak.py``, ``benchmarks/isolate_speed.py``)
rounded up, so staying under the point count keeps the stage under the limit with some margin.
"""

from __future__ import annotations

import os
from pathlib import Path

from nerftwin.errors import InputError

ISOLATE_BYTES_PER_POINT = 600
"""Peak bytes per input point of ``nerftwin isolate`` (measured ≈ 285–460 B incl. the interpreter)."""
CLOUD_BYTES_PER_CANDIDATE = 48
"""Bytes per back-projected pixel held by ``nerftwin export cloud`` before subsampling (xyz, rgb, eye, masks)."""
BASELINE_BYTES = 400 * 2**20
"""Memory of the interpreter, numpy, torch and the model before any points are held."""
CACHE_ENV = "NERFTWIN_CACHE"


def cache_dir() -> Path:
    """Where nerftwin keeps what setup fetched and what it built: ``$NERFTWIN_CACHE``, else
    ``$XDG_CACHE_HOME/nerftwin``, else ``~/.cache/nerftwin``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "nerftwin"


def memory_limit_bytes(max_memory_gb: float) -> int:
    """``--max-memory`` in bytes; 0 means half of the memory available now (``MemAvailable``).

    Raises:
        InputError: a negative limit, or one below what the program itself needs.
    """
    if max_memory_gb < 0:
        raise InputError(f"--max-memory must be positive (GB), or 0 for half the available memory, got {max_memory_gb}")
    if max_memory_gb == 0:
        return available_memory_bytes() // 2
    limit = int(max_memory_gb * 2**30)
    if limit <= BASELINE_BYTES:
        raise InputError(
            f"--max-memory {max_memory_gb} GB is below the {BASELINE_BYTES / 2**30:.2f} GB nerftwin needs "
            "before any data; give more"
        )
    return limit


def available_memory_bytes() -> int:
    """Memory available to new allocations (Linux ``MemAvailable``; else physical memory)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 8 * 2**30


def max_points(max_memory_gb: float, bytes_per_point: int) -> int:
    """How many points fit in ``--max-memory`` at ``bytes_per_point`` (at least 1000)."""
    return max(1000, (memory_limit_bytes(max_memory_gb) - BASELINE_BYTES) // bytes_per_point)
