"""Exports straight from a trained run's checkpoint: the density grid, field colours, cloud and mesh.

The CLI (`nerftwin export ...`) and the pipeline (`nerftwin run`) both call these, so a run folder's
exports are the same whichever way they were made. Everything returned is in the world frame of
the data set's transforms.json.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.errors import InputError
from nerftwin.export.grid import GridConfig, sample_grid
from nerftwin.export.mesh import FaceFilter, Mesh, MeshConfig, finish_mesh, mesh_from_grid
from nerftwin.export.pointcloud import CloudConfig, cloud_from_views, estimate_normals, obb_mask
from nerftwin.io.grid import DensityGrid
from nerftwin.io.ply import PointCloud
from nerftwin.train.checkpoint import Checkpoint

Progress = Callable[[int, int], None]
CHUNK = 65536


def check_box(lo: np.ndarray, hi: np.ndarray, scene_box: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate a world box (lo, hi: (3,)) against the scene box (2, 3); returns it as float arrays.

    Raises:
        InputError: min not below max on some axis, or the box lies wholly outside the scene box.
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if not (lo < hi).all():
        raise InputError(f"--bbox min {lo.tolist()} must be below max {hi.tolist()} on every axis")
    if (hi <= scene_box[0]).any() or (lo >= scene_box[1]).any():
        raise InputError(
            f"--bbox {lo.tolist()}..{hi.tolist()} lies outside the scene box "
            f"{scene_box[0].tolist()}..{scene_box[1].tolist()}"
        )
    return lo, hi


def field_colour(ckpt: Checkpoint) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """Colour function (points (N, 3), outward normals (N, 3)) → rgb (N, 3) of the field, seen from outside."""
    import torch

    def colour(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        out = []
        with torch.no_grad():
            for s in range(0, len(points), CHUNK):
                x = torch.as_tensor(
                    ckpt.frame.points_to_model(points[s : s + CHUNK]), dtype=torch.float32, device=ckpt.device
                )
                d = torch.as_tensor(-normals[s : s + CHUNK], dtype=torch.float32, device=ckpt.device)
                d = torch.nn.functional.normalize(d, dim=1)
                out.append(ckpt.model.field(x, d)[0].cpu().numpy())
        return np.concatenate(out) if out else np.zeros((0, 3))

    return colour


def field_grid(
    ckpt: Checkpoint,
    box: tuple[np.ndarray, np.ndarray] | None,
    config: GridConfig = GridConfig(),
    with_rgb: bool = False,
    on_chunk: Progress | None = None,
) -> DensityGrid:
    """The field's world density (and optionally colour seen from above) on a grid over ``box`` (default: scene box)."""
    lo, hi = check_box(*(box if box is not None else ckpt.frame.scene_box_world), ckpt.frame.scene_box_world)
    rgb_fn = None
    if with_rgb:
        colour = field_colour(ckpt)
        rgb_fn = lambda p: colour(p, np.tile([0.0, 0.0, 1.0], (len(p), 1)))  # noqa: E731
    return sample_grid(ckpt.density_world, lo, hi, config, rgb_fn=rgb_fn, on_chunk=on_chunk)


def split_indices(ckpt: Checkpoint, split: str) -> np.ndarray:
    """Camera indices of a split (train, val, test) or of all cameras ("all")."""
    if split == "all":
        return np.arange(len(ckpt.cameras))
    if split in ckpt.splits and len(ckpt.splits[split]):
        return np.asarray(ckpt.splits[split])
    raise InputError(f"--split must be train, val, test or all (and not empty), got {split!r}")


def export_cloud(
    ckpt: Checkpoint,
    config: CloudConfig = CloudConfig(),
    split: str = "train",
    downscale: int = 1,
    box: tuple[np.ndarray, np.ndarray] | None = None,
    obb: list[float] | None = None,
    normals: bool = False,
    on_view: Progress | None = None,
    supersample: int = 1,
) -> tuple[PointCloud, dict]:
    """Back-project rendered median depth of a split's cameras into a coloured world cloud.

    Args:
        downscale: render the views this many times smaller (fewer points).
        supersample: render the views this many times larger (supersample² rays a pixel, at
            sub-pixel centres): more candidate points from small images.
        box: axis-aligned crop (min (3,), max (3,)) in world units, or None.
        obb: oriented crop cx, cy, cz, roll, pitch, yaw (degrees), sx, sy, sz (full sizes), or None.
    Returns:
        The cloud and counts {"accumulated", "sampled", "kept"}.
    """
    from nerftwin.render.renderer import render_pixels

    indices = split_indices(ckpt, split)
    if downscale < 1:
        raise InputError(f"--downscale must be at least 1, got {downscale}")
    if supersample < 1:
        raise InputError(f"--supersample must be at least 1, got {supersample}")
    if box is not None:
        box = check_box(box[0], box[1], ckpt.frame.scene_box_world)
    if ckpt.frame.contraction == "none" and config.face_inset > 0:  # the world beyond the box is painted on its faces
        scene = ckpt.frame.scene_box_world
        inset = config.face_inset * float((scene[1] - scene[0]).max())
        lo, hi = scene[0] + inset, scene[1] - inset
        box = (lo, hi) if box is None else (np.maximum(box[0], lo), np.minimum(box[1], hi))
        if not (box[0] < box[1]).all():
            raise InputError(
                f"--bbox lies within {inset:.3g} of the scene box's faces, which are left out (face_inset)"
            )
    keep_fn = None
    if obb is not None:
        if len(obb) != 9:
            raise InputError(f"--obb takes 9 numbers (centre, roll pitch yaw, size), got {len(obb)}")
        keep_fn = lambda xyz: obb_mask(xyz, obb[0:3], obb[3:6], obb[6:9])  # noqa: E731
    cameras = ckpt.cameras.scaled(supersample / downscale)
    background = ckpt.render_background()
    cloud, eyes, counts = cloud_from_views(
        lambda i, pixels: render_pixels(ckpt.model, ckpt.frame, cameras, i, background, pixels),
        cameras,
        indices,
        config,
        box,
        keep_fn,
        on_view=on_view,
    )
    if normals:
        cloud.normals = estimate_normals(cloud.xyz.astype(np.float64), eyes.astype(np.float64)).astype(np.float32)
    return cloud, counts


