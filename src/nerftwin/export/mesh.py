"""Meshes from a density grid: marching cubes, vertex colours, islands, decimation, UV texture.

The pieces are pure functions on arrays; ``nerftwin export mesh`` composes them. Meshes are in the
grid's world frame and units.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from nerftwin.errors import InputError
from nerftwin.io.atomic import atomic_path
from nerftwin.io.grid import DensityGrid

ColourFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Maps surface points (M, 3) and outward normals (M, 3) to RGB (M, 3) in [0, 1]."""

MESH_SUFFIXES = (".glb", ".obj", ".ply", ".stl")
MESH_METHODS = ("marching-cubes", "poisson")


@dataclass
class MeshConfig:
    """Options of ``nerftwin export mesh``."""

    resolution: int = 256
    """Grid samples along the longest side of the box."""
    threshold: float | None = None
    """Iso-level of the density (world units); None or auto: Otsu on log(1 + density) (``auto_threshold``)."""
    largest_component: bool = False
    """Keep only the largest connected piece (drops islands and floaters)."""
    seen_only: bool = False
    """Keep only faces the training cameras see (``export.fromrun.seen_faces``): drops the surfaces the
    density holds where no view looked (inside and behind objects); the mesh is then open there."""
    seen_tolerance: float = 0.01
    """seen_only: a vertex is seen when its distance to a camera is within this fraction (plus half a
    pixel footprint) of the depth rendered there."""
    target_faces: int | None = None
    """Decimate (quadric error) to about this many faces; None keeps all."""
    texture: bool = False
    """Unwrap UVs (xatlas) and bake a texture image from the field instead of vertex colours."""
    texture_size: int = 1024
    """Texture image width and height in pixels."""
    method: str = "marching-cubes"
    """marching-cubes (on the density grid) or poisson (screened Poisson on the exported cloud; Open3D)."""
    poisson_depth: int = 9
    """Poisson: octree depth (2^depth cells along the longest side)."""
    poisson_trim: float = 0.05
    """Poisson: drop vertices whose sample density is in this lowest quantile (the surface Poisson
    invents far from any point, e.g. nerfstudio's background hemisphere)."""

    def __post_init__(self) -> None:
        if self.method not in MESH_METHODS:
            raise InputError(f"--method must be one of {', '.join(MESH_METHODS)}, got {self.method!r}")
        if not 4 <= self.poisson_depth <= 12:
            raise InputError(f"--poisson-depth must be between 4 and 12, got {self.poisson_depth}")
        if not 0.0 <= self.poisson_trim < 1.0:
            raise InputError(f"--poisson-trim must be in [0, 1), got {self.poisson_trim}")


@dataclass
class Mesh:
    """A triangle mesh: vertices (V, 3) float64, faces (F, 3) int64, optional colours / UV texture."""

    vertices: np.ndarray
    faces: np.ndarray
    vertex_colors: np.ndarray | None = None
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None

    def to_trimesh(self):  # noqa: ANN201 - trimesh.Trimesh
        """The mesh as a ``trimesh.Trimesh`` (texture as a PBR base-colour image when present)."""
        import trimesh

        if self.uv is not None and self.texture is not None:
            from PIL import Image

            image = Image.fromarray(np.clip(self.texture * 255 + 0.5, 0, 255).astype(np.uint8))
            material = trimesh.visual.material.PBRMaterial(
                baseColorTexture=image, metallicFactor=0.0, roughnessFactor=1.0
            )
            visual = trimesh.visual.TextureVisuals(uv=self.uv, material=material)
            return trimesh.Trimesh(self.vertices, self.faces, visual=visual, process=False)
        colors = (
            None if self.vertex_colors is None else np.clip(self.vertex_colors * 255 + 0.5, 0, 255).astype(np.uint8)
        )
        return trimesh.Trimesh(self.vertices, self.faces, vertex_colors=colors, process=False)


def auto_threshold(density: np.ndarray) -> float:
    """Iso-level separating empty from occupied space, on a log(1 + density) scale.

    Otsu's method splits the grid values into an empty and an occupied class; the level is the
    midpoint of the two class means on the log scale (for a two-valued grid {0, s} that is
    sqrt(1 + s) − 1, independent of how many cells each class has).

    Raises:
        InputError: the grid is constant, so no surface exists.
    """
    from skimage.filters import threshold_otsu

    values = np.log1p(np.maximum(np.asarray(density, dtype=np.float64), 0.0)).ravel()
    if values.max() - values.min() < 1e-9:
        raise InputError("the density grid is constant: there is no surface to extract (is the box empty?)")
    split = threshold_otsu(values)
    empty, occupied = values[values <= split], values[values > split]
    return float(np.expm1(0.5 * (empty.mean() + occupied.mean())))


