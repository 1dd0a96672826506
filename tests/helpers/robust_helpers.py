"""Helpers of the robustness tests: run the real CLI entry point in-process, build tiny inputs,
and check that a failed command left nothing behind that looks like a result."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from nerftwin.io.ply import PointCloud, write_ply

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
"""A reduced vanilla NeRF that trains a few steps in a fraction of a second."""


@dataclass
class CliResult:
    code: int
    stdout: str
    stderr: str

    @property
    def returncode(self) -> int:
        """The exit code under subprocess's name: a test reads a result the same whichever way the CLI ran."""
        return self.code


def run_cli(*args: object, columns: int = 80) -> CliResult:
    """Run ``nerftwin ARGS`` through ``nerftwin.cli.main`` (the console entry point that turns
    errors into one line and an exit code), with typer's CliRunner capturing the streams.

    In-process, so without a child's ~3-5 s of imports; torch on one thread meanwhile, as a child with
    ``OMP_NUM_THREADS=1`` would be (two test files share the machine's two cores)."""
    import torch

    import nerftwin.cli as cli

    runner = CliRunner()
    argv = sys.argv
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    code = 0
    with runner.isolation(env={"COLUMNS": str(columns)}) as (stdout, stderr, _):
        sys.argv = ["nerftwin", *map(str, args)]
        try:
            cli.main()
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        finally:
            sys.argv = argv
            torch.set_num_threads(threads)
        out, err = stdout.getvalue().decode(), stderr.getvalue().decode()
    return CliResult(code, out, err)


def assert_clean_error(result: CliResult, *names: object, hint: str | None = None) -> str:
    """The command failed with exit code 1 and exactly one ``error:`` line that names ``names``
    (files, options) and, when given, contains ``hint`` (what to do). Returns the line."""
    assert result.code == 1, (result.code, result.stderr, result.stdout)
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("error:")]
    assert len(errors) == 1 and lines[-1] == errors[0], result.stderr  # one line, the last thing printed
    line = errors[0]
    for name in names:
        assert str(name) in line, (name, line)
    if hint is not None:
        assert hint.lower() in line.lower(), (hint, line)
    return line


def assert_no_result(folder: Path, *names: str) -> None:
    """None of ``names`` exists under ``folder`` and no temporary file was left behind."""
    folder = Path(folder)
    for name in names:
        assert not (folder / name).exists(), f"{folder / name} was written"
    if folder.is_dir():
        leftovers = [p.name for p in folder.rglob(".*tmp*")]
        assert not leftovers, leftovers


def coloured_cloud(n: int = 400, seed: int = 0) -> PointCloud:
    """Two blobs of red points on a green plane (``n`` points)."""
    rng = np.random.default_rng(seed)
    plane = np.c_[rng.uniform(-0.3, 0.3, (n // 2, 2)), np.zeros(n // 2)]
    blobs = np.r_[
        rng.normal([0.1, 0, 0.05], 0.01, (n // 4, 3)), rng.normal([-0.1, 0, 0.05], 0.01, (n - n // 2 - n // 4, 3))
    ]
    rgb = np.r_[np.tile([40, 200, 40], (len(plane), 1)), np.tile([220, 30, 30], (len(blobs), 1))]
    return PointCloud(np.r_[plane, blobs], rgb.astype(np.uint8))


def write_cloud(path: Path, cloud: PointCloud | None = None) -> Path:
    write_ply(path, cloud if cloud is not None else coloured_cloud())
    return path


def ply_header(n: int, fmt: str = "binary_little_endian", colour: bool = True) -> bytes:
    props = "property float x\nproperty float y\nproperty float z\n"
    if colour:
        props += "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    return f"ply\nformat {fmt} 1.0\nelement vertex {n}\n{props}end_header\n".encode()


def posed_folder(root: Path, n: int = 3, size: tuple[int, int] = (8, 6)) -> Path:
    """A tiny nerfstudio data folder: ``n`` PNG images of ``size`` (w, h) and a valid transforms.json."""
    from nerftwin.io.images import write_image

    (root / "images").mkdir(parents=True, exist_ok=True)
    frames = []
    for i in range(n):
        write_image(root / "images" / f"frame_{i:05d}.png", np.full((size[1], size[0], 3), 0.5, np.float32))
        c2w = np.eye(4)
        c2w[0, 3] = 0.1 * i
        frames.append({"file_path": f"images/frame_{i:05d}.png", "transform_matrix": c2w.tolist()})
    write_transforms_doc(
        root,
        {
            "w": size[0],
            "h": size[1],
            "fl_x": 10.0,
            "fl_y": 10.0,
            "cx": size[0] / 2,
            "cy": size[1] / 2,
            "frames": frames,
        },
    )
    return root


def write_transforms_doc(root: Path, doc: dict) -> Path:
    path = root / "transforms.json"
    path.write_text(json.dumps(doc))
    return path


def tiny_video(path: Path, n_frames: int, size: int = 32) -> Path:
    """An H.264 MP4 of ``n_frames`` textured frames (``size`` × ``size``)."""
    from nerftwin.io.video import write_video

    rng = np.random.default_rng(0)
    grey = [
        np.repeat(rng.integers(0, 255, (size, size, 1), dtype=np.uint8), 3, axis=2) for _ in range(n_frames)
    ]  # channels aligned
    return write_video(path, grey, fps=10, preset="ultrafast")


def flip_tensor_byte(path: Path, mask: int = 0x5A) -> None:
    """Flip one byte in the middle of the largest tensor record of a torch checkpoint (a zip archive):
    inside tensor data for sure, where the file's middle byte may fall in the archive's padding."""
    import struct
    import zipfile

    with zipfile.ZipFile(path) as archive:
        storages = [info for info in archive.infolist() if "/data/" in info.filename]  # tensor storages, not the pickle
        largest = max(storages, key=lambda info: info.file_size)
    blob = bytearray(path.read_bytes())
    start = largest.header_offset
    name_length, extra_length = struct.unpack("<HH", blob[start + 26 : start + 30])  # the local file header
    data = start + 30 + name_length + extra_length
    blob[data + largest.file_size // 2] ^= mask
    path.write_bytes(bytes(blob))
