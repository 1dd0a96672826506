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
