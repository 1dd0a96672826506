"""Hypothesis strategies and targets for fuzzing nerftwin's parsers (PLY, transforms.json, COLMAP
text, pose CSV). A target writes the generated file and parses it; anything raised other than a
``NerftwinError`` is a bug. Shared by ``test_robust_fuzz.py`` and ``benchmarks/fuzz_parsers.py``."""

from __future__ import annotations

import json
import struct
import tempfile
from pathlib import Path
from typing import Callable

from hypothesis import strategies as st

NUMBER = st.one_of(
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 0.5, 1e300]),
)
TOKEN = st.one_of(
    NUMBER.map(str),
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12),
    st.sampled_from(["nan", "inf", "-inf", "", "../x.png", "/etc/passwd", "a.png", "b.png", "1e999"]),
)
JSON = st.recursive(
    st.one_of(st.none(), st.booleans(), NUMBER, st.text(max_size=10)),
    lambda inner: st.one_of(st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=8), inner, max_size=5)),
    max_leaves=20,
)

# ------------------------------------------------------------------------------------------- PLY
PLY_TYPES = [
    "char",
    "uchar",
    "short",
    "ushort",
    "int",
    "uint",
    "float",
    "double",
    "int8",
    "uint8",
    "float32",
    "float64",
    "bogus",
]
PLY_NAMES = ["x", "y", "z", "red", "green", "blue", "nx", "label", "r", "x"]


@st.composite
def ply_files(draw) -> bytes:
    fmt = draw(st.sampled_from(["binary_little_endian", "binary_big_endian", "ascii", "weird"]))
    count = draw(st.one_of(st.integers(0, 20), st.sampled_from([50_000_000, 2**31, -1])))
    props = draw(st.lists(st.tuples(st.sampled_from(PLY_TYPES), st.sampled_from(PLY_NAMES), st.booleans()), max_size=8))
    lines = [b"ply", f"format {fmt} 1.0".encode(), f"element vertex {count}".encode()]
    for kind, name, is_list in props:
        lines.append((f"property list uchar {kind} {name}" if is_list else f"property {kind} {name}").encode())
    if draw(st.booleans()):
        lines.append(b"element face 1\nproperty list uchar int vertex_indices")
    header = b"\n".join(lines) + b"\nend_header\n"
    if draw(st.integers(0, 9)) == 0:
        header = draw(st.binary(max_size=200))
    if fmt == "ascii":
        rows = draw(st.lists(st.lists(TOKEN, max_size=9).map(" ".join), max_size=25))
        body = "\n".join(rows).encode("utf-8", "replace")
    else:
        n = draw(st.integers(0, 25))
        f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
        body = b"".join(struct.pack("<fffBBB", *draw(st.tuples(f32, f32, f32)), 1, 2, 3) for _ in range(n))
        body += draw(st.binary(max_size=64))
    return header + body


def parse_ply(blob: bytes, folder: Path) -> None:
    from nerftwin.io.ply import read_ply

    path = folder / "cloud.ply"
    path.write_bytes(blob)
    read_ply(path)
    read_ply(path, max_points=3)


# -------------------------------------------------------------------------------- transforms.json
FRAME_KEYS = [
    "file_path",
    "transform_matrix",
    "mask_path",
    "w",
    "h",
    "fl_x",
    "fl_y",
    "cx",
    "cy",
    "camera_angle_x",
    "k1",
    "p1",
]
TOP_KEYS = FRAME_KEYS + [
    "frames",
    "camera_model",
    "scene_box",
    "aabb_scale",
    "scale",
    "offset",
    "train_filenames",
    "metric",
]


def valid_transforms() -> dict:
    rot = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    return {
        "w": 8,
        "h": 6,
        "fl_x": 10.0,
        "fl_y": 10.0,
        "cx": 4.0,
        "cy": 3.0,
        "camera_model": "OPENCV",
        "scene_box": {"min": [-1, -1, -1], "max": [1, 1, 1]},
        "train_filenames": ["images/a.png"],
        "frames": [
            {"file_path": "images/a.png", "transform_matrix": rot},
            {"file_path": "images/b.png", "transform_matrix": rot, "mask_path": "masks/a.png"},
        ],
    }