def marching_cubes(grid: DensityGrid, level: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Iso-surface of the density at ``level`` in world coordinates.

    The grid is padded with one layer of zero density so surfaces that reach the box are closed.

    Returns:
        vertices (V, 3), faces (F, 3), outward vertex normals (V, 3) (pointing to lower density).
    """
    from skimage import measure

    density = np.pad(grid.density, 1, mode="constant", constant_values=0.0)
    if not density.min() < level < density.max():
        raise InputError(
            f"iso-level {level:.4g} is outside the grid's density range [{density.min():.4g}, {density.max():.4g}]"
        )
    verts, faces, normals, _ = measure.marching_cubes(
        density, level=level, spacing=tuple(grid.spacing), gradient_direction="descent", allow_degenerate=False
    )
    verts = (verts - grid.spacing + grid.bbox_min).astype(np.float64)  # undo the padding, move to world
    faces = faces.astype(np.int64)
    normals = normals.astype(np.float64)
    # wind the faces counter-clockwise seen from outside, agreeing with the density-gradient normals
    cross = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    if np.einsum("ij,ij->i", cross, normals[faces].sum(axis=1)).sum() < 0:
        faces = faces[:, ::-1].copy()
    return verts, faces, normals


def largest_component(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) bool mask of the faces of the largest connected piece (by face count)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(vertices)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    adjacency = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, labels = connected_components(adjacency, directed=False)
    face_label = labels[faces[:, 0]]
    counts = np.bincount(face_label)
    return face_label == counts.argmax()


def remove_unused_vertices(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop vertices no face uses; returns vertices, re-indexed faces and the kept vertex indices."""
    used = np.unique(faces)
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return vertices[used], remap[faces], used


def decimate(vertices: np.ndarray, faces: np.ndarray, target_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric-error decimation to about ``target_faces`` faces (fast-simplification)."""
    import fast_simplification

    if target_faces < 4:
        raise InputError(f"--target-faces must be at least 4, got {target_faces}")
    if target_faces >= len(faces):
        return vertices, faces
    v, f = fast_simplification.simplify(
        vertices.astype(np.float32), faces.astype(np.int32), target_count=int(target_faces)
    )
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) area-weighted unit vertex normals."""
    cross = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    normals = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(normals, faces[:, corner], cross)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)


def bake_texture(
    vertices: np.ndarray, faces: np.ndarray, colour_fn: ColourFn, size: int = 1024
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unwrap UVs with xatlas and bake a texture by evaluating ``colour_fn`` at every covered texel.

    Returns:
        new vertices (V', 3) (seams duplicate vertices), faces (F, 3), uv (V', 2) in [0, 1] with v
        up (glTF/OBJ convention after trimesh), texture (size, size, 3) float32.
    """
    import cv2
    import xatlas

    if size < 8:
        raise InputError(f"texture size must be at least 8, got {size}")
    vmapping, new_faces, uv = xatlas.parametrize(vertices.astype(np.float32), faces.astype(np.uint32))
    new_vertices = vertices[vmapping]
    new_faces = new_faces.astype(np.int64)
    pixel = uv * (size - 1)
    triangle_id = np.full((size, size), -1, dtype=np.int32)
    # rasterise the triangles' ids in texture space (row = (1 - v) so v points up in the image)
    for f, tri in enumerate(new_faces):
        corners = np.stack([pixel[tri, 0], (size - 1) - pixel[tri, 1]], axis=1)
        cv2.fillConvexPoly(triangle_id, np.round(corners).astype(np.int32), int(f))
    rows, cols = np.nonzero(triangle_id >= 0)
    ids = triangle_id[rows, cols]
    a, b, c = (pixel[new_faces[ids, k]] for k in range(3))
    p = np.stack([cols, (size - 1) - rows], axis=1).astype(np.float64)
    # barycentric coordinates of the texel centre in its triangle (clipped: texels at edges)
    v0, v1, v2 = b - a, c - a, p - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    denom = np.where(np.abs(d00 * d11 - d01 * d01) < 1e-12, 1e-12, d00 * d11 - d01 * d01)
    w1 = np.clip((d11 * d20 - d01 * d21) / denom, 0, 1)
    w2 = np.clip((d00 * d21 - d01 * d20) / denom, 0, 1 - w1)
    w0 = 1 - w1 - w2
    tri = new_faces[ids]
    points = (
        w0[:, None] * new_vertices[tri[:, 0]]
        + w1[:, None] * new_vertices[tri[:, 1]]
        + w2[:, None] * new_vertices[tri[:, 2]]
    )
    face_normals = np.cross(
        new_vertices[tri[:, 1]] - new_vertices[tri[:, 0]], new_vertices[tri[:, 2]] - new_vertices[tri[:, 0]]
    )
    face_normals /= np.maximum(np.linalg.norm(face_normals, axis=1, keepdims=True), 1e-12)
    texture = np.zeros((size, size, 3), dtype=np.float32)
    texture[rows, cols] = np.clip(colour_fn(points, face_normals), 0, 1)
    # grow the charts by a few texels so bilinear lookups at seams do not bleed in black
    covered = (triangle_id >= 0).astype(np.uint8)
    texture_u8 = np.clip(texture * 255 + 0.5, 0, 255).astype(np.uint8)
    filled = cv2.inpaint(texture_u8, (1 - covered) * 255, 3, cv2.INPAINT_TELEA) if covered.min() == 0 else texture_u8
    return new_vertices, new_faces, uv.astype(np.float64), filled.astype(np.float32) / 255.0


FaceFilter = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""vertices (V, 3), faces (F, 3) → (F,) True for the faces to keep."""


def mesh_from_grid(
    grid: DensityGrid,
    config: MeshConfig = MeshConfig(),
    colour_fn: ColourFn | None = None,
    face_filter: FaceFilter | None = None,
) -> tuple[Mesh, float]:
    """Marching cubes at the configured or automatic level, then islands, decimation and colour.

    Args:
        face_filter: applied first to the marching-cubes faces (e.g. ``seen_faces`` for ``seen_only``).
    Returns:
        the mesh and the iso-level used.
    """
    level = auto_threshold(grid.density) if config.threshold is None else float(config.threshold)
    vertices, faces, _ = marching_cubes(grid, level)
    if len(faces) == 0:
        raise InputError(f"no surface at density {level:.4g} in the box; lower --threshold or widen --bbox")
    if colour_fn is None and grid.rgb is not None:
        colour_fn = _grid_colour(grid)
    return finish_mesh(vertices, faces, config, colour_fn, face_filter), level


def finish_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    config: MeshConfig,
    colour_fn: ColourFn | None,
    face_filter: FaceFilter | None = None,
) -> Mesh:
    """Face filter, islands, decimation, then vertex colours or a baked texture: vertices (V, 3),
    faces (F, 3) → ``Mesh``.

    Raises:
        InputError: the face filter keeps no face.
    """
    if face_filter is not None:
        faces = faces[face_filter(vertices, faces)]
        if len(faces) == 0:
            raise InputError("no face of the mesh is seen by the training cameras; drop --seen-only or check --bbox")
        vertices, faces, _ = remove_unused_vertices(vertices, faces)
    if config.largest_component:
        faces = faces[largest_component(vertices, faces)]
        vertices, faces, _ = remove_unused_vertices(vertices, faces)
    if config.target_faces is not None:
        vertices, faces = decimate(vertices, faces, config.target_faces)
    if config.texture:
        if colour_fn is None:
            raise InputError("--texture needs colours: the grid has no rgb and no field was given")
        v, f, uv, texture = bake_texture(vertices, faces, colour_fn, config.texture_size)
        return Mesh(v, f, uv=uv, texture=texture)
    colours = None if colour_fn is None else np.clip(colour_fn(vertices, vertex_normals(vertices, faces)), 0, 1)
    return Mesh(vertices, faces, vertex_colors=colours)


def _grid_colour(grid: DensityGrid) -> ColourFn:
    """Colour from the grid's rgb, looked up just inside the surface (half a cell along −normal)."""
    from scipy.ndimage import map_coordinates

    assert grid.rgb is not None

    def colour(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        inside = points - 0.5 * grid.spacing.min() * normals
        coords = ((inside - grid.bbox_min) / grid.spacing).T
        return np.stack([map_coordinates(grid.rgb[..., c], coords, order=1, mode="nearest") for c in range(3)], axis=1)

    return colour


def write_mesh(path: str | os.PathLike[str], mesh: Mesh) -> Path:
    """Write a mesh as GLB (embedded texture), OBJ (+ .mtl and texture PNG), PLY or STL, atomically."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise InputError(f"mesh format {suffix or '(none)'} is not supported; use one of {', '.join(MESH_SUFFIXES)}")
    if len(mesh.faces) == 0:
        raise InputError("the mesh has no faces; nothing written")
    tm = mesh.to_trimesh()
    if suffix == ".obj":
        from trimesh.exchange.obj import export_obj

        text, files = export_obj(tm, include_texture=True, return_texture=True, mtl_name=f"{path.stem}.mtl")
        for name, data in files.items():  # material and texture beside the OBJ
            with atomic_path(path.parent / name) as tmp:
                tmp.write_bytes(data)
        with atomic_path(path) as tmp:
            tmp.write_text(text)
        return path
    data = tm.export(file_type=suffix[1:])
    with atomic_path(path) as tmp:
        tmp.write_bytes(data if isinstance(data, bytes) else data.encode())
    return path
