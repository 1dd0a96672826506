"""Uniform similarities of synthetic scenes (p -> factor * p + offset) and their true extent.

Scaling a scene, its scene box and its cameras by the same factor leaves every image unchanged
(the solid texture's cell scales too) and multiplies every depth by the factor: a scene of any
size with exact ground truth, for tests of automatic scene bounds.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.errors import InputError
from nerftwin.synthetic.primitives import Box, Cylinder, Primitive, Sphere
from nerftwin.synthetic.scene import ColourBand, Scene, SceneObject


def _offset(offset: Sequence[float] | np.ndarray | None) -> np.ndarray:
    out = np.zeros(3) if offset is None else np.asarray(offset, dtype=np.float64)
    if out.shape != (3,) or not np.isfinite(out).all():
        raise InputError(f"offset must be three finite numbers, got {offset!r}")
    return out


def _factor(factor: float) -> float:
    if not np.isfinite(factor) or factor <= 0:
        raise InputError(f"the scale factor must be a positive number, got {factor}")
    return float(factor)


def _point(p: Sequence[float], factor: float, offset: np.ndarray) -> tuple[float, float, float]:
    q = factor * np.asarray(p, dtype=np.float64) + offset
    return (float(q[0]), float(q[1]), float(q[2]))


def scale_primitive(prim: Primitive, factor: float, offset: Sequence[float] | np.ndarray | None = None) -> Primitive:
    """``prim`` mapped by p -> factor * p + offset (a box keeps its yaw and sampled faces)."""
    factor, shift = _factor(factor), _offset(offset)
    if isinstance(prim, Box):
        half = tuple(factor * float(h) for h in prim.half)
        return replace(prim, center=_point(prim.center, factor, shift), half=half)
    if isinstance(prim, Sphere):
        return replace(prim, center=_point(prim.center, factor, shift), radius=factor * prim.radius)
    if isinstance(prim, Cylinder):
        return replace(
            prim,
            center=_point(prim.center, factor, shift),
            radius=factor * prim.radius,
            half_height=factor * prim.half_height,
        )
    raise InputError(f"cannot scale a primitive of type {type(prim).__name__}; add it to scale_primitive")


def scale_band(band: ColourBand, factor: float, offset: Sequence[float] | np.ndarray | None = None) -> ColourBand:
    """The colour band that covers the mapped points of ``band``'s points."""
    factor, shift = _factor(factor), _offset(offset)
    direction = None if band.direction is None else np.asarray(band.direction, dtype=np.float64)
    along = float(shift[band.axis]) if direction is None else float(shift @ direction)
    return replace(band, lo=factor * band.lo + along, hi=factor * band.hi + along)


def scale_object(obj: SceneObject, factor: float, offset: Sequence[float] | np.ndarray | None = None) -> SceneObject:
    """``obj`` (primitives, bands and, for a decal, its image square) mapped by p -> factor * p + offset."""
    factor, shift = _factor(factor), _offset(offset)
    changes: dict[str, object] = {
        "primitives": [scale_primitive(p, factor, shift) for p in obj.primitives],
        "bands": [scale_band(b, factor, shift) for b in obj.bands],
    }
    from nerftwin.synthetic.decal import Decal

    if isinstance(obj, Decal):
        changes.update(center=_point(obj.center, factor, shift), half=factor * obj.half)
    return replace(obj, **changes)  # type: ignore[arg-type]


def scale_scene(scene: Scene, factor: float, offset: Sequence[float] | np.ndarray | None = None) -> Scene:
    """``scene`` mapped by p -> factor * p + offset: objects, scene box and texture cell.

    With ``offset`` zero, cameras mapped by ``scale_cameras`` see the same images, and depths
    times ``factor``; an offset also shifts the solid texture's pattern.
    """
    factor, shift = _factor(factor), _offset(offset)
    return replace(
        scene,
        objects=[scale_object(obj, factor, shift) for obj in scene.objects],
        scene_box=factor * np.asarray(scene.scene_box, dtype=np.float64) + shift,
        texture_cell=None if scene.texture_cell is None else factor * scene.texture_cell,
    )


def similarity_matrix(factor: float, offset: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
    """(4, 4) matrix of p -> factor * p + offset."""
    matrix = np.eye(4)
    matrix[:3, :3] *= _factor(factor)
    matrix[:3, 3] = _offset(offset)
    return matrix


def scale_cameras(cameras: Cameras, factor: float, offset: Sequence[float] | np.ndarray | None = None) -> Cameras:
    """The cameras moved with a scene mapped by p -> factor * p + offset (orientation and intrinsics kept)."""
    return cameras.transformed(similarity_matrix(factor, offset))


def scene_extent(scene: Scene, objects: Sequence[int] | None = None) -> np.ndarray:
    """(2, 3) tight box (min, max) of the scene's geometry: the union of its objects' bounds.

    Args:
        objects: object indices to include (default all; the background colour is no geometry).
    """
    chosen = range(len(scene.objects)) if objects is None else objects
    boxes = [scene.objects[k].bounds for k in chosen]
    if not boxes:
        raise InputError("scene_extent needs at least one object")
    stacked = np.stack(boxes)
    return np.array([stacked[:, 0].min(axis=0), stacked[:, 1].max(axis=0)])
