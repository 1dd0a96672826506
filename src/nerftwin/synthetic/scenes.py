"""The built-in synthetic scenes and their camera paths.

- ``tabletop``: four distinct objects on a green-screen floor and back wall (000's capture), one
  of them (``blue_cylinder``) with a backdrop-green stripe; metres; an orbit.
- ``room``: a 4 × 3 × 2.5 m room (walls, floor, ceiling, a door, a window) with a table, a chair,
  a lamp and a shelf (001); ``room_empty`` is the same room emptied; a walk-through looking outwards.
- ``object``: one elongated part (a bar with ball ends) alone on a white backdrop, for robot and
  product digitization (002, 003); its long axis is ``OBJECT_AXIS``; an orbit over the sphere.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from nerftwin.cameras import Cameras, focal_from_fov, look_at
from nerftwin.errors import InputError
from nerftwin.synthetic.primitives import Box, Cylinder, Sphere
from nerftwin.synthetic.scene import ColourBand, Scene, SceneObject

SCENES = ("tabletop", "room", "room_empty", "object")
BACKDROP_GREEN = (0.24, 0.66, 0.42)
BACKDROPS: dict[str, tuple[float, float, float]] = {
    "green": BACKDROP_GREEN,
    "white": (0.93, 0.93, 0.91),
    "grey": (0.50, 0.50, 0.52),
    "black": (0.05, 0.05, 0.055),
}
"""Backdrop albedos by name: a green screen, a white sweep or turntable, a grey card, black velvet."""
BRACKET_COPPER = (0.72, 0.45, 0.20)
"""The tabletop bracket's colour on a hueless backdrop, where its grey would be the backdrop's."""
OBJECT_YAW = np.deg2rad(30.0)
OBJECT_AXIS = np.array([np.cos(OBJECT_YAW), np.sin(OBJECT_YAW), 0.0])
"""Unit long axis of the ``object`` scene's part."""


@dataclass(frozen=True)
class CameraPath:
    """How a scene is filmed: field of view and a pose generator."""

    fov_deg: float
    kind: str  # "orbit" or "walkthrough"
    center: tuple[float, float, float]
    radius: float
    elevation_deg: tuple[float, float]


MARKER_CENTER = (-0.03, 0.12, 0.0)
"""Where ``tabletop_scene(marker=...)`` lays its ArUco marker on the floor (clear of the objects)."""


def repaint_backdrop(scene: Scene, colour: tuple[float, float, float]) -> Scene:
    """The scene with its backdrop, and every band painted in the backdrop's colour, in ``colour``."""
    old = next(obj.colour for obj in scene.objects if obj.category == "backdrop")
    objects = []
    for obj in scene.objects:
        bands = [replace(b, colour=colour) if tuple(b.colour) == tuple(old) else b for b in obj.bands]
        objects.append(replace(obj, colour=colour if obj.category == "backdrop" else obj.colour, bands=bands))
    return replace(scene, objects=objects)


def tabletop_scene(
    texture: bool = False, marker: float | None = None, marker_id: int = 0, backdrop: str = "green"
) -> Scene:
    """Objects on a green screen (metres). Label order: floor, wall, red_box, blue_cylinder, yellow_sphere,
    grey_bracket.

    Args:
        marker: edge in metres of an ArUco marker (DICT_4X4_50, id ``marker_id``) laid on the floor
            at ``MARKER_CENTER``, appended as a last object "marker"; None (default) for none.
        backdrop: a key of ``BACKDROPS``: the floor, the wall and the cylinder's stripe take its
            colour; on white, grey and black the bracket is copper (``BRACKET_COPPER``) instead of grey.
    """
    if backdrop not in BACKDROPS:
        raise InputError(f"backdrop must be one of {', '.join(BACKDROPS)}, got {backdrop!r}")
    green = BACKDROP_GREEN
    objects = [
        SceneObject("floor", "backdrop", green, [Box((0.0, 0.0, -0.01), (0.6, 0.6, 0.01), faces=("+z",))]),
        SceneObject("wall", "backdrop", green, [Box((0.0, 0.61, 0.3), (0.6, 0.01, 0.3), faces=("-y",))]),
        SceneObject(
            "red_box",
            "object",
            (0.80, 0.16, 0.12),
            [Box((-0.12, -0.05, 0.04), (0.04, 0.03, 0.04), yaw=np.deg2rad(20.0))],
        ),
        SceneObject(
            "blue_cylinder",
            "object",
            (0.15, 0.25, 0.80),
            [Cylinder((0.10, 0.05, 0.06), 0.035, 0.06)],
            bands=[ColourBand(axis=2, lo=0.05, hi=0.07, colour=green)],
        ),
        SceneObject("yellow_sphere", "object", (0.90, 0.78, 0.15), [Sphere((0.02, -0.15, 0.04), 0.04)]),
        SceneObject(
            "grey_bracket",
            "object",
            (0.58, 0.58, 0.62),
            [Box((0.14, -0.14, 0.01), (0.05, 0.025, 0.01)), Box((0.175, -0.14, 0.05), (0.015, 0.025, 0.03))],
        ),
    ]
    if marker is not None:
        from nerftwin.synthetic.decal import aruco_decal

        objects.append(aruco_decal(marker, MARKER_CENTER, marker_id=marker_id))
    box = np.array([[-0.6, -0.6, -0.02], [0.6, 0.62, 0.6]])
    scene = Scene(
        "tabletop", objects, background=(0.82, 0.82, 0.84), scene_box=box, texture_cell=0.02 if texture else None
    )
    if backdrop == "green":
        return scene
    scene = repaint_backdrop(scene, BACKDROPS[backdrop])
    return replace(
        scene,
        objects=[replace(obj, colour=BRACKET_COPPER) if obj.name == "grey_bracket" else obj for obj in scene.objects],
    )


