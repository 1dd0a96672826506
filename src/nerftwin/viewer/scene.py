"""Fill a viser scene from a run folder: camera frustums (with thumbnails), the sparse points, the
scene cloud, one colour and one toggle per object, the meshes and the cleaned cloud."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.errors import NerftwinError
from nerftwin.report.previews import subsample_indices
from nerftwin.report.run_folder import RunFolder
from nerftwin.viewer.config import ViewerConfig

OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0])
"""viser draws frustums looking down +z with y down (OpenCV); our cameras look down −z with y up."""
OBJECT_COLOURS = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
    ],
    dtype=np.uint8,
)
"""One colour per object (matplotlib's tab10), cycled."""


@dataclass
class SceneLayers:
    """What was added: layer (cameras, sparse points, cloud, objects, meshes, cleaned) → scene node names."""

    layers: dict[str, list[str]] = field(default_factory=dict)
    extent: float = 1.0

    def add(self, layer: str, name: str) -> None:
        self.layers.setdefault(layer, []).append(name)

    @property
    def names(self) -> list[str]:
        return [name for names in self.layers.values() for name in names]


def frustum_pose(c2w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(wxyz quaternion, position) of a camera-to-world matrix (OpenGL) for viser's OpenCV-style frustum."""
    import viser.transforms as vtf

    rotation = np.asarray(c2w, dtype=np.float64)[:3, :3] @ OPENGL_TO_OPENCV
    return vtf.SO3.from_matrix(rotation).wxyz, np.asarray(c2w, dtype=np.float64)[:3, 3]


def _thumbnail(path: Path, side: int) -> np.ndarray | None:
    from PIL import Image

    try:
        with Image.open(path) as im:
            im.draft("RGB", (side, side))
            im = im.convert("RGB")
            im.thumbnail((side, side))
            return np.asarray(im)
    except OSError:
        return None


FRUSTUM_COLOUR = (40, 90, 200)
"""Colour of the camera frustums."""


def add_camera_frustums(
    server: Any,
    cameras: Cameras,
    image_paths: list[Path],
    indices: np.ndarray,
    added: SceneLayers,
    images: list[np.ndarray | None] | None = None,
) -> np.ndarray:
    """One frustum per camera ``indices`` of ``cameras``, named ``/cameras/KKKKK_<image stem>``
    by position k in ``indices``, sized to 5 % of the cameras' spread, with ``images[k]`` shown in it when given.

    Returns:
        (len(indices), 3) the cameras' centres.
    """
    indices = np.asarray(indices, dtype=np.int64)
    centres = cameras.c2w[indices, :3, 3]
    scale = 0.05 * max(float(np.ptp(centres, axis=0).max()) if len(indices) > 1 else 1.0, 1e-3)
    for k, i in enumerate(indices):
        wxyz, position = frustum_pose(cameras.c2w[i])
        name = f"/cameras/{k:05d}_{image_paths[i].stem}"
        fov = 2.0 * np.arctan2(cameras.height[i] / 2.0, cameras.fy[i])
        server.scene.add_camera_frustum(
            name,
            fov=float(fov),
            aspect=float(cameras.width[i] / cameras.height[i]),
            scale=scale,
            image=None if images is None else images[k],
            wxyz=wxyz,
            position=position,
            color=FRUSTUM_COLOUR,
        )
        added.add("cameras", name)
    return centres


def _add_cameras(server: Any, run: RunFolder, config: ViewerConfig, added: SceneLayers) -> np.ndarray | None:
    from nerftwin.io.transforms import read_transforms

    if not run.exists("transforms.json"):
        return None
    data = read_transforms(run.path("transforms.json"))
    paths = data.image_paths
    images = [
        _thumbnail(paths[i], config.thumbnail_side)
        if config.thumbnail_side and i < config.max_thumbnails and paths[i].is_file()
        else None
        for i in range(len(data.cameras))
    ]
    return add_camera_frustums(server, data.cameras, paths, np.arange(len(data.cameras)), added, images)


def _add_cloud(
    server: Any, name: str, path: Path, config: ViewerConfig, colour: np.ndarray | None, size: float
) -> np.ndarray:
    from nerftwin.io.ply import read_ply

    cloud = read_ply(path)
    pick = subsample_indices(len(cloud), config.max_points)
    xyz = cloud.xyz[pick]
    if colour is not None:
        rgb: Any = np.broadcast_to(colour, xyz.shape).astype(np.uint8)
    elif cloud.rgb is not None:
        rgb = cloud.rgb[pick]
    else:
        rgb = (160, 160, 160)
    server.scene.add_point_cloud(name, points=xyz, colors=rgb, point_size=size)
    return xyz


def _add_glb(server: Any, name: str, path: Path) -> None:
    from nerftwin.evaluate.geometry import load_mesh

    load_mesh(path)  # refuse unreadable files with our error before sending them
    server.scene.add_glb(name, path.read_bytes())


def populate_scene(server: Any, run: RunFolder, config: ViewerConfig | None = None) -> SceneLayers:
    """Add everything viewable in ``run`` to ``server``'s scene (world frame of transforms.json, z up).

    Returns:
        The layers and node names added, and the scene extent (for point sizes and the camera).
    """
    config = config or ViewerConfig()
    added = SceneLayers()
    server.scene.set_up_direction("+z")
    centres = _add_cameras(server, run, config, added)
    reference = [p for p in ("cloud.ply", "sparse_pc.ply", "cleaned.ply") if run.exists(p)]
    extent = 1.0
    if reference:
        from nerftwin.io.ply import read_ply

        xyz = read_ply(run.path(reference[0])).xyz
        if len(xyz):
            extent = float(np.ptp(np.percentile(xyz, [2, 98], axis=0), axis=0).max()) or 1.0
    elif centres is not None and len(centres) > 1:
        extent = float(np.ptp(centres, axis=0).max())
    added.extent = extent
    size = 0.003 * extent
    for layer, name, file in (
        ("sparse points", "/sparse_pc", "sparse_pc.ply"),
        ("cloud", "/cloud", "cloud.ply"),
        ("cleaned", "/cleaned", "cleaned.ply"),
    ):
        if run.exists(file):
            _add_cloud(server, name, run.path(file), config, None, size * (2.0 if layer == "sparse points" else 1.0))
            added.add(layer, name)
    for k, path in enumerate(run.glob("objects/object_*.ply")):
        name = f"/objects/{path.stem}"
        _add_cloud(server, name, path, config, OBJECT_COLOURS[k % len(OBJECT_COLOURS)], size)
        added.add("objects", name)
    meshes = ([run.path("mesh.glb")] if run.exists("mesh.glb") else []) + run.glob("objects/object_*.glb")
    for path in meshes:
        name = f"/meshes/{path.stem}"
        try:
            _add_glb(server, name, path)
        except NerftwinError:
            continue
        added.add("meshes", name)
    return added


def add_layer_controls(server: Any, added: SceneLayers) -> dict[str, Any]:
    """GUI: one checkbox per layer and per object or mesh, toggling visibility; a point-size slider."""
    controls: dict[str, Any] = {}
    with server.gui.add_folder("Layers"):
        for layer, names in added.layers.items():
            handles = [server.scene.get_handle_by_name(n) for n in names]
            box = server.gui.add_checkbox(f"{layer} ({len(names)})" if len(names) > 1 else layer, initial_value=True)
            _bind_visibility(box, handles)
            controls[layer] = box
            if layer in ("objects", "meshes") and len(names) > 1:
                for name, handle in zip(names, handles):
                    item = server.gui.add_checkbox(f"  {name.rsplit('/', 1)[-1]}", initial_value=True)
                    _bind_visibility(item, [handle])
                    controls[name] = item
    clouds = [
        server.scene.get_handle_by_name(n)
        for layer in ("cloud", "objects", "cleaned", "sparse points")
        for n in added.layers.get(layer, [])
    ]
    if clouds:
        base = 0.003 * added.extent
        slider = server.gui.add_slider("point size", min=base / 10, max=base * 10, step=base / 10, initial_value=base)

        @slider.on_update
        def _(_event: Any) -> None:
            for handle in clouds:
                handle.point_size = slider.value

        controls["point size"] = slider
    return controls


def _bind_visibility(box: Any, handles: list[Any]) -> None:
    @box.on_update
    def _(_event: Any) -> None:
        for handle in handles:
            if handle is not None:
                handle.visible = box.value
