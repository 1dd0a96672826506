"""Loading what ``compare`` compares: point clouds (PLY) and meshes (PLY, GLB, glTF, OBJ, STL, OFF).

Meshes are turned into clouds by sampling their surface uniformly by area (trimesh), so a large
face gets proportionally more points than a small one; each sample keeps its face's normal.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nerftwin.errors import FormatError, InputError
from nerftwin.io.ply import PointCloud, read_ply

MESH_SUFFIXES = (".ply", ".glb", ".gltf", ".obj", ".stl", ".off")


@dataclass
class Geometry:
    """A loaded input as a cloud, with where it came from."""

    cloud: PointCloud
    """The points compared (mesh samples for a mesh)."""
    kind: str
    """``points`` or ``mesh``."""
    path: Path
    n_faces: int = 0
    """Faces of the mesh (0 for a cloud)."""
    area: float | None = None
    """Surface area of the mesh (None for a cloud)."""

    def as_dict(self) -> dict:
        """JSON form."""
        return {
            "path": str(self.path),
            "kind": self.kind,
            "n_points": len(self.cloud),
            "n_faces": self.n_faces,
            "area": self.area,
        }


def _ply_has_faces(path: Path) -> bool:
    """Whether a PLY file's header declares a non-empty ``face`` element (reads the header only)."""
    with open(path, "rb") as handle:
        head = handle.read(65536)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        raise FormatError(f"{path} is not a PLY file (no 'ply' magic or header end)")
    match = re.search(rb"^element\s+face\s+(\d+)", head[:end], flags=re.MULTILINE)
    return bool(match) and int(match.group(1)) > 0


def sample_mesh(mesh: "trimesh.Trimesh", samples: int, seed: int = 0) -> PointCloud:  # noqa: F821
    """Area-uniform random samples of a mesh's surface, with the normals of their faces.

    Args:
        mesh: a trimesh mesh with at least one face of non-zero area.
        samples: number of points ≥ 1.
        seed: sampling seed.

    Returns:
        A cloud of (samples, 3) points and normals.
    """
    import trimesh

    if samples < 1:
        raise InputError(f"--samples must be at least 1, got {samples}")
    if len(mesh.faces) == 0 or not mesh.area > 0:
        raise FormatError("the mesh has no faces of non-zero area to sample; check the file")
    xyz, face = trimesh.sample.sample_surface(mesh, samples, seed=seed)
    return PointCloud(xyz=xyz, normals=np.asarray(mesh.face_normals)[face])


def load_mesh(path: str | os.PathLike[str]) -> "trimesh.Trimesh":  # noqa: F821
    """Read a mesh file (all parts of a scene concatenated, in the file's world frame).

    Raises:
        InputError: the file does not exist.
        FormatError: trimesh cannot read it.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise InputError(f"mesh not found: {path}")
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on malformed files
        raise FormatError(f"{path} is not a readable mesh ({type(exc).__name__}: {exc})") from exc
    if not isinstance(mesh, trimesh.Trimesh):
        raise FormatError(f"{path} holds no triangle mesh (got {type(mesh).__name__})")
    return mesh


def load_geometry(path: str | os.PathLike[str], samples: int = 100_000, seed: int = 0) -> Geometry:
    """Load a point cloud or a mesh as a cloud; meshes are sampled uniformly by area.

    A ``.ply`` with faces is a mesh, one without is a point cloud (read with its colours, normals
    and extra properties); ``.glb``, ``.gltf``, ``.obj``, ``.stl`` and ``.off`` are meshes.

    Args:
        path: the file.
        samples: points sampled on a mesh.
        seed: sampling seed.

    Raises:
        InputError: missing file or unsupported suffix.
        FormatError: unreadable file, or a mesh without faces of non-zero area.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"input not found: {path}")
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise InputError(f"cannot compare {path.name}: use a .ply point cloud or a {'/'.join(MESH_SUFFIXES)} mesh")
    if suffix == ".ply" and not _ply_has_faces(path):
        return Geometry(read_ply(path), "points", path)
    mesh = load_mesh(path)
    if len(mesh.faces) == 0:
        raise FormatError(f"{path} has no faces; give a mesh, or a point cloud as .ply")
    try:
        cloud = sample_mesh(mesh, samples, seed)
    except FormatError as exc:
        raise FormatError(f"{path}: {exc}") from exc
    return Geometry(cloud, "mesh", path, n_faces=int(len(mesh.faces)), area=float(mesh.area))
