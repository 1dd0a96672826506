"""The trainer's normalised frame: x_model = scale · (x_world − center), and how rays are bounded.

Bounded scenes (a known scene box) are rendered between the ray's entry into and exit from the
box; unbounded ones (bounds only from the cameras) are contracted (002 Eq. 2) and sampled in
disparity between a near and a far plane. The checkpoint stores this frame, so every output can be
mapped back to the world frame of ``transforms.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from nerftwin.errors import InputError
from nerftwin.render.contraction import CONTRACTIONS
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
        ndc: for forward-facing captures, the normalised device coordinates the model works in (NeRF's
            LLFF set-up): ``rotation`` (3, 3) columns of the mean camera, ``fx``, ``fy``, ``width``,
            ``height`` of the reference camera, ``near`` (1) and ``far`` in the scaled camera frame;
            the box is then NDC's [−1, 1]³ times ``extent`` (3,), linear in disparity. Empty otherwise.
        choice: how the box, the layout and the grid were chosen (``train.bounds.BoundsChoice.to_dict``
            plus the grid's ``resolution``, ``voxel_size`` and ``resolution_reason``); empty when not recorded.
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
    choice: dict[str, Any] = field(default_factory=dict)
    ndc: dict[str, Any] = field(default_factory=dict)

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
    def is_ndc(self) -> bool:
        """True when the model works in normalised device coordinates (forward-facing captures)."""
        return bool(self.ndc)

    def _to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (N, 3) → the scaled mean-camera frame (N, 3) of an NDC frame."""
        rotation = np.asarray(self.ndc["rotation"], dtype=np.float64)
        return ((np.asarray(points, dtype=np.float64) - self.center) * self.scale) @ rotation

    def _extent(self) -> np.ndarray:
        """(3,) the model box's half-sides of an NDC frame: NDC scaled to square pixels and a shallower depth."""
        return np.asarray(self.ndc.get("extent", (1.0, 1.0, 1.0)), dtype=np.float64)

    def _ndc_factors(self) -> tuple[float, float, float]:
        ndc = self.ndc
        return (
            2.0 * float(ndc["fx"]) / float(ndc["width"]),
            2.0 * float(ndc["fy"]) / float(ndc["height"]),
            float(ndc["near"]),
        )

    @property
    def world_to_model(self) -> np.ndarray:
        """(4, 4) similarity matrix mapping world points into the model frame (before NDC, for NDC frames)."""
        matrix = np.eye(4) * self.scale
        matrix[3, 3] = 1.0
        matrix[:3, 3] = -self.scale * self.center
        return matrix

    @property
    def scene_box_world(self) -> np.ndarray:
        """(2, 3) the scene box in world coordinates (NDC frames: the box around the reference camera's
        frustum between the near plane and ``ndc["far"]``)."""
        if self.is_ndc:
            depth = (self.box_min[2], self._far_ndc() * self._extent()[2])
            xs, ys = (self.box_min[0], self.box_max[0]), (self.box_min[1], self.box_max[1])
            corners = np.array([[x, y, z] for x in xs for y in ys for z in depth])
            world = self.points_to_world(corners)
            return np.stack([world.min(axis=0), world.max(axis=0)])
        return np.stack([self.box_min, self.box_max]) / self.scale + self.center

    def _far_ndc(self) -> float:
        return 1.0 - 2.0 * float(self.ndc["near"]) / float(self.ndc["far"])

    def points_to_model(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points → (N, 3) model-frame points (NDC frames: in front of the near plane)."""
        if not self.is_ndc:
            return (np.asarray(points, dtype=np.float64) - self.center) * self.scale
        cam = self._to_camera(points)
        ax, ay, near = self._ndc_factors()
        z = np.minimum(cam[:, 2], -1e-9)
        return np.stack([-ax * cam[:, 0] / z, -ay * cam[:, 1] / z, 1.0 + 2.0 * near / z], axis=1) * self._extent()

    def points_to_world(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) model-frame points → (N, 3) world points."""
        points = np.asarray(points, dtype=np.float64)
        if not self.is_ndc:
            return points / self.scale + self.center
        points = points / self._extent()
        ax, ay, near = self._ndc_factors()
        z = 2.0 * near / np.minimum(points[:, 2] - 1.0, -1e-9)
        cam = np.stack([-points[:, 0] * z / ax, -points[:, 1] * z / ay, z], axis=1)
        return cam @ np.asarray(self.ndc["rotation"], dtype=np.float64).T / self.scale + self.center

    def rays_to_model(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rays (N, 3) each → model-frame origins and unit directions (distances scale by ``scale``).

        NDC frames: the ray is moved to the near plane and mapped to NDC (NeRF's ``ndc_rays``); the
        unit direction there goes from NDC depth −1 (the near plane) towards +1 (infinity).
        """
        directions = np.asarray(directions, dtype=np.float64)
        if not self.is_ndc:
            return self.points_to_model(origins), directions / np.linalg.norm(directions, axis=-1, keepdims=True)
        rotation = np.asarray(self.ndc["rotation"], dtype=np.float64)
        o = self._to_camera(origins)
        d = directions @ rotation
        dz = np.minimum(d[:, 2], -1e-9)  # rays must look into the scene (towards −z)
        ax, ay, near = self._ndc_factors()
        o = o + (-(near + o[:, 2]) / dz)[:, None] * d
        oz = np.minimum(o[:, 2], -1e-9)
        extent = self._extent()
        o_ndc = np.stack([-ax * o[:, 0] / oz, -ay * o[:, 1] / oz, 1.0 + 2.0 * near / oz], axis=1) * extent
        d_ndc = (
            np.stack(
                [-ax * (d[:, 0] / dz - o[:, 0] / oz), -ay * (d[:, 1] / dz - o[:, 1] / oz), -2.0 * near / oz], axis=1
            )
            * extent
        )
        return o_ndc, d_ndc / np.linalg.norm(d_ndc, axis=-1, keepdims=True)

    def distances_to_world(
        self, origins_world: np.ndarray, origins: np.ndarray, directions: np.ndarray, t: np.ndarray
    ) -> np.ndarray:
        """(N,) model-frame distances ``t`` along model rays (origins, directions (N, 3)) → world distances
        from the world ray origins (N, 3) (NDC frames: through the world point; inf beyond the far face)."""
        if not self.is_ndc:
            return np.asarray(t, dtype=np.float64) / self.scale
        t = np.asarray(t, dtype=np.float64)
        points = np.asarray(origins, dtype=np.float64) + np.asarray(directions, dtype=np.float64) * t[:, None]
        out = np.full(len(t), np.inf)
        finite = np.isfinite(t) & (points[:, 2] < self._extent()[2] * (1.0 - 1e-6))
        out[finite] = np.linalg.norm(self.points_to_world(points[finite]) - np.asarray(origins_world)[finite], axis=1)
        return out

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
            "choice": self.choice,
            "ndc": self.ndc,
            "world_to_model": self.world_to_model.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "SceneFrame":
        """Inverse of ``to_dict``."""
        keys = ("center", "scale", "box_min", "box_max", "contraction", "bounds", "near_plane", "far_plane", "spacing")
        return cls(**{k: data[k] for k in keys}, choice=dict(data.get("choice") or {}), ndc=dict(data.get("ndc") or {}))


def make_frame(
    cameras_c2w: np.ndarray,
    scene_box: np.ndarray | None = None,
    near_far: np.ndarray | None = None,
    contraction: str = "auto",
    near_plane: float = 0.05,
    far_plane: float = 1000.0,
    ndc_camera: tuple[float, float, int, int] | None = None,
) -> SceneFrame:
    """Choose the normalised frame for a data set.

    * a scene box (``Dataset.scene_box``): centred on it, its longest half-side scaled to 1, rays
      bounded by the box, no contraction (unless asked);
    * per-image depth bounds (LLFF) with ``ndc_camera`` (forward-facing cameras): NeRF's NDC set-up
      (``ndc_frame``);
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
        ndc_camera: (fx, fy, width, height) of the reference camera for an NDC frame, or None.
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
        frame = SceneFrame(
            center, scale, (box[0] - center) * scale, (box[1] - center) * scale, kind, "box", near_plane, far_plane
        )
        if kind != "none":
            frame.bounds, frame.spacing = "planes", "piecewise"
        return frame
    if near_far is not None and ndc_camera is not None and contraction in ("auto", "none"):
        return ndc_frame(cameras_c2w, near_far, ndc_camera)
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
    frame = SceneFrame(
        center, scale, (lo - center) * scale, (hi - center) * scale, kind, "planes", near_plane, far_plane, "piecewise"
    )
    if kind == "none":
        frame.bounds, frame.spacing = "box", "linear"
    return frame


NDC_DEPTH_EXTENT = 0.25
"""Half-depth of the NDC model box (its half-width is 1): a grid with a quarter of the image's points in
depth, as Plenoxels' forward-facing grids (1408 × 1156 × 128), samples a ray a quarter as often."""
NDC_MAX_SIDE = 1.5
"""The NDC box widens in x and y to every camera's view, up to this multiple of the reference camera's."""
NDC_NEAR_MARGIN = 0.75
"""The scaled frame puts the nearest depth bound at 1 / this, beyond the NDC near plane at 1 (LLFF's bd_factor)."""


def ndc_frame(cameras_c2w: np.ndarray, near_far: np.ndarray, camera: tuple[float, float, int, int]) -> SceneFrame:
    """NeRF's set-up for forward-facing captures: the world rotated into the mean camera (looking down
    −z), scaled so the nearest depth bound lies at ``1 / NDC_NEAR_MARGIN``, then NDC with the near plane
    at 1; the box is all of NDC, sampled linearly there (in disparity in the world), scaled to square
    pixels (y by height / width) and ``NDC_DEPTH_EXTENT`` in depth.

    Args:
        cameras_c2w: (N, 4, 4) world poses; near_far: (N, 2) world depth bounds;
        camera: (fx, fy, width, height) of the reference camera.
    """
    c2w = np.asarray(cameras_c2w, dtype=np.float64)
    bounds = np.asarray(near_far, dtype=np.float64)
    back = c2w[:, :3, 2].mean(axis=0)
    up = c2w[:, :3, 1].mean(axis=0)
    z = back / np.linalg.norm(back)
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-9:
        raise InputError("cannot set up NDC: the cameras' mean up and viewing directions are parallel")
    x /= np.linalg.norm(x)
    rotation = np.stack([x, np.cross(z, x), z], axis=1)
    scale = 1.0 / (float(bounds[:, 0].min()) * NDC_NEAR_MARGIN)
    far = 1.1 * float(bounds[:, 1].max()) * scale
    fx, fy, width, height = camera
    extent = np.array([1.0, float(height) / float(width), NDC_DEPTH_EXTENT])
    ndc = {
        "rotation": rotation.tolist(),
        "fx": float(fx),
        "fy": float(fy),
        "width": int(width),
        "height": int(height),
        "near": 1.0,
        "far": far,
        "extent": extent.tolist(),
    }
    frame = SceneFrame(
        c2w[:, :3, 3].mean(axis=0), scale, -extent, extent, "none", "box", 0.0, 1000.0, "linear", ndc=ndc
    )
    # widen x and y to every camera's view (the reference camera's frustum is NDC's ±1): image corners at both bounds
    from nerftwin.cameras import Cameras
    from nerftwin.scene.bounds import frustum_corners

    views = Cameras(c2w, fx, fy, width / 2.0, height / 2.0, int(width), int(height))
    reach = np.abs(frame.points_to_model(frustum_corners(views, bounds))[:, :2]) / extent[:2]
    side = np.clip(reach.max(axis=0), 1.0, NDC_MAX_SIDE)
    frame.box_min[:2], frame.box_max[:2] = -side * extent[:2], side * extent[:2]
    return frame
