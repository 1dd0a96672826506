"""Small offscreen preview pictures for the report (matplotlib ``Figure``, no pyplot state):
camera frustums with the sparse points, a coloured point cloud, a shaded mesh."""

from __future__ import annotations

from typing import Any

import numpy as np

from nerftwin.cameras import Cameras

MAX_CLOUD_POINTS = 12_000
MAX_MESH_FACES = 5_000
_LIGHT = np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])


def frustum_corners(cameras: Cameras, depth: float) -> np.ndarray:
    """World positions of the image corners of every camera on its plane at ``depth`` (pinhole).

    Returns:
        (N, 4, 3) corners in the order (0, 0), (w, 0), (w, h), (0, h) in pixels.
    """
    u = np.stack(
        [np.zeros_like(cameras.width), cameras.width, cameras.width, np.zeros_like(cameras.width)], axis=1
    ).astype(np.float64)
    v = np.stack(
        [np.zeros_like(cameras.height), np.zeros_like(cameras.height), cameras.height, cameras.height], axis=1
    ).astype(np.float64)
    x = (u - cameras.cx[:, None]) / cameras.fx[:, None] * depth
    y = -(v - cameras.cy[:, None]) / cameras.fy[:, None] * depth  # OpenGL: y up, looking down -z
    local = np.stack([x, y, np.full_like(x, -depth)], axis=-1)
    return np.einsum("nij,nkj->nki", cameras.c2w[:, :3, :3], local) + cameras.c2w[:, None, :3, 3]


def frustum_segments(cameras: Cameras, depth: float) -> np.ndarray:
    """Line segments that draw every camera's frustum: centre to each image corner, then the image rectangle.

    Returns:
        (N, 8, 2, 3) segment end points, world frame.
    """
    corners = frustum_corners(cameras, depth)
    centres = np.broadcast_to(cameras.c2w[:, None, :3, 3], corners.shape)
    rays = np.stack([centres, corners], axis=2)
    edges = np.stack([corners, np.roll(corners, -1, axis=1)], axis=2)
    return np.concatenate([rays, edges], axis=1)


def frustum_depth(cameras: Cameras, points: np.ndarray | None = None) -> float:
    """How deep to draw the frustums: 6 % of the extent of the camera centres and ``points`` (M, 3)."""
    centres = cameras.c2w[:, :3, 3]
    extent = centres if points is None or len(points) == 0 else np.concatenate([centres, points])
    spread = float(np.ptp(extent, axis=0).max()) if len(extent) > 1 else 1.0
    return 0.06 * max(spread, 1e-6)


def _equal_axes(ax: Any, points: np.ndarray) -> None:
    lo, hi = points.min(axis=0), points.max(axis=0)
    mid, half = (lo + hi) / 2, float((hi - lo).max()) / 2 * 1.05 + 1e-9
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))


def subsample_indices(n: int, limit: int, seed: int = 0) -> np.ndarray:
    """(min(n, limit),) sorted indices of a random subset of ``n`` items (all of them when ``n <= limit``)."""
    if n <= limit:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=limit, replace=False))


def plot_cameras(
    cameras: Cameras,
    test: np.ndarray | None = None,
    points: np.ndarray | None = None,
    colours: np.ndarray | None = None,
    flagged: np.ndarray | None = None,
) -> Any:
    """Camera frustums (training blue, held-out orange, flagged by the pose verification red) with the sparse points,
    in 3D and from above.

    Args:
        cameras: N cameras (camera-to-world, OpenGL).
        test: indices of held-out cameras, or None.
        points: (M, 3) sparse points in the same world frame, or None.
        colours: (M, 3) uint8 colours of those points, or None.
        flagged: indices of cameras a verification check flagged (drawn red), or None.
    """
    from matplotlib.figure import Figure

    centres = cameras.c2w[:, :3, 3]
    extent_pts = centres if points is None or len(points) == 0 else np.concatenate([centres, points])
    corners = frustum_corners(cameras, frustum_depth(cameras, points))
    held = np.zeros(len(cameras), dtype=bool)
    if test is not None and len(test):
        held[np.asarray(test, dtype=np.int64)] = True
    bad = np.zeros(len(cameras), dtype=bool)
    if flagged is not None and len(flagged):
        bad[np.asarray(flagged, dtype=np.int64)] = True
    fig = Figure(figsize=(11, 5.2))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    if points is not None and len(points):
        pick = subsample_indices(len(points), MAX_CLOUD_POINTS)
        c = (colours[pick] / 255.0) if colours is not None else "0.6"
        ax3.scatter(*points[pick].T, s=0.6, c=c, alpha=0.7, depthshade=False, rasterized=True)
        ax2.scatter(points[pick, 0], points[pick, 1], s=0.6, c=c, alpha=0.7, rasterized=True)
    for i in range(len(cameras)):
        colour = "tab:red" if bad[i] else "tab:orange" if held[i] else "tab:blue"
        quad = np.concatenate([corners[i], corners[i][:1]])
        ax3.plot(*quad.T, color=colour, lw=0.7)
        for corner in corners[i]:
            ax3.plot(*np.stack([centres[i], corner]).T, color=colour, lw=0.5)
        fan = np.stack(
            [
                corners[i][0],
                centres[i],
                corners[i][1],
                corners[i][2],
                centres[i],
                corners[i][3],
                corners[i][0],
                corners[i][1],
            ]
        )
        ax2.plot(fan[:, 0], fan[:, 1], color=colour, lw=0.6, alpha=0.8)
    ax2.plot(centres[:, 0], centres[:, 1], "-", color="0.75", lw=0.6, zorder=0)
    ax2.scatter(
        centres[~held, 0],
        centres[~held, 1],
        s=9,
        color="tab:blue",
        label=f"training cameras ({int((~held).sum())})",
        zorder=3,
    )
    if held.any():
        ax2.scatter(
            centres[held, 0],
            centres[held, 1],
            s=12,
            color="tab:orange",
            label=f"held-out cameras ({int(held.sum())})",
            zorder=3,
        )
    if bad.any():
        ax2.scatter(
            centres[bad, 0],
            centres[bad, 1],
            s=22,
            color="tab:red",
            marker="x",
            label=f"flagged by verification ({int(bad.sum())})",
            zorder=4,
        )
    if points is not None and len(points):
        ax2.scatter([], [], s=4, color="0.6", label=f"sparse points ({len(points):,})")
    _equal_axes(ax3, np.concatenate([extent_pts, corners.reshape(-1, 3)]))
    ax3.set_xlabel("x")
    ax3.set_ylabel("y")
    ax3.set_zlabel("z")
    ax3.set_title("cameras (3D)", fontsize=10)
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_xlabel("x")
    ax2.set_ylabel("y")
    ax2.set_title("top view (x, y)", fontsize=10)
    ax2.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def plot_cloud(xyz: np.ndarray, rgb: np.ndarray | None, title: str, size: float = 3.2) -> Any:
    """A coloured 3D scatter of a point cloud (at most ``MAX_CLOUD_POINTS`` drawn).

    Args:
        xyz: (N, 3) positions, N ≥ 1.
        rgb: (N, 3) uint8 colours, or None (grey).
    """
    from matplotlib.figure import Figure

    pick = subsample_indices(len(xyz), MAX_CLOUD_POINTS)
    fig = Figure(figsize=(size, size))
    ax = fig.add_subplot(projection="3d")
    c = rgb[pick] / 255.0 if rgb is not None else "0.4"
    ax.scatter(*xyz[pick].T, s=1.5 if len(pick) < 3000 else 0.6, c=c, depthshade=False, rasterized=True)
    _equal_axes(ax, xyz[pick])
    ax.view_init(elev=28, azim=-60)
    _quiet_axes(ax)
    ax.set_title(title, fontsize=9)
    return fig


