"""A deterministic test and calibration encoder for nerftwin's synthetic scenes (no weights needed).

Not a language model: it stands in for CLIP on ``nerftwin synth room`` captures so the pyramid, the
language field, the relevancy and the removal can be verified end to end on a CPU. It sees only
pixels: each pixel is given the colour class (one per material of the scene's palette, plus
"dark") whose albedo chromaticity r/(r+g+b), g/(r+g+b) is nearest — shading and texture scale
brightness, not chromaticity — and a crop is embedded as the unit-length histogram of its pixels'
classes, so the class that dominates a crop dominates its embedding. A phrase is embedded as the
class it names (``SYNONYMS``), "furniture" as the mean of the furniture classes, and any other
phrase (the canonical "object", "things", ...) as a fixed pseudo-random direction orthogonal to
every colour class, seeded by the phrase's text.
"""

from __future__ import annotations

import hashlib
from typing import Sequence

import numpy as np

from nerftwin.errors import InputError

SYNONYMS = {
    "wall": ("wall", "walls"),
    "floor": ("floor", "flooring"),
    "ceiling": ("ceiling",),
    "door": ("door", "doorframe", "door frame"),
    "window": ("window", "windows", "windowsill", "window sill"),
    "table": ("table", "desk"),
    "chair": ("chair", "seat", "stool"),
    "lamp": ("lamp", "light fixture", "floor lamp"),
    "shelf": ("shelf", "shelves", "bookshelf", "bookcase"),
}
"""Phrases that name each colour class (the class is the object's ``category`` in the scene)."""
GROUPS = {"furniture": ("table", "chair", "lamp", "shelf")}
"""Phrases that name several classes at once."""
DARK_VALUE = 0.06
"""Pixels whose brightest channel is below this are "dark" (the background; unlit)."""
N_FREE = 8
"""Extra dimensions for phrases that name no class."""


class SyntheticColourEncoder:
    """Colour-class histogram embeddings of crops and class-naming embeddings of phrases.

    Args:
        scene: the synthetic scene whose palette defines the classes (``room`` by default).
    """

    def __init__(self, scene: str = "room") -> None:
        from nerftwin.synthetic.scenes import build_scene

        objects = build_scene(scene).objects
        classes: list[str] = []
        colours: list[tuple[float, float, float]] = []
        for obj in objects:
            if obj.category not in classes:
                classes.append(obj.category)
                colours.append(tuple(obj.colour))
        self.scene = scene
        self.classes = classes + ["dark"]
        albedo = np.asarray(colours, dtype=np.float64)
        self.chroma = albedo[:, :2] / albedo.sum(axis=1, keepdims=True)
        self.dim = len(self.classes) + N_FREE

    def identity(self) -> str:
        """Changes with the palette (and this encoder's version)."""
        text = ",".join(f"{c}:{x:.4f}:{y:.4f}" for c, (x, y) in zip(self.classes, self.chroma))
        return f"test:synthetic-colour:v1:{self.scene}:{hashlib.sha256(text.encode()).hexdigest()[:16]}"

    def pixel_classes(self, rgb: np.ndarray) -> np.ndarray:
        """rgb: (..., 3) in [0, 1] → (...) class indices into ``classes`` (the last one is "dark")."""
        rgb = np.asarray(rgb, dtype=np.float32)
        total = rgb.sum(axis=-1, keepdims=True)
        chroma = rgb[..., :2] / np.maximum(total, 1e-6)
        d2 = ((chroma[..., None, :] - self.chroma.astype(np.float32)) ** 2).sum(axis=-1)
        label = d2.argmin(axis=-1)
        return np.where(rgb.max(axis=-1) < DARK_VALUE, len(self.classes) - 1, label)

    def encode_images(self, crops: np.ndarray) -> np.ndarray:
        """(N, h, w, 3) crops → (N, D): unit histogram of the pixels' colour classes (free dimensions zero)."""
        crops = np.asarray(crops)
        if crops.ndim != 4 or crops.shape[-1] != 3:
            raise InputError(f"crops must be (N, h, w, 3), got {crops.shape}")
        labels = self.pixel_classes(crops).reshape(len(crops), -1)
        k = len(self.classes)
        offsets = (np.arange(len(crops)) * k)[:, None]
        counts = np.bincount((labels + offsets).ravel(), minlength=len(crops) * k).reshape(len(crops), k)
        out = np.zeros((len(crops), self.dim), dtype=np.float32)
        out[:, :k] = counts
        return _unit_rows(out)

    def class_of(self, phrase: str) -> str | None:
        """The colour class a phrase names (None for none)."""
        text = " ".join(phrase.lower().split())
        for name, words in SYNONYMS.items():
            if text in words and name in self.classes:
                return name
        return None

    def encode_text(self, phrases: Sequence[str]) -> np.ndarray:
        """M phrases → (M, D) unit rows (see the module docstring)."""
        out = np.zeros((len(phrases), self.dim), dtype=np.float32)
        k = len(self.classes)
        for row, phrase in enumerate(phrases):
            text = " ".join(str(phrase).lower().split())
            name = self.class_of(text)
            if name is not None:
                out[row, self.classes.index(name)] = 1.0
            elif text in GROUPS and any(c in self.classes for c in GROUPS[text]):
                for c in GROUPS[text]:
                    if c in self.classes:
                        out[row, self.classes.index(c)] = 1.0
            else:
                seed = int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")
                out[row, k:] = np.random.default_rng(seed).standard_normal(N_FREE)
        return _unit_rows(out)


def _unit_rows(x: np.ndarray) -> np.ndarray:
    """Rows of ``x`` (N, D) scaled to unit length (zero rows stay zero), float32."""
    from sklearn.preprocessing import normalize

    return normalize(np.asarray(x, dtype=np.float32), norm="l2").astype(np.float32)
