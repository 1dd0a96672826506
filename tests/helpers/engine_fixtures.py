"""Shared helpers of the engine tests: a tiny synthetic data set and a tiny model configuration."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from nerftwin.synthetic import write_synthetic

TINY_MODEL = {
    "n_layers": 2,
    "width": 32,
    "skip_layer": 0,
    "view_width": 16,
    "n_coarse": 8,
    "n_fine": 8,
    "pos_freqs": 4,
    "dir_freqs": 2,
}
"""A reduced NeRF (same code) that trains in a fraction of a second per few steps."""


def tiny_object(root: Path, size: int = 16, views: int = 16) -> Path:
    """The synthetic ``object`` scene, ``size``-pixel images, no supersampling."""
    write_synthetic("object", root, size=size, views=views, supersample=1)
    return root


@pytest.fixture(autouse=True)
def one_thread():
    """Run each engine test on one CPU thread: on a shared 2-core machine, torch's two threads
    contending with other jobs are several times slower than one."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