def room_scene(texture: bool = False, furnished: bool = True) -> Scene:
    """A room 4 × 3 × 2.5 m (interior x ∈ [−2, 2], y ∈ [−1.5, 1.5], z ∈ [0, 2.5])."""
    wall, t = (0.86, 0.82, 0.72), 0.05
    arch = [
        SceneObject(
            "floor",
            "floor",
            (0.52, 0.44, 0.36),
            [Box((0.0, 0.0, -t), (2.0 + 2 * t, 1.5 + 2 * t, t), faces=("+z",))],
            architectural=True,
        ),
        SceneObject(
            "ceiling",
            "ceiling",
            (0.95, 0.95, 0.95),
            [Box((0.0, 0.0, 2.5 + t), (2.0 + 2 * t, 1.5 + 2 * t, t), faces=("-z",))],
            architectural=True,
        ),
        SceneObject(
            "walls",
            "wall",
            wall,
            [
                Box((-2.0 - t, 0.0, 1.25), (t, 1.5, 1.25), faces=("+x",)),
                Box((2.0 + t, 0.0, 1.25), (t, 1.5, 1.25), faces=("-x",)),
                Box((0.0, -1.5 - t, 1.25), (2.0, t, 1.25), faces=("+y",)),
                Box((0.0, 1.5 + t, 1.25), (2.0, t, 1.25), faces=("-y",)),
            ],
            architectural=True,
        ),
        SceneObject(
            "door",
            "door",
            (0.45, 0.29, 0.15),
            [Box((-1.99, -0.05, 1.0), (0.01, 0.45, 1.0), faces=("+x",))],
            architectural=True,
        ),
        SceneObject(
            "window",
            "window",
            (0.60, 0.76, 0.92),
            [Box((0.9, 1.49, 1.4), (0.6, 0.01, 0.5), faces=("-y",))],
            architectural=True,
        ),
    ]
    furniture: list[SceneObject] = []
    if furnished:
        legs = [Box((1.2 + sx * 0.45, -0.6 + sy * 0.3, 0.36), (0.025, 0.025, 0.36)) for sx in (-1, 1) for sy in (-1, 1)]
        furniture.append(
            SceneObject("table", "table", (0.62, 0.22, 0.14), [Box((1.2, -0.6, 0.74), (0.5, 0.35, 0.02)), *legs])
        )
        chair_legs = [
            Box((0.45 + sx * 0.18, -0.75 + sy * 0.18, 0.21), (0.02, 0.02, 0.21)) for sx in (-1, 1) for sy in (-1, 1)
        ]
        furniture.append(
            SceneObject(
                "chair",
                "chair",
                (0.20, 0.30, 0.72),
                [
                    Box((0.45, -0.75, 0.445), (0.22, 0.22, 0.025)),
                    Box((0.45, -0.95, 0.77), (0.22, 0.02, 0.3)),
                    *chair_legs,
                ],
            )
        )
        furniture.append(
            SceneObject(
                "lamp",
                "lamp",
                (0.92, 0.86, 0.30),
                [
                    Cylinder((-1.5, 1.05, 0.02), 0.15, 0.02),
                    Cylinder((-1.5, 1.05, 0.77), 0.02, 0.73),
                    Cylinder((-1.5, 1.05, 1.62), 0.2, 0.12),
                ],
            )
        )
        sides = [Box((x, -1.33, 0.9), (0.02, 0.15, 0.9)) for x in (-1.22, -0.38)]
        boards = [Box((-0.8, -1.33, z), (0.4, 0.15, 0.015)) for z in (0.1, 0.6, 1.2, 1.785)]
        furniture.append(SceneObject("shelf", "shelf", (0.50, 0.30, 0.60), [*sides, *boards]))
    box = np.array([[-2.1, -1.6, -0.1], [2.1, 1.6, 2.6]])
    return Scene(
        "room",
        arch + furniture,
        background=(0.0, 0.0, 0.0),
        scene_box=box,
        light_direction=(0.3, 0.2, 0.9),
        ambient=0.55,
        texture_cell=0.12 if texture else None,
    )


