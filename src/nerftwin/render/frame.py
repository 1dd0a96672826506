"""The trainer's normalised frame: x_model = scale · (x_world − center), and how rays are bounded.

Bounded scenes (a known scene box) are rendered between the ray's entry into and exit from the
box; unbounded ones (bounds only from the cameras) are contracted (002 Eq. 2) and sampled in
disparity between a near and a far plane. The checkpoint stores this frame, so every output can be
mapped back to the world frame of ``transforms.json``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from nerftwin.errors import InputError
from nerftwin.field.contraction import CONTRACTIONS
from nerftwin.render.samplers import ray_aabb


@dataclass
class SceneFrame:
    """A similarity transform world → model and the ray bounds used in the model frame.

    Attributes:
        center: (3,) world point mapped to the model origin.
        scale: model units per world unit.
        box_min, box_max: (3,) the scene box in the model frame (inside [−1, 1]³).
        contraction: "none", "l2" or "linf" (what the field applies to its inputs).
        bounds: "box" (ray/box intersection) or "planes" (near_plane .. far_plane).
        near_plane, far_plane: model-frame distances; rays start no closer than near_plane.
        spacing: "linear", "disparity" or "piecewise" sample spacing (``render.samplers.SPACINGS``).
    """

    center: np.ndarray
    scale: float
    box_min: np.ndarray
    box_max: np.ndarray
    contraction: str = "none"
    bounds: str = "box"
    near_plane: float = 0.05
    far_plane: float = 1000.0
    spacing: str = "linear"

    def __post_init__(self) -> None:
        self.center = np.asarray(self.center, dtype=np.float64).reshape(3)
        self.box_min = np.asarray(self.box_min, dtype=np.float64).reshape(3)
        self.box_max = np.asarray(self.box_max, dtype=np.float64).reshape(3)
        self.scale = float(self.scale)
        if not np.isfinite(self.scale) or self.scale <= 0:
            raise InputError(f"the frame scale must be positive and finite, got {self.scale}")
        if self.contraction not in CONTRACTIONS:
            raise InputError(f"contraction must be one of {', '.join(CONTRACTIONS)}, got {self.contraction!r}")
        if self.bounds not in ("box", "planes"):
            raise InputError(f"bounds must be 'box' or 'planes', got {self.bounds!r}")
        if not 0 <= self.near_plane < self.far_plane:
            raise InputError(f"need 0 ≤ near_plane < far_plane, got {self.near_plane} and {self.far_plane}")

    @property
    def world_to_model(self) -> np.ndarray:
        """(4, 4) similarity matrix mapping world points into the model frame."""
        matrix = np.eye(4) * self.scale
        matrix[3, 3] = 1.0
        matrix[:3, 3] = -self.scale * self.center
        return matrix

    @property
    def scene_box_world(self) -> np.ndarray:
        """(2, 3) the scene box in world coordinates."""
        return np.stack([self.box_min, self.box_max]) / self.scale + self.center

    def points_to_model(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points → (N, 3) model-frame points."""
        return (np.asarray(points, dtype=np.float64) - self.center) * self.scale

    def points_to_world(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) model-frame points → (N, 3) world points."""
        return np.asarray(points, dtype=np.float64) / self.scale + self.center

    def rays_to_model(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rays (N, 3) each → model-frame origins and unit directions (distances scale by ``scale``)."""
        directions = np.asarray(directions, dtype=np.float64)
        return self.points_to_model(origins), directions / np.linalg.norm(directions, axis=-1, keepdims=True)

    def near_far(self, origins: torch.Tensor, directions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(R,) near and far distances of model-frame rays; rays missing the box get far = near."""
        r = len(origins)
        if self.bounds == "planes":
            near = torch.full((r,), self.near_plane, dtype=origins.dtype, device=origins.device)
            return near, torch.full_like(near, self.far_plane)
        box_min = torch.as_tensor(self.box_min, dtype=origins.dtype, device=origins.device)
        box_max = torch.as_tensor(self.box_max, dtype=origins.dtype, device=origins.device)
        t_enter, t_exit = ray_aabb(origins, directions, box_min, box_max)
        near = t_enter.clamp_min(self.near_plane)
        return near, torch.maximum(t_exit, near)

    def to_dict(self) -> dict[str, Any]:
        """JSON- and checkpoint-ready description."""
        return {
            "center": self.center.tolist(),
            "scale": self.scale,
            "box_min": self.box_min.tolist(),
            "box_max": self.box_max.tolist(),
            "contraction": self.contraction,
            "bounds": self.bounds,
            "near_plane": self.near_plane,
            "far_plane": self.far_plane,
            "spacing": self.spacing,
            "world_to_model": self.world_to_model.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "SceneFrame":
        """Inverse of ``to_dict``."""
        keys = ("center", "scale", "box_min", "box_max", "contraction", "bounds", "near_plane", "far_plane", "spacing")
        return cls(**{k: data[k] for k in keys})


def make_frame(
    cameras_c2w: np.ndarray,
    scene_box: np.ndarray | None = None,
    near_far: np.ndarray | None = None,
    contraction: str = "auto",
    near_plane: float = 0.05,
    far_plane: float = 1000.0,
) -> SceneFrame:
    """Choose the normalised frame for a data set.

    * a scene box (``Dataset.scene_box``): centred on it, its longest half-side scaled to 1, rays
      bounded by the box, no contraction (unless asked);
    * per-image depth bounds (LLFF): centred on the cameras, the farthest bound scaled to 1, rays
      between the nearest and farthest bound;
    * neither: the box around the camera centres, contracted with the L∞ norm (everything beyond
      it lands in [−2, 2]³) and sampled linearly inside the unit box and in disparity beyond it,
      up to ``far_plane`` ("piecewise" spacing).

    Args:
        cameras_c2w: (N, 4, 4) world camera poses.
        scene_box: (2, 3) world box or None.
        near_far: (N, 2) world depth bounds or None.
        contraction: "auto" (as above), "none", "l2" or "linf".
        near_plane, far_plane: model-frame plane distances where planes bound the rays.
    """
    if contraction != "auto" and contraction not in CONTRACTIONS:
        raise InputError(f"contraction must be auto or one of {', '.join(CONTRACTIONS)}, got {contraction!r}")
    centres = np.asarray(cameras_c2w, dtype=np.float64)[:, :3, 3]
    if scene_box is not None:
        box = np.asarray(scene_box, dtype=np.float64)
        if box.shape != (2, 3) or not np.all(box[1] > box[0]):
            raise InputError(f"the scene box must be (min, max) with max > min, got {box.tolist()}")
        center = box.mean(axis=0)
        scale = 1.0 / float((box[1] - box[0]).max() / 2.0)
        kind = "none" if contraction == "auto" else contraction
        frame = SceneFrame(center, scale, (box[0] - center) * scale, (box[1] - center) * scale, kind, "box", near_plane, far_plane)
        if kind != "none":
            frame.bounds, frame.spacing = "planes", "piecewise"
        return frame
    if near_far is not None:
        bounds = np.asarray(near_far, dtype=np.float64)
        center = centres.mean(axis=0)
        scale = 1.0 / float(bounds[:, 1].max())
        kind = "none" if contraction == "auto" else contraction
        near = max(0.9 * float(bounds[:, 0].min()) * scale, 1e-3)
        far = 1.1 * float(bounds[:, 1].max()) * scale
        spacing = "linear" if kind == "none" else "piecewise"
        return SceneFrame(center, scale, -np.ones(3), np.ones(3), kind, "planes", near, far, spacing)
    lo, hi = centres.min(axis=0), centres.max(axis=0)
    center = 0.5 * (lo + hi)
    half = float((hi - lo).max() / 2.0)
    if half <= 0:
        raise InputError("cannot bound the scene: all cameras are at one point and the data set gives no scene box")
    scale = 1.0 / half
    kind = "linf" if contraction == "auto" else contraction
    frame = SceneFrame(center, scale, (lo - center) * scale, (hi - center) * scale, kind, "planes", near_plane, far_plane, "piecewise")
    if kind == "none":
        frame.bounds, frame.spacing = "box", "linear"
    return frame