@st.composite
def transforms_documents(draw) -> str:
    if draw(st.integers(0, 4)) == 0:
        return draw(st.one_of(st.text(max_size=60), JSON.map(json.dumps)))
    doc = valid_transforms()
    for _ in range(draw(st.integers(1, 4))):
        target = (
            doc
            if draw(st.booleans()) or not isinstance(doc.get("frames"), list) or not doc["frames"]
            else draw(st.sampled_from(doc["frames"]))
        )
        if not isinstance(target, dict):
            continue
        key = draw(st.sampled_from(TOP_KEYS if target is doc else FRAME_KEYS))
        if draw(st.integers(0, 5)) == 0:
            target.pop(key, None)
        else:
            target[key] = draw(JSON)
    return json.dumps(doc)


def parse_transforms(text: str, folder: Path) -> None:
    from nerftwin.scene.dataset import load_dataset

    (folder / "transforms.json").write_text(text, encoding="utf-8")
    load_dataset(folder / "transforms.json", missing_images="drop")


# ----------------------------------------------------------------------------------- COLMAP text
@st.composite
def colmap_models(draw) -> tuple[str, str, str]:
    def lines(first: list[st.SearchStrategy]) -> str:
        rows = []
        for _ in range(draw(st.integers(0, 4))):
            row = [draw(s) for s in first] if draw(st.booleans()) else draw(st.lists(TOKEN, max_size=10))
            rows.append(" ".join(map(str, row)))
            if draw(st.booleans()):
                rows.append(" ".join(draw(st.lists(TOKEN, max_size=6))))
        return "# comment\n" + "\n".join(rows) + "\n"

    ids = st.integers(-1, 3)
    cameras = lines(
        [
            ids,
            st.sampled_from(["PINHOLE", "SIMPLE_RADIAL", "OPENCV", "FOO"]),
            st.integers(-1, 64),
            st.integers(-1, 64),
            NUMBER,
            NUMBER,
            NUMBER,
            NUMBER,
        ]
    )
    images = lines(
        [
            ids,
            NUMBER,
            NUMBER,
            NUMBER,
            NUMBER,
            NUMBER,
            NUMBER,
            NUMBER,
            ids,
            st.sampled_from(["a.png", "../up.png", "/abs.png", "b c.png"]),
        ]
    )
    points = lines(
        [ids, NUMBER, NUMBER, NUMBER, st.integers(-1, 300), st.integers(0, 255), st.integers(0, 255), NUMBER, ids, ids]
    )
    return cameras, images, points


def parse_colmap(model: tuple[str, str, str], folder: Path) -> None:
    from nerftwin.io.colmap import read_colmap_model

    for name, text in zip(("cameras", "images", "points3D"), model):
        (folder / f"{name}.txt").write_text(text, encoding="utf-8")
    read_colmap_model(folder)


# -------------------------------------------------------------------------------------- pose CSV
@st.composite
def pose_csvs(draw) -> str:
    header = draw(
        st.one_of(
            st.just("file,tx,ty,tz,qx,qy,qz,qw"),
            st.just("file,tx,ty,tz,qx,qy,qz,qw,fl_x,fl_y,cx,cy"),
            st.lists(
                st.sampled_from(["file", "tx", "ty", "tz", "qx", "qy", "qz", "qw", "fl_x", "junk"]), max_size=10
            ).map(",".join),
        )
    )
    rows = [header]
    for _ in range(draw(st.integers(0, 6))):
        if draw(st.booleans()):
            values = [draw(st.sampled_from(["a.png", "b.png", "", "../x.png"]))] + [
                str(draw(NUMBER)) for _ in range(header.count(","))
            ]
            rows.append(",".join(values))
        else:
            rows.append(",".join(draw(st.lists(TOKEN, max_size=12))))
    return "\n".join(rows) + ("\n" if draw(st.booleans()) else "")


def parse_csv(text: str, folder: Path) -> None:
    from nerftwin.capture.pose_math import read_pose_csv

    (folder / "poses.csv").write_text(text, encoding="utf-8", errors="replace")
    read_pose_csv(folder / "poses.csv")


TARGETS: dict[str, tuple[st.SearchStrategy, Callable[[object, Path], None]]] = {
    "ply": (ply_files(), parse_ply),
    "transforms": (transforms_documents(), parse_transforms),
    "colmap_text": (colmap_models(), parse_colmap),
    "pose_csv": (pose_csvs(), parse_csv),
}
"""Parser name → (strategy of inputs, target that writes and parses one)."""


def run_target(name: str, value: object) -> None:
    """Parse one generated input in a fresh temporary folder; NerftwinError is an accepted outcome."""
    from nerftwin.errors import NerftwinError

    _, target = TARGETS[name]
    with tempfile.TemporaryDirectory() as tmp:
        try:
            target(value, Path(tmp))
        except NerftwinError:
            pass
