"""Analytic solids for synthetic scenes: exact ray intersection, inside test and area-uniform
surface sampling. All arrays are float64 in world units (metres)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

EPS_T = 1e-9


class Primitive(Protocol):
    """What a solid answers."""

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First hit in front of each ray: t (M,) (inf on a miss) and outward normals (M, 3)."""
        ...

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """(M,) bool: the point is inside the solid or within ``tol`` of its surface."""
        ...

    def sample_surface(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """n area-uniform points on the sampled faces and their outward normals, both (n, 3)."""
        ...

    @property
    def area(self) -> float:
        """Area of the sampled faces."""
        ...

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounding box (min, max)."""
        ...


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


_FACES = ("-x", "+x", "-y", "+y", "-z", "+z")


@dataclass(frozen=True)
class Box:
    """A box of half-size ``half`` centred at ``center``, turned by ``yaw`` radians about z.

    ``faces`` limits which faces ``sample_surface`` samples (e.g. only "+z" of a floor slab);
    rendering always uses the whole box.
    """

    center: tuple[float, float, float]
    half: tuple[float, float, float]
    yaw: float = 0.0
    faces: tuple[str, ...] = _FACES

    def _local(self, points: np.ndarray) -> np.ndarray:
        return (points - np.asarray(self.center)) @ _rot_z(self.yaw)

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rot = _rot_z(self.yaw)
        o = self._local(origins)
        d = directions @ rot
        h = np.asarray(self.half)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t1 = (-h - o) * inv
            t2 = (h - o) * inv
        t1 = np.where(np.isnan(t1), -np.inf, t1)
        t2 = np.where(np.isnan(t2), np.inf, t2)
        near = np.minimum(t1, t2)
        far = np.maximum(t1, t2)
        t_near = near.max(axis=1)
        t_far = far.min(axis=1)
        hit = (t_far >= t_near) & (t_near > EPS_T)
        t = np.where(hit, t_near, np.inf)
        axis = near.argmax(axis=1)
        normal_local = np.zeros_like(o)
        rows = np.arange(len(o))
        normal_local[rows, axis] = -np.sign(d[rows, axis])
        return t, normal_local @ rot.T

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        return (np.abs(self._local(points)) <= np.asarray(self.half) + tol).all(axis=1)

    def _face_areas(self) -> np.ndarray:
        hx, hy, hz = self.half
        per_axis = {"x": 4 * hy * hz, "y": 4 * hx * hz, "z": 4 * hx * hy}
        return np.array([per_axis[f[1]] for f in self.faces])

    @property
    def area(self) -> float:
        return float(self._face_areas().sum())

    def sample_surface(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        areas = self._face_areas()
        face = rng.choice(len(self.faces), size=n, p=areas / areas.sum())
        h = np.asarray(self.half)
        local = rng.uniform(-1.0, 1.0, size=(n, 3)) * h
        normals = np.zeros((n, 3))
        for k, name in enumerate(self.faces):
            sel = face == k
            axis = "xyz".index(name[1])
            sign = 1.0 if name[0] == "+" else -1.0
            local[sel, axis] = sign * h[axis]
            normals[sel, axis] = sign
        rot = _rot_z(self.yaw)
        return local @ rot.T + np.asarray(self.center), normals @ rot.T

    @property
    def bounds(self) -> np.ndarray:
        rot = _rot_z(self.yaw)
        corners = np.array(np.meshgrid(*[[-v, v] for v in self.half])).reshape(3, -1).T @ rot.T + np.asarray(
            self.center
        )
        return np.array([corners.min(axis=0), corners.max(axis=0)])


@dataclass(frozen=True)
class Sphere:
    """A sphere."""

    center: tuple[float, float, float]
    radius: float

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        oc = origins - np.asarray(self.center)
        b = np.einsum("ij,ij->i", oc, directions)
        a = np.einsum("ij,ij->i", directions, directions)
        c = np.einsum("ij,ij->i", oc, oc) - self.radius**2
        disc = b * b - a * c
        root = np.sqrt(np.maximum(disc, 0.0))
        t = (-b - root) / a
        t = np.where((disc >= 0) & (t > EPS_T), t, np.inf)
        points = origins + directions * np.where(np.isfinite(t), t, 0.0)[:, None]
        return t, (points - np.asarray(self.center)) / self.radius

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        return np.linalg.norm(points - np.asarray(self.center), axis=1) <= self.radius + tol

    @property
    def area(self) -> float:
        return float(4.0 * np.pi * self.radius**2)

    def sample_surface(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        normals = rng.normal(size=(n, 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        return np.asarray(self.center) + self.radius * normals, normals

    @property
    def bounds(self) -> np.ndarray:
        c = np.asarray(self.center)
        return np.array([c - self.radius, c + self.radius])


@dataclass(frozen=True)
class Cylinder:
    """A capped cylinder with its axis along world z."""

    center: tuple[float, float, float]
    radius: float
    half_height: float

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o = origins - np.asarray(self.center)
        d = directions
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2.0 * (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1])
        c = o[:, 0] ** 2 + o[:, 1] ** 2 - self.radius**2
        disc = b * b - 4.0 * a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
            z_side = o[:, 2] + t_side * d[:, 2]
            side_ok = (a > 1e-18) & (disc >= 0) & (t_side > EPS_T) & (np.abs(z_side) <= self.half_height)
            t_side = np.where(side_ok, t_side, np.inf)
            best_t, best_n = (
                t_side,
                np.stack([o[:, 0] + t_side * d[:, 0], o[:, 1] + t_side * d[:, 1], np.zeros(len(o))], axis=1)
                / self.radius,
            )
            for sign in (-1.0, 1.0):
                t_cap = (sign * self.half_height - o[:, 2]) / d[:, 2]
                x = o[:, 0] + t_cap * d[:, 0]
                y = o[:, 1] + t_cap * d[:, 1]
                cap_ok = np.isfinite(t_cap) & (t_cap > EPS_T) & (x * x + y * y <= self.radius**2)
                t_cap = np.where(cap_ok, t_cap, np.inf)
                closer = t_cap < best_t
                best_t = np.where(closer, t_cap, best_t)
                best_n = np.where(closer[:, None], np.array([0.0, 0.0, sign]), best_n)
        best_n = np.where(np.isfinite(best_t)[:, None], best_n, 0.0)
        return best_t, best_n

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        o = points - np.asarray(self.center)
        radial = np.hypot(o[:, 0], o[:, 1]) <= self.radius + tol
        return radial & (np.abs(o[:, 2]) <= self.half_height + tol)

    @property
    def area(self) -> float:
        return float(2.0 * np.pi * self.radius * 2.0 * self.half_height + 2.0 * np.pi * self.radius**2)

    def sample_surface(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        side = 2.0 * np.pi * self.radius * 2.0 * self.half_height
        cap = np.pi * self.radius**2
        kind = rng.choice(3, size=n, p=np.array([side, cap, cap]) / (side + 2 * cap))
        angle = rng.uniform(0.0, 2.0 * np.pi, size=n)
        radius = np.where(kind == 0, self.radius, self.radius * np.sqrt(rng.uniform(size=n)))
        z = np.where(
            kind == 0,
            rng.uniform(-self.half_height, self.half_height, size=n),
            np.where(kind == 1, -self.half_height, self.half_height),
        )
        points = np.stack([radius * np.cos(angle), radius * np.sin(angle), z], axis=1) + np.asarray(self.center)
        normals = np.zeros((n, 3))
        normals[kind == 0, 0] = np.cos(angle[kind == 0])
        normals[kind == 0, 1] = np.sin(angle[kind == 0])
        normals[kind == 1, 2] = -1.0
        normals[kind == 2, 2] = 1.0
        return points, normals

    @property
    def bounds(self) -> np.ndarray:
        c = np.asarray(self.center)
        h = np.array([self.radius, self.radius, self.half_height])
        return np.array([c - h, c + h])