def mesh_face_colours(mesh: Any) -> np.ndarray:
    """(F, 3) float colours in [0, 1] of a trimesh mesh: its vertex / face colours (textures sampled), else grey."""
    visual = mesh.visual
    try:
        if visual.kind == "texture":
            visual = visual.to_color()
        if visual.kind == "vertex":
            vc = np.asarray(visual.vertex_colors)[:, :3].astype(np.float64) / 255.0
            return vc[np.asarray(mesh.faces)].mean(axis=1)
        if visual.kind == "face":
            return np.asarray(visual.face_colors)[:, :3].astype(np.float64) / 255.0
    except (AttributeError, ValueError, IndexError):  # an odd material: fall back to grey
        pass
    return np.full((len(mesh.faces), 3), 0.72)


def decimated_mesh(
    vertices: np.ndarray, faces: np.ndarray, face_colours: np.ndarray, max_faces: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A mesh decimated to about ``max_faces`` faces (unchanged when it has no more), its faces' colours carried over.

    Args:
        vertices: (V, 3) positions; faces: (F, 3) vertex indices; face_colours: (F, 3) colours.

    Returns:
        (V', 3) float64 vertices, (F', 3) int64 faces, (F', 3) colours: each kept face takes the colour of the
        nearest original face (by centroid).
    """
    from scipy.spatial import cKDTree

    from nerftwin.export.mesh import decimate

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) <= max_faces:
        return vertices, faces, face_colours
    v, f = decimate(vertices, faces, max_faces)
    _, nearest = cKDTree(vertices[faces].mean(axis=1)).query(v[f].mean(axis=1))
    return v, f, face_colours[nearest]


def plot_mesh(vertices: np.ndarray, faces: np.ndarray, face_colours: np.ndarray, title: str, size: float = 3.2) -> Any:
    """A Lambert-shaded preview of a triangle mesh, decimated to about ``MAX_MESH_FACES`` faces.

    Args:
        vertices: (V, 3) float positions.
        faces: (F, 3) int vertex indices, F ≥ 1.
        face_colours: (F, 3) float colours in [0, 1].
    """
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    v, f, colours = decimated_mesh(vertices, faces, face_colours, MAX_MESH_FACES)
    tri = v[f]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
    shade = 0.35 + 0.65 * np.abs(normals @ _LIGHT)
    fig = Figure(figsize=(size, size))
    ax = fig.add_subplot(projection="3d")
    ax.add_collection3d(
        Poly3DCollection(tri, facecolors=np.clip(colours * shade[:, None], 0, 1), edgecolors="none", linewidths=0)
    )
    _equal_axes(ax, tri.reshape(-1, 3))
    ax.view_init(elev=28, azim=-60)
    _quiet_axes(ax)
    ax.set_title(title, fontsize=9)
    return fig


def _quiet_axes(ax: Any) -> None:
    """Small ticks, no axis labels: a preview shows shape and scale, not a chart."""
    ax.tick_params(labelsize=6, pad=0)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(_locator())


def _locator() -> Any:
    from matplotlib.ticker import MaxNLocator

    return MaxNLocator(3)
