"""Synthetic scenes made of analytic solids: exact ray casting, shading, labels and surface samples.

A ``Scene`` is a list of ``SceneObject``s (each one or more primitives with one label), a
background colour for rays that hit nothing, a directional light and an optional solid
(3D) value-noise texture that gives structure from motion something to match.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.scene.rays import camera_rays, pixel_grid
from nerftwin.synthetic.primitives import Primitive


@dataclass(frozen=True)
class ColourBand:
    """Paints the points of an object with ``lo <= coordinate < hi`` in ``colour``.

    The coordinate is ``point[axis]``, or ``point · direction`` when ``direction`` (a unit (3,)
    vector) is given: a stripe at any orientation.
    """

    axis: int
    lo: float
    hi: float
    colour: tuple[float, float, float]
    direction: tuple[float, float, float] | None = None

    def covers(self, points: np.ndarray) -> np.ndarray:
        """(M,) bool: the points (M, 3) lie in the band."""
        coordinate = (
            points[:, self.axis] if self.direction is None else points @ np.asarray(self.direction, dtype=np.float64)
        )
        return (coordinate >= self.lo) & (coordinate < self.hi)


@dataclass
class SceneObject:
    """One labelled thing in a scene.

    Attributes:
        name: unique name (``red_box``, ``floor``, ``chair``, ...).
        category: what it is (``backdrop``, ``object``, ``wall``, ``floor``, ``chair``, ...).
        colour: (3,) base albedo in [0, 1].
        primitives: the solids it is made of.
        bands: colour bands painted over the base colour (e.g. a backdrop-coloured stripe).
        architectural: True for walls, floors, ceilings, doors and windows (kept by removal).
        textured: False keeps the scene's solid noise texture off this object (printed decals).
    """

    name: str
    category: str
    colour: tuple[float, float, float]
    primitives: list[Primitive]
    bands: list[ColourBand] = field(default_factory=list)
    architectural: bool = False
    textured: bool = True

    def albedo(self, points: np.ndarray) -> np.ndarray:
        """(M, 3) albedo at surface points (M, 3)."""
        out = np.broadcast_to(np.asarray(self.colour, dtype=np.float64), points.shape).copy()
        for band in self.bands:
            out[band.covers(points)] = band.colour
        return out

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounding box of all primitives."""
        boxes = np.stack([p.bounds for p in self.primitives])
        return np.array([boxes[:, 0].min(axis=0), boxes[:, 1].max(axis=0)])


