"""Shared test fixtures: the real captures in ../shared/data (skipped cleanly when absent)."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest

# Hermetic: what `nerftwin setup-weights` put in the user's cache (the LPIPS weights) is not used by
# the tests, and child processes inherit this. A test that wants weights writes its own.
# One folder per pytest process (each xdist worker too), removed when it ends.
os.environ["NERFTWIN_CACHE"] = tempfile.mkdtemp(prefix="nerftwin-test-cache-")
atexit.register(shutil.rmtree, os.environ["NERFTWIN_CACHE"], ignore_errors=True)
# COLMAP on one thread (subprocesses inherit it): its models are then the same whatever else the machine runs,
# so the tests that assert what it registers can run beside the others.
os.environ["NERFTWIN_COLMAP_THREADS"] = "1"

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("NERFTWIN_SHARED_DATA", REPO.parent / "shared" / "data"))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Files with a ``slow`` test run first, the longest (``slow(seconds)``) first, the rest in their order: with
    pytest-xdist's ``--dist loadfile`` (``make test``) they start beside the quick files, not alone at the end."""
    cost: dict[Path, float] = {}
    for item in items:
        mark = item.get_closest_marker("slow")
        if mark is not None:
            cost[item.path] = max(cost.get(item.path, 0.0), float(mark.args[0]) if mark.args else 1.0)
    items.sort(key=lambda item: -cost.get(item.path, 0.0))


@pytest.fixture
def shared_data() -> Path:
    """The folder of real captures; skips the test when it is not there."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real captures not found at {SHARED_DATA} (set NERFTWIN_SHARED_DATA)")
    return SHARED_DATA


def shared_capture(name: str) -> Path:
    """Path of one real capture, skipping the test when it is absent."""
    path = SHARED_DATA / name
    if not path.is_dir():
        pytest.skip(f"real capture {name!r} not found at {path}")
    return path


@pytest.fixture
def one_thread():
    """Run a test on one CPU thread: on a shared 2-core machine, torch's two threads contending with
    other jobs are several times slower than one. Use with ``pytestmark = pytest.mark.usefixtures("one_thread")``."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
