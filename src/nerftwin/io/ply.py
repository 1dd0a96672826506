"""PLY point clouds (binary and ASCII read, binary little-endian write) through plyfile.

Layout (DESIGN.md): ``x, y, z`` float32, ``red, green, blue`` uchar, optional ``nx, ny, nz``
float32, and any extra per-point scalar properties (labels, relevancy, ...), which are kept.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nerftwin.errors import FormatError, InputError
from nerftwin.io.atomic import atomic_path

_XYZ = ("x", "y", "z")
_RGB = ("red", "green", "blue")
_NORMALS = ("nx", "ny", "nz")
_COLOUR_ALIASES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))


@dataclass
class PointCloud:
    """A point cloud in memory.

    Attributes:
        xyz: (N, 3) float32 positions.
        rgb: (N, 3) uint8 colours, or None.
        normals: (N, 3) float32 normals, or None.
        extra: per-point scalar properties, each (N,), by name (e.g. ``label``).
    """

    xyz: np.ndarray
    rgb: np.ndarray | None = None
    normals: np.ndarray | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.xyz = np.asarray(self.xyz, dtype=np.float32)
        if self.xyz.ndim != 2 or self.xyz.shape[1] != 3:
            raise InputError(f"xyz must have shape (N, 3), got {self.xyz.shape}")
        n = len(self.xyz)
        if self.rgb is not None:
            self.rgb = _as_uint8_colours(self.rgb)
            if self.rgb.shape != (n, 3):
                raise InputError(f"rgb must have shape ({n}, 3), got {self.rgb.shape}")
        if self.normals is not None:
            self.normals = np.asarray(self.normals, dtype=np.float32)
            if self.normals.shape != (n, 3):
                raise InputError(f"normals must have shape ({n}, 3), got {self.normals.shape}")
        for name, values in list(self.extra.items()):
            values = np.asarray(values)
            if values.shape != (n,):
                raise InputError(f"extra property {name!r} must have shape ({n},), got {values.shape}")
            if name in _XYZ + _RGB + _NORMALS:
                raise InputError(f"extra property name {name!r} is reserved")
            self.extra[name] = values

    def __len__(self) -> int:
        return len(self.xyz)

    def subset(self, index: np.ndarray) -> "PointCloud":
        """Return the points selected by a boolean mask or an index array."""
        return PointCloud(
            xyz=self.xyz[index],
            rgb=None if self.rgb is None else self.rgb[index],
            normals=None if self.normals is None else self.normals[index],
            extra={k: v[index] for k, v in self.extra.items()},
        )


def _as_uint8_colours(rgb: np.ndarray) -> np.ndarray:
    """Colours as uint8; float input is taken to be in [0, 1]."""
    rgb = np.asarray(rgb)
    if rgb.dtype == np.uint8:
        return rgb
    if np.issubdtype(rgb.dtype, np.floating):
        return np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)
    return np.clip(rgb, 0, 255).astype(np.uint8)


def write_ply(path: str | os.PathLike[str], cloud: PointCloud) -> Path:
    """Write ``cloud`` as a binary little-endian PLY, atomically.

    Returns:
        The path written.
    """
    from plyfile import PlyData, PlyElement

    n = len(cloud)
    dtype: list[tuple[str, str]] = [(k, "<f4") for k in _XYZ]
    if cloud.rgb is not None:
        dtype += [(k, "u1") for k in _RGB]
    if cloud.normals is not None:
        dtype += [(k, "<f4") for k in _NORMALS]
    for name, values in cloud.extra.items():
        dtype.append((name, _ply_scalar_dtype(values.dtype)))
    data = np.empty(n, dtype=dtype)
    for i, k in enumerate(_XYZ):
        data[k] = cloud.xyz[:, i]
    if cloud.rgb is not None:
        for i, k in enumerate(_RGB):
            data[k] = cloud.rgb[:, i]
    if cloud.normals is not None:
        for i, k in enumerate(_NORMALS):
            data[k] = cloud.normals[:, i]
    for name, values in cloud.extra.items():
        data[name] = values
    element = PlyElement.describe(data, "vertex")
    with atomic_path(path) as tmp:
        PlyData([element], text=False, byte_order="<").write(str(tmp))
    return Path(path)


def _ply_scalar_dtype(dtype: np.dtype) -> str:
    """The little-endian PLY-compatible numpy dtype string for an extra property."""
    dtype = np.dtype(dtype)
    if dtype == np.bool_:
        return "u1"
    if np.issubdtype(dtype, np.floating):
        return "<f8" if dtype.itemsize == 8 else "<f4"
    if np.issubdtype(dtype, np.signedinteger):
        return "<i4" if dtype.itemsize > 2 else ("<i2" if dtype.itemsize == 2 else "i1")
    if np.issubdtype(dtype, np.unsignedinteger):
        return "<u4" if dtype.itemsize > 2 else ("<u2" if dtype.itemsize == 2 else "u1")
    raise InputError(f"extra PLY property of dtype {dtype} is not a scalar number")


_SCALAR_BYTES = {
    "char": 1,
    "int8": 1,
    "uchar": 1,
    "uint8": 1,
    "short": 2,
    "int16": 2,
    "ushort": 2,
    "uint16": 2,
    "int": 4,
    "int32": 4,
    "uint": 4,
    "uint32": 4,
    "float": 4,
    "float32": 4,
    "double": 8,
    "float64": 8,
}


def _header_count(path: Path) -> str:
    """The vertex count a PLY header states (for messages), or "more"."""
    with open(path, "rb") as f:
        head = f.read(65536)
    for line in head.split(b"end_header")[0].splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[:2] == [b"element", b"vertex"]:
            return parts[2].decode("ascii", "replace")
    return "more"


def _check_size(path: Path) -> None:
    """Refuse a file whose header promises more rows than its body can hold, before parsing it.

    Each row needs at least its scalar properties' bytes (binary; a list at least its count) or
    two characters per property (ASCII), so a header claiming 50 M points on a short body is
    refused at once instead of being parsed row by row.
    """
    with open(path, "rb") as f:
        head = f.read(65536)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        return  # plyfile reports what is wrong
    body = path.stat().st_size - (head.find(b"\n", end) + 1)
    fmt, need, count, row = b"", 0, 0, 0
    for line in head[:end].splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0] == b"format":
            fmt = parts[1]
        elif len(parts) == 3 and parts[0] == b"element":
            need += count * row
            if parts[2].lstrip(b"-").isdigit() and int(parts[2]) < 0:  # plyfile then crashes the process (SIGFPE)
                raise FormatError(
                    f"{path} is not a readable PLY file: element {parts[1].decode('ascii', 'replace')} "
                    f"has a negative count {int(parts[2])}"
                )
            count, row = (int(parts[2]) if parts[2].isdigit() else 0), 0
        elif len(parts) >= 3 and parts[0] == b"property":
            kind = parts[2] if parts[1] == b"list" else parts[1]
            row += 2 if fmt == b"ascii" else _SCALAR_BYTES.get(kind.decode("ascii", "replace"), 1)
    need += count * row
    if need > body:
        raise FormatError(
            f"{path} is truncated: its header promises {_header_count(path)} points ({need:,} bytes or more), "
            f"but the file holds {max(body, 0):,} bytes after the header; export or copy it again"
        )


def read_ply(path: str | os.PathLike[str], max_points: int | None = None, seed: int = 0) -> PointCloud:
    """Read the ``vertex`` element of a PLY file (binary or ASCII).

    Colours named ``red/green/blue``, ``r/g/b`` or ``diffuse_*`` are read as uint8 (float colours in
    [0, 1] are converted). Faces, if any, are ignored: use ``trimesh`` for meshes. Binary files are
    memory-mapped (plyfile), so a cloud larger than ``max_points`` is downsampled to a seeded random
    ``max_points`` subset, with a ``NerftwinWarning``, without reading all of it into memory.

    Raises:
        InputError: the file does not exist.
        FormatError: it is not a PLY file, is truncated, or has no vertex positions.
    """
    from plyfile import PlyData

    path = Path(path)
    if not path.is_file():
        raise InputError(f"point cloud not found: {path}")
    if path.stat().st_size == 0:
        raise FormatError(f"{path} is empty (0 bytes); export or copy the point cloud again")
    if max_points is not None and max_points < 1:
        raise InputError(f"max_points must be at least 1, got {max_points}")
    _check_size(path)
    try:
        ply = PlyData.read(str(path))
    except Exception as exc:  # plyfile raises several types on malformed input
        if "early end-of-file" in str(exc):
            raise FormatError(
                f"{path} is truncated: its header promises {_header_count(path)} points, "
                f"more than the file holds ({exc}); "
                "export or copy it again"
            ) from exc
        raise FormatError(f"{path} is not a readable PLY file ({exc}); check that it is a point cloud PLY") from exc
    if "vertex" not in ply:
        raise FormatError(f"{path} has no 'vertex' element")
    vertex = ply["vertex"].data
    names = vertex.dtype.names or ()
    if not all(k in names for k in _XYZ):
        raise FormatError(f"{path} has no x, y, z vertex properties (found {', '.join(names)})")
    if max_points is not None and len(vertex) > max_points:
        import warnings

        from nerftwin.errors import NerftwinWarning

        warnings.warn(
            f"{path} has {len(vertex):,} points, more than the {max_points:,} that fit the memory limit; "
            f"using a random {max_points:,} of them (raise --max-memory to use more)",
            NerftwinWarning,
            stacklevel=2,
        )
        pick = np.sort(np.random.default_rng(seed).choice(len(vertex), max_points, replace=False))
        vertex = vertex[pick]
    xyz = np.stack([vertex[k] for k in _XYZ], axis=1).astype(np.float32)
    used = set(_XYZ)
    rgb = None
    for keys in _COLOUR_ALIASES:
        if all(k in names for k in keys):
            rgb = _as_uint8_colours(np.stack([vertex[k] for k in keys], axis=1))
            used.update(keys)
            break
    normals = None
    if all(k in names for k in _NORMALS):
        normals = np.stack([vertex[k] for k in _NORMALS], axis=1).astype(np.float32)
        used.update(_NORMALS)
    extra = {k: np.asarray(vertex[k]).copy() for k in names if k not in used and vertex[k].ndim == 1}
    return PointCloud(xyz=xyz, rgb=rgb, normals=normals, extra=extra)
