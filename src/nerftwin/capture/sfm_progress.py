"""Progress of COLMAP's feature extraction and matching, read from its database while they run.

pycolmap gives no callback for these steps, but it releases the GIL and writes one row per image
(``keypoints``) and per image pair (``two_view_geometries``) as it goes; a thread counts them.
"""

from __future__ import annotations

import contextlib
import sqlite3
import threading
from pathlib import Path
from typing import Callable, Iterator


def count_rows(database: Path, table: str) -> int | None:
    """Rows of ``table`` in the SQLite file ``database``, or None while it cannot be read.

    The file is opened immutable: no lock is taken, so COLMAP writing it is never kept waiting (a shared lock held
    while it commits makes its write fail); a count read mid-write may be off, or fail (None).
    """
    try:
        uri = f"file:{database}?mode=ro&immutable=1"
        with contextlib.closing(sqlite3.connect(uri, uri=True, timeout=0)) as con:
            return int(con.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0])
    except sqlite3.Error:
        return None


def sequential_pair_count(n_images: int, overlap: int, quadratic: bool = True) -> int:
    """How many image pairs COLMAP's sequential matcher forms over ``n_images`` frames: each frame with the next
    ``overlap`` ones and, with ``quadratic``, with those 2^k ahead for k < ``overlap`` (loop detection adds more)."""
    pairs = set()
    for i in range(n_images):
        ahead = set(range(i + 1, min(n_images, i + overlap + 1)))
        if quadratic:
            ahead |= {i + 2**k for k in range(overlap) if i + 2**k < n_images}
        pairs |= {(i, j) for j in ahead}
    return len(pairs)


@contextlib.contextmanager
def counting_rows(
    database: Path,
    table: str,
    total: int,
    on_progress: Callable[[int, int], None] | None,
    every: float = 0.5,
) -> Iterator[None]:
    """While the block runs, call ``on_progress(done, total)`` every ``every`` seconds with the rows of ``table``
    so far (at most ``total``, never fewer than shown before), and once after it; nothing when ``on_progress`` is
    None."""
    if on_progress is None:
        yield
        return
    stop = threading.Event()

    shown = [0]

    def report() -> None:
        done = count_rows(database, table)
        if done is not None and done >= shown[0]:  # a count read mid-write can fall back: never show that
            shown[0] = min(done, total)
            on_progress(shown[0], total)

    def poll() -> None:
        while not stop.wait(every):
            report()

    thread = threading.Thread(target=poll, name=f"colmap-{table}-progress", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
    report()