def rendered_distances(
    ckpt: Checkpoint, cameras: Cameras, min_accumulation: float = 0.5
) -> Callable[[int], np.ndarray]:
    """Frame index → (H, W) rendered median distance along each pixel's ray (world units; inf where
    the accumulation is below ``min_accumulation``), for ``cameras`` at their resolution."""
    from nerftwin.render.renderer import render_camera

    background = ckpt.render_background()

    def distances(i: int) -> np.ndarray:
        out = render_camera(ckpt.model, ckpt.frame, cameras, i, background)
        return np.where(out["accumulation"] >= min_accumulation, out["depth_median"], np.inf)

    return distances


SEEN_MAX_SIDE = 256
"""``seen_faces`` renders the views at most this many pixels on their longer side."""


def seen_faces(
    ckpt: Checkpoint,
    vertices: np.ndarray,
    faces: np.ndarray,
    tolerance: float = 0.01,
    split: str = "train",
    on_view: Progress | None = None,
) -> np.ndarray:
    """(F,) True for faces whose three vertices some camera of ``split`` sees.

    A vertex (world, (V, 3)) is seen by a camera when it projects into the image and its distance
    to the camera agrees with the rendered median distance there within ``tolerance`` × distance
    plus half a pixel footprint (the nearest pixel's centre is up to half a pixel away). Views are
    rendered at most ``SEEN_MAX_SIDE`` pixels wide.
    """
    from nerftwin.scene.rays import seen_on_distance_map

    vertices = np.asarray(vertices, dtype=np.float64)
    indices = split_indices(ckpt, split)
    longest = float(max(ckpt.cameras.width.max(), ckpt.cameras.height.max()))
    cameras = ckpt.cameras.scaled(min(1.0, SEEN_MAX_SIDE / longest))
    distances = rendered_distances(ckpt, cameras)
    seen = np.zeros(len(vertices), dtype=bool)
    for n, i in enumerate(indices):
        unseen = np.flatnonzero(~seen)
        hit, _, _ = seen_on_distance_map(cameras, int(i), vertices[unseen], distances(int(i)), tolerance, pixels=0.5)
        seen[unseen[hit]] = True
        if on_view is not None:
            on_view(n + 1, len(indices))
    return seen[np.asarray(faces)].all(axis=1)


def export_mesh(
    ckpt: Checkpoint,
    config: MeshConfig = MeshConfig(),
    box: tuple[np.ndarray, np.ndarray] | None = None,
    on_chunk: Progress | None = None,
) -> tuple[Mesh, float]:
    """Marching cubes on the field's density over ``box`` (default: scene box), coloured by the field;
    or, with ``config.method == "poisson"``, Poisson on the exported cloud (with normals) cropped to the box.

    Returns:
        The mesh (world units) and the iso-level used (NaN for Poisson, which has none).
    """
    if config.method == "poisson":
        from nerftwin.export.poisson import open3d_module, poisson_mesh

        open3d_module()  # fail before rendering when Open3D is missing
        lo, hi = check_box(*(box if box is not None else ckpt.frame.scene_box_world), ckpt.frame.scene_box_world)
        cloud, _ = export_cloud(ckpt, CloudConfig(), box=(lo, hi), normals=True)
        vertices, faces = poisson_mesh(
            cloud.xyz.astype(np.float64),
            cloud.normals.astype(np.float64),
            config.poisson_depth,
            config.poisson_trim,
            (lo, hi),
        )
        return finish_mesh(vertices, faces, config, field_colour(ckpt), mesh_face_filter(ckpt, config)), float("nan")
    grid = field_grid(ckpt, box, GridConfig(resolution=config.resolution), on_chunk=on_chunk)
    return mesh_from_grid(grid, config, colour_fn=field_colour(ckpt), face_filter=mesh_face_filter(ckpt, config))


def mesh_face_filter(ckpt: Checkpoint, config: MeshConfig) -> FaceFilter | None:
    """The face filter ``config`` asks for (``seen_faces`` with ``seen_only``), or None."""
    if not config.seen_only:
        return None
    return lambda vertices, faces: seen_faces(ckpt, vertices, faces, config.seen_tolerance)
