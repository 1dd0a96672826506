"""Screened Poisson surface reconstruction of an oriented cloud (Open3D, an optional extra).

``nerftwin export mesh --method poisson``: the alternative to marching cubes on the density that
nerfstudio users know (``ns-export poisson``). Poisson closes every surface, so it invents a skin
far from the points (nerfstudio's background hemisphere, nerfstudio#3579): vertices whose octree
sample density is in the lowest ``trim`` quantile are dropped, and the mesh is cropped to a box.
"""

from __future__ import annotations

import numpy as np

from nerftwin.errors import InputError, NotAvailableError
from nerftwin.export.mesh import remove_unused_vertices


def open3d_module():  # noqa: ANN201 - the open3d module
    """``import open3d``, or a clear error saying how to install it."""
    try:
        import open3d
    except ImportError as exc:
        raise NotAvailableError(
            f"--method poisson needs Open3D, an optional extra: pip install 'nerftwin[poisson]' "
            "(or pip install open3d); "
            f"importing it failed: {exc}"
        ) from exc
    return open3d


def poisson_mesh(
    xyz: np.ndarray,
    normals: np.ndarray,
    depth: int = 9,
    trim: float = 0.05,
    box: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Poisson surface of points (N, 3) with outward unit normals (N, 3) → vertices (V, 3), faces (F, 3).

    Args:
        depth: octree depth (2^depth cells along the longest side of the points' box).
        trim: drop vertices in this lowest quantile of Poisson's sample density (0: keep all).
        box: keep only faces whose three vertices lie in (min (3,), max (3,)), or None.

    Raises:
        InputError: fewer than 100 points, or nothing left after trimming and cropping.
        NotAvailableError: Open3D is not installed.
    """
    if len(xyz) < 100:
        raise InputError(f"Poisson reconstruction needs at least 100 oriented points, got {len(xyz)}")
    o3d = open3d_module()
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(np.asarray(xyz, dtype=np.float64))
    cloud.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=np.float64))
    mesh, densities = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(cloud, depth=depth)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.triangles, dtype=np.int64)
    keep = np.ones(len(vertices), dtype=bool)
    if trim > 0:
        keep &= np.asarray(densities) >= np.quantile(np.asarray(densities), trim)
    if box is not None:
        keep &= ((vertices >= np.asarray(box[0])) & (vertices <= np.asarray(box[1]))).all(axis=1)
    faces = faces[keep[faces].all(axis=1)]
    if len(faces) == 0:
        raise InputError(
            "the Poisson surface is empty after trimming and cropping; lower --poisson-trim or widen --bbox"
        )
    vertices, faces, _ = remove_unused_vertices(vertices, faces)
    return vertices, faces
