"""Progress of COLMAP's extraction and matching read from its database: the pair count of the sequential matcher by
hand, and rows counted from a thread while another writes them."""

from __future__ import annotations

import sqlite3
import threading
import time

from nerftwin.capture.sfm_progress import count_rows, counting_rows, sequential_pair_count


def test_sequential_pairs_by_hand():
    # overlap 2: the next two frames, and 2^0, 2^1 ahead (the same ones)
    assert sequential_pair_count(5, 2) == 7  # (0,1) (0,2) (1,2) (1,3) (2,3) (2,4) (3,4)
    # overlap 3 adds 2^2 = 4 ahead: 0→1,2,3,4; 1→2,3,4,5; 2→3,4,5; 3→4,5; 4→5
    assert sequential_pair_count(6, 3) == 14
    assert sequential_pair_count(6, 3, quadratic=False) == 3 + 3 + 3 + 2 + 1
    assert sequential_pair_count(1, 10) == 0


def test_rows_are_counted_while_they_are_written(tmp_path):
    database = tmp_path / "database.db"
    assert count_rows(database, "keypoints") is None  # not there yet
    with sqlite3.connect(database) as con:
        con.execute("CREATE TABLE keypoints (image_id INTEGER)")
    seen: list[tuple[int, int]] = []

    def write() -> None:
        with sqlite3.connect(database) as con:
            for k in range(12):
                con.execute("INSERT INTO keypoints VALUES (?)", (k,))
                con.commit()
                time.sleep(0.05)

    with counting_rows(database, "keypoints", 10, lambda done, total: seen.append((done, total)), every=0.05):
        writer = threading.Thread(target=write)
        writer.start()
        writer.join()
    done = [d for d, _ in seen]
    assert {t for _, t in seen} == {10} and done == sorted(done)
    assert done[-1] == 10  # 12 rows, shown as at most the total
    assert len(set(done)) >= 3  # counted as they came, not only at the end
    calls = []
    with counting_rows(database, "keypoints", 10, None):
        calls.append("ran")
    assert calls == ["ran"]


STRESS = """
import sys
from pathlib import Path
import pycolmap
from nerftwin.capture.sfm_progress import count_rows, counting_rows
images, db = Path(sys.argv[1]), Path(sys.argv[2])
names = sorted(p.name for p in images.iterdir())
with counting_rows(db, "keypoints", len(names), lambda done, total: None, every=0.002):
    pycolmap.extract_features(str(db), str(images), image_names=names, camera_mode=pycolmap.CameraMode.SINGLE)
with counting_rows(db, "two_view_geometries", 1, lambda done, total: None, every=0.002):
    pycolmap.match_exhaustive(str(db))
print(count_rows(db, "keypoints"), len(names))
"""


def test_counting_never_makes_colmap_fail_a_write(tmp_path):
    """Counted every 2 ms, COLMAP still writes every image: a reader that took SQLite's shared lock made its
    commits fail (a missing image, or COLMAP aborting with the database busy)."""
    import subprocess
    import sys

    from nerftwin.synthetic import write_synthetic

    write_synthetic("tabletop", tmp_path / "data", size=64, views=60, texture=True, supersample=1)
    done = subprocess.run(
        [sys.executable, "-c", STRESS, str(tmp_path / "data" / "images"), str(tmp_path / "database.db")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    rows, images = map(int, done.stdout.split())
    assert rows == images == 60
