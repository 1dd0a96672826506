import json

import pytest

from nerftwin.io.atomic import atomic_path, write_json_atomic


def test_atomic_write_replaces_only_on_success(tmp_path):
    target = tmp_path / "out.json"
    write_json_atomic(target, {"a": 1})
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half a fil")
            raise RuntimeError("interrupted")
    assert json.loads(target.read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_json_numpy_values(tmp_path):
    import numpy as np

    write_json_atomic(tmp_path / "n.json", {"x": np.float32(1.5), "v": np.arange(3)})
    assert json.loads((tmp_path / "n.json").read_text()) == {"x": 1.5, "v": [0, 1, 2]}


def test_written_files_get_umask_permissions(tmp_path):
    import os
    import stat

    path = write_json_atomic(tmp_path / "p.json", {})
    mask = os.umask(0o022)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
