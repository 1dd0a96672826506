import numpy as np
import pytest
from plyfile import PlyData, PlyElement

from nerftwin.errors import FormatError, InputError
from nerftwin.io.ply import PointCloud, read_ply, write_ply


def _cloud(n: int = 50, seed: int = 0) -> PointCloud:
    rng = np.random.default_rng(seed)
    return PointCloud(
        xyz=rng.normal(size=(n, 3)),
        rgb=rng.integers(0, 256, size=(n, 3)).astype(np.uint8),
        normals=rng.normal(size=(n, 3)),
        extra={
            "label": rng.integers(0, 5, size=n).astype(np.int32),
            "relevancy": rng.uniform(size=n).astype(np.float32),
        },
    )


def test_binary_round_trip_keeps_everything(tmp_path):
    cloud = _cloud()
    path = write_ply(tmp_path / "c.ply", cloud)
    back = read_ply(path)
    np.testing.assert_array_equal(back.xyz, cloud.xyz)
    np.testing.assert_array_equal(back.rgb, cloud.rgb)
    np.testing.assert_array_equal(back.normals, cloud.normals)
    np.testing.assert_array_equal(back.extra["label"], cloud.extra["label"])
    np.testing.assert_array_equal(back.extra["relevancy"], cloud.extra["relevancy"])
    # DESIGN.md layout: binary little-endian, float32 xyz, uchar colours
    ply = PlyData.read(str(path))
    assert not ply.text and ply.byte_order == "<"
    props = {p.name: p.val_dtype for p in ply["vertex"].properties}
    assert props["x"] in ("f4", "float32") and props["red"] in ("u1", "uint8")
    assert not list(tmp_path.glob(".*tmp*"))


def test_ascii_ply_with_float_colours_is_read(tmp_path):
    data = np.array(
        [(1.0, 2.0, 3.0, 1.0, 0.5, 0.0), (4.0, 5.0, 6.0, 0.0, 0.0, 1.0)],
        dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "f4"), ("green", "f4"), ("blue", "f4")],
    )
    PlyData([PlyElement.describe(data, "vertex")], text=True).write(str(tmp_path / "a.ply"))
    cloud = read_ply(tmp_path / "a.ply")
    np.testing.assert_allclose(cloud.xyz, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(cloud.rgb, [[255, 128, 0], [0, 0, 255]])  # 0.5 * 255 = 127.5 rounds to 128
    assert cloud.normals is None and cloud.extra == {}


def test_xyz_only_and_subset(tmp_path):
    cloud = PointCloud(np.arange(12, dtype=float).reshape(4, 3))
    back = read_ply(write_ply(tmp_path / "p.ply", cloud))
    assert back.rgb is None and len(back) == 4
    sub = _cloud(10).subset(np.array([True, False] * 5))
    assert len(sub) == 5 and len(sub.extra["label"]) == 5


def test_errors(tmp_path):
    with pytest.raises(InputError):
        read_ply(tmp_path / "missing.ply")
    (tmp_path / "bad.ply").write_text("not a ply file")
    with pytest.raises(FormatError):
        read_ply(tmp_path / "bad.ply")
    data = np.array([(1.0,)], dtype=[("q", "f4")])
    PlyData([PlyElement.describe(data, "vertex")]).write(str(tmp_path / "noxyz.ply"))
    with pytest.raises(FormatError, match="x, y, z"):
        read_ply(tmp_path / "noxyz.ply")
    with pytest.raises(InputError):
        PointCloud(np.zeros((3, 2)))
    with pytest.raises(InputError):
        PointCloud(np.zeros((3, 3)), rgb=np.zeros((2, 3)))
    with pytest.raises(InputError):
        PointCloud(np.zeros((3, 3)), extra={"label": np.zeros(4)})


def test_a_negative_element_count_is_refused_not_a_crash(tmp_path):
    """``element vertex -1`` with no properties made plyfile kill the process with SIGFPE (found by the fuzzer)."""
    import subprocess
    import sys

    path = tmp_path / "negative.ply"
    path.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex -1\nend_header\n" + b"\x00" * 12)
    code = (
        "from nerftwin.errors import FormatError\nfrom nerftwin.io.ply import read_ply\n"
        f"try:\n    read_ply({str(path)!r})\nexcept FormatError as e:\n    print('refused:', e)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, (done.returncode, done.stderr)
    assert "refused:" in done.stdout and "negative count -1" in done.stdout