class ValueNoise:
    """Smooth 3D value noise in [0, 1] from a seeded lattice (three octaves)."""

    def __init__(self, cell_size: float, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.cell_size = cell_size
        self.perm = rng.permutation(256)
        self.values = rng.uniform(size=256)

    def _hash(self, i: np.ndarray, j: np.ndarray, k: np.ndarray) -> np.ndarray:
        p = self.perm
        return self.values[p[(p[(p[i & 255] + j) & 255] + k) & 255]]

    def _octave(self, points: np.ndarray) -> np.ndarray:
        base = np.floor(points).astype(np.int64)
        f = points - base
        f = f * f * (3.0 - 2.0 * f)
        out = np.zeros(len(points))
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    w = (
                        (f[:, 0] if dx else 1 - f[:, 0])
                        * (f[:, 1] if dy else 1 - f[:, 1])
                        * (f[:, 2] if dz else 1 - f[:, 2])
                    )
                    out += w * self._hash(base[:, 0] + dx, base[:, 1] + dy, base[:, 2] + dz)
        return out

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """(M,) noise at world points (M, 3)."""
        p = points / self.cell_size
        return 0.5 * self._octave(p) + 0.3 * self._octave(2.03 * p + 17.0) + 0.2 * self._octave(4.07 * p + 41.0)


@dataclass
class Scene:
    """A synthetic scene.

    Attributes:
        name: scene kind ("tabletop", "room", "object").
        objects: labelled objects; label ``k + 1`` is ``objects[k]`` (0 = nothing hit).
        background: RGB of rays that hit nothing.
        light_direction: (3,) direction towards the light.
        ambient: ambient shading term; the diffuse term is ``1 - ambient``.
        texture_cell: cell size of the solid texture in world units; None for plain colours.
        texture_strength: relative brightness variation of the texture.
        scene_box: (2, 3) box that bounds everything a camera sees.
        metric: world units are metres.
    """

    name: str
    objects: list[SceneObject]
    background: tuple[float, float, float]
    scene_box: np.ndarray
    light_direction: tuple[float, float, float] = (0.4, -0.6, 0.7)
    ambient: float = 0.45
    texture_cell: float | None = None
    texture_strength: float = 0.35
    texture_seed: int = 0
    metric: bool = True

    def __post_init__(self) -> None:
        self._noise = ValueNoise(self.texture_cell, self.texture_seed) if self.texture_cell else None

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest hit of each ray.

        Returns:
            t (M,) (inf on a miss), label (M,) int (0 = miss, else object index + 1), normal (M, 3).
        """
        best_t = np.full(len(origins), np.inf)
        label = np.zeros(len(origins), dtype=np.int64)
        normal = np.zeros((len(origins), 3))
        for k, obj in enumerate(self.objects):
            for prim in obj.primitives:
                t, n = prim.intersect(origins, directions)
                closer = t < best_t
                best_t[closer] = t[closer]
                label[closer] = k + 1
                normal[closer] = n[closer]
        return best_t, label, normal

    def albedo(self, points: np.ndarray, label: np.ndarray) -> np.ndarray:
        """(M, 3) albedo (texture included) at surface points with their labels (label 0 → background)."""
        colour = np.broadcast_to(np.asarray(self.background, dtype=np.float64), points.shape).copy()
        for k, obj in enumerate(self.objects):
            sel = label == k + 1
            if sel.any():
                colour[sel] = obj.albedo(points[sel])
        if self._noise is not None:
            hit = np.isin(label, [k + 1 for k, obj in enumerate(self.objects) if obj.textured])
            colour[hit] *= (1.0 + self.texture_strength * (2.0 * self._noise(points[hit]) - 1.0))[:, None]
        return colour

    def shade(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Colour of each ray.

        Returns:
            rgb (M, 3) in [0, 1], t (M,), label (M,).
        """
        t, label, normal = self.cast(origins, directions)
        hit = label > 0
        points = origins + directions * np.where(hit, t, 0.0)[:, None]
        rgb = self.albedo(points, label)
        light = np.asarray(self.light_direction, dtype=np.float64)
        light /= np.linalg.norm(light)
        # Two-sided Lambert: thin panels are lit on whichever side the camera sees.
        facing = np.where(np.einsum("ij,ij->i", normal, directions)[:, None] > 0, -normal, normal)
        lambert = np.clip(facing @ light, 0.0, 1.0)
        intensity = self.ambient + (1.0 - self.ambient) * lambert
        rgb[hit] *= intensity[hit, None]
        return np.clip(rgb, 0.0, 1.0), t, label

    def render(self, cameras: Cameras, index: int, supersample: int = 2, chunk: int = 1 << 16) -> dict[str, np.ndarray]:
        """Render camera ``index``.

        Args:
            supersample: s×s jittered-grid samples per pixel for the colour (anti-aliasing).

        Returns:
            ``rgb`` (H, W, 3) float32, ``depth`` (H, W) float32 along the optical axis (inf on a miss),
            ``label`` (H, W) uint16 (0 = background), all from pixel centres except the averaged rgb.
        """
        width, height = int(cameras.width[index]), int(cameras.height[index])
        centres = pixel_grid(width, height)
        offsets = (
            np.stack(np.meshgrid(np.arange(supersample), np.arange(supersample)), -1).reshape(-1, 2) + 0.5
        ) / supersample - 0.5
        rgb = np.zeros((len(centres), 3))
        for offset in offsets:
            origins, dirs = camera_rays(cameras, index, centres + offset)
            for s in range(0, len(origins), chunk):
                rgb[s : s + chunk] += self.shade(origins[s : s + chunk], dirs[s : s + chunk])[0]
        rgb /= len(offsets)
        origins, dirs = camera_rays(cameras, index, centres, normalize=False)
        t = np.empty(len(centres))
        label = np.empty(len(centres), dtype=np.int64)
        for s in range(0, len(origins), chunk):
            t[s : s + chunk], label[s : s + chunk], _ = self.cast(origins[s : s + chunk], dirs[s : s + chunk])
        return {
            "rgb": rgb.reshape(height, width, 3).astype(np.float32),
            "depth": t.reshape(height, width).astype(np.float32),
            "label": label.reshape(height, width).astype(np.uint16),
        }

    def sample_surfaces(
        self, density: float, rng: np.random.Generator, objects: list[int] | None = None, min_points: int = 500
    ) -> dict[str, np.ndarray]:
        """Area-uniform samples of the objects' visible surfaces.

        Points inside (or on the boundary of) another primitive are dropped, so faces that touch
        the floor or each other are not counted as surface.

        Args:
            density: samples per square world unit (before dropping hidden ones).
            objects: object indices to sample (default all); the others still hide points.
            min_points: at least this many samples per object before dropping.

        Returns:
            ``xyz`` (N, 3), ``normal`` (N, 3), ``rgb`` (N, 3) unshaded albedo, ``label`` (N,) int.
        """
        chosen = range(len(self.objects)) if objects is None else objects
        all_prims = [(k, p) for k, obj in enumerate(self.objects) for p in obj.primitives]
        xyz, normals, labels = [], [], []
        for k in chosen:
            obj = self.objects[k]
            total_area = sum(p.area for p in obj.primitives)
            n_total = max(min_points, int(round(density * total_area)))
            for prim in obj.primitives:
                n = max(1, int(round(n_total * prim.area / total_area)))
                pts, nrm = prim.sample_surface(n, rng)
                hidden = np.zeros(n, dtype=bool)
                for _, other in all_prims:
                    if other is not prim:
                        hidden |= other.contains(pts, tol=1e-7)
                xyz.append(pts[~hidden])
                normals.append(nrm[~hidden])
                labels.append(np.full(int((~hidden).sum()), k + 1))
        xyz_all = np.concatenate(xyz)
        label_all = np.concatenate(labels)
        return {
            "xyz": xyz_all,
            "normal": np.concatenate(normals),
            "rgb": self.albedo(xyz_all, label_all),
            "label": label_all,
        }

    def describe(self) -> dict:
        """JSON-ready description: objects with label, name, category, colour and bounds."""
        return {
            "name": self.name,
            "metric": self.metric,
            "background": list(self.background),
            "scene_box": self.scene_box.tolist(),
            "objects": [
                {
                    "label": k + 1,
                    "name": obj.name,
                    "category": obj.category,
                    "architectural": obj.architectural,
                    "colour": list(obj.colour),
                    "bbox_min": obj.bounds[0].tolist(),
                    "bbox_max": obj.bounds[1].tolist(),
                    "primitives": [
                        {"type": type(p).__name__, **{f: _jsonable(getattr(p, f)) for f in p.__dataclass_fields__}}
                        for p in obj.primitives
                    ],  # type: ignore[attr-defined]
                    "bands": [band.__dict__ for band in obj.bands],
                }
                for k, obj in enumerate(self.objects)
            ],
        }


def _jsonable(value: object) -> object:
    if isinstance(value, tuple):
        return list(value)
    return value
