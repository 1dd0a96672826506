"""Shared test data for tests/capture: a synthetic tabletop capture with known bad frames (built once per session)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nerftwin.io.images import to_uint8, write_image
from nerftwin.io.video import write_video
from nerftwin.synthetic import build_scene, camera_path
from nerftwin.synthetic.degrade import degrade_frames

_CACHE: dict[tuple, "DegradedCapture"] = {}


@dataclass
class DegradedCapture:
    """Rendered frames, which of them were degraded and how, and the video / photo folder written from them."""

    clean: list[np.ndarray]
    frames: list[np.ndarray]
    blur: dict[int, float]
    shift: dict[int, np.ndarray]
    video: Path
    folder: Path

    @property
    def truth(self) -> list[str]:
        return [
            "blurry" if i in self.blur else "misaligned" if i in self.shift else "clean"
            for i in range(len(self.frames))
        ]


def render_tabletop(views: int, size: int) -> list[np.ndarray]:
    """(size, size, 3) uint8 views of the textured tabletop, in filming order."""
    scene = build_scene("tabletop", texture=True)
    cameras = camera_path("tabletop", views, size)
    return [to_uint8(np.clip(scene.render(cameras, i, supersample=1)["rgb"], 0, 1)) for i in range(views)]


def degraded_capture(root: Path, views: int = 80, size: int = 112, seed: int = 0) -> DegradedCapture:
    """A quarter of the frames blurred (Gaussian sigma 2–3 px), a quarter colour-shifted (3–5 px), the rest clean.

    Shifts move the red channel, the blue channel or both (in independent directions). Cached per
    (views, size, seed) for the test session.
    """
    key = (views, size, seed)
    if key in _CACHE:
        return _CACHE[key]
    clean = render_tabletop(views, size)
    rng = np.random.default_rng(seed)
    order = rng.permutation(views)
    n_bad = views // 4
    blur = {int(i): float(rng.uniform(2.0, 3.0)) for i in order[:n_bad]}
    shift: dict[int, np.ndarray] = {}
    for i in order[n_bad : 2 * n_bad]:
        s = np.zeros((3, 2))
        for c in ([0], [2], [0, 2])[rng.integers(3)]:
            angle, magnitude = rng.uniform(0, 2 * np.pi), rng.uniform(3.0, 5.0)
            s[c] = (magnitude * np.cos(angle), magnitude * np.sin(angle))
        shift[int(i)] = s
    frames = degrade_frames(clean, blur=blur, shift=shift)
    root.mkdir(parents=True, exist_ok=True)
    video = write_video(root / "degraded.mp4", frames, fps=24.0)
    folder = root / "photos"
    for i, frame in enumerate(frames):
        write_image(folder / f"shot{i}.png", frame)
    capture = DegradedCapture(clean, frames, blur, shift, video, folder)
    _CACHE[key] = capture
    return capture


def render_tabletop_with_masks(views: int, size: int) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Views of the textured tabletop with their ground truth.

    Returns:
        images: (size, size, 3) uint8; foreground: (size, size) bool (the objects);
        backdrop: (size, size) bool (the green floor and wall, i.e. not the objects nor the grey void).
    """
    from nerftwin.synthetic.writer import foreground_labels

    scene = build_scene("tabletop", texture=True)
    cameras = camera_path("tabletop", views, size)
    fg_labels = foreground_labels(scene)
    images, foreground, backdrop = [], [], []
    for i in range(views):
        result = scene.render(cameras, i, supersample=1)
        images.append(to_uint8(np.clip(result["rgb"], 0, 1)))
        label = result["label"]
        foreground.append(np.isin(label, fg_labels))
        backdrop.append((label > 0) & ~np.isin(label, fg_labels))
    return images, foreground, backdrop


def object_on_backdrop(
    backdrop: int, gain: float = 1.0, seed: int = 0, h: int = 96, w: int = 128
) -> tuple[np.ndarray, np.ndarray]:
    """A textured ellipse (grey 30–220 × ``gain``, clipped to 0–255) on a flat backdrop of grey ``backdrop``.

    The texture is coarse noise (shared by the three channels, tinted) plus fine noise, so the
    object is sharp and its colour channels aligned.

    Returns:
        (H, W, 3) uint8 image and (H, W) bool object mask (33 % of the frame).
    """
    import cv2

    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    centre = (w / 2 + rng.uniform(-4, 4), h / 2 + rng.uniform(-4, 4))
    inside = ((xx - centre[0]) / (0.3 * w)) ** 2 + ((yy - centre[1]) / (0.35 * h)) ** 2 <= 1.0
    coarse = cv2.resize(rng.random((h // 8, w // 8)).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    grey = 0.75 * coarse + 0.25 * rng.random((h, w)).astype(np.float32)
    tint = np.array([1.0, 0.9, 0.8]) * rng.uniform(0.9, 1.0)
    texture = (30.0 + 190.0 * grey[:, :, None] * tint) * gain
    image = np.full((h, w, 3), float(backdrop))
    image[inside] = np.clip(texture[inside], 0.0, 255.0)
    return image.astype(np.uint8), inside