def object_scene(texture: bool = False) -> Scene:
    """An elongated part along ``OBJECT_AXIS``: a bar 0.4 m long with two ball ends, centred on the origin."""
    ends = [Sphere(tuple(float(v) for v in s * 0.2 * OBJECT_AXIS), 0.045) for s in (-1.0, 1.0)]
    objects = [
        SceneObject(
            "bar", "object", (0.90, 0.45, 0.10), [Box((0.0, 0.0, 0.0), (0.2, 0.03, 0.03), yaw=float(OBJECT_YAW))]
        ),
        SceneObject("ball_ends", "object", (0.35, 0.20, 0.75), ends),
    ]
    box = np.array([[-0.3, -0.3, -0.3], [0.3, 0.3, 0.3]])
    return Scene("object", objects, background=(1.0, 1.0, 1.0), scene_box=box, texture_cell=0.02 if texture else None)


def build_scene(name: str, texture: bool = False, marker: float | None = None, backdrop: str = "green") -> Scene:
    """The scene called ``name`` (one of ``SCENES``); ``marker`` (metres) adds an ArUco marker and
    ``backdrop`` (a key of ``BACKDROPS``) colours its backdrop (tabletop only)."""
    if marker is not None and name != "tabletop":
        raise InputError(f"only the tabletop scene can carry an ArUco marker, not {name!r}")
    if backdrop != "green" and name != "tabletop":
        raise InputError(f"only the tabletop scene takes another backdrop colour, not {name!r}")
    if name == "tabletop":
        return tabletop_scene(texture, marker=marker, backdrop=backdrop)
    if name == "room":
        return room_scene(texture)
    if name == "room_empty":
        return room_scene(texture, furnished=False)
    if name == "object":
        return object_scene(texture)
    raise InputError(f"unknown synthetic scene {name!r}; choose one of {', '.join(SCENES)}")


CAMERA_PATHS = {
    "tabletop": CameraPath(
        fov_deg=50.0, kind="orbit", center=(0.02, -0.03, 0.04), radius=0.5, elevation_deg=(22.0, 48.0)
    ),
    "room": CameraPath(
        fov_deg=75.0, kind="walkthrough", center=(0.0, 0.0, 1.45), radius=0.5, elevation_deg=(-28.0, -8.0)
    ),
    "room_empty": CameraPath(
        fov_deg=75.0, kind="walkthrough", center=(0.0, 0.0, 1.45), radius=0.5, elevation_deg=(-28.0, -8.0)
    ),
    "object": CameraPath(fov_deg=40.0, kind="orbit", center=(0.0, 0.0, 0.0), radius=1.0, elevation_deg=(-35.0, 60.0)),
}


def camera_path(name: str, n_views: int, size: int) -> Cameras:
    """``n_views`` square ``size``-pixel cameras along the scene's path, in filming order.

    An orbit circles the centre once while the elevation swings between its bounds twice; a
    walk-through moves on a circle and looks outwards, sweeping the pitch the same way.
    """
    if n_views < 1:
        raise InputError(f"the number of views must be at least 1, got {n_views}")
    if size < 8:
        raise InputError(f"the image size must be at least 8 pixels, got {size}")
    if name not in CAMERA_PATHS:
        raise InputError(f"unknown synthetic scene {name!r}; choose one of {', '.join(SCENES)}")
    path = CAMERA_PATHS[name]
    focal = focal_from_fov(np.deg2rad(path.fov_deg), size)
    center = np.asarray(path.center)
    lo, hi = np.deg2rad(path.elevation_deg[0]), np.deg2rad(path.elevation_deg[1])
    poses = []
    for i in range(n_views):
        phase = i / n_views
        azimuth = 2.0 * np.pi * phase
        elevation = lo + (hi - lo) * 0.5 * (1.0 - np.cos(4.0 * np.pi * phase))
        if path.kind == "orbit":
            eye = center + path.radius * np.array(
                [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
            )
            poses.append(look_at(eye, center))
        else:
            eye = center + path.radius * np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
            heading = azimuth + 0.35 * np.sin(6.0 * np.pi * phase)
            forward = np.array(
                [np.cos(elevation) * np.cos(heading), np.cos(elevation) * np.sin(heading), np.sin(elevation)]
            )
            poses.append(look_at(eye, eye + forward))
    return Cameras(np.stack(poses), focal, focal, size / 2.0, size / 2.0, size, size)
