"""Per-point removal by words: embed every cloud point, score the two dictionaries, drop the negatives.

Two ways to give a point an embedding at a crop scale s (world units):

- ``field`` (LERF, 001): the run's language head at the point and s (``nerftwin train --language``).
- ``project`` (ConceptFusion-style, 001 §4): no language training. The point is projected into
  every training image where it is visible — its distance to the camera agrees with the depth the
  field renders at that pixel — and the crop pyramid's embeddings there (at the crop fraction
  whose size at the point's distance is s) are averaged.

With ``scale = None`` ("auto") every point and phrase is scored at its best scale: the highest
relevancy over ``auto_scales`` candidate scales spread geometrically over the training crop sizes.
(LERF picks one scale per query for a whole view, the one with the highest relevancy there; per
point, a phrase that names a small part of the scene is not judged at a scale the rest of the
scene chose.) 001's rule then removes a point when its best remove-phrase relevancy beats its best
keep-phrase relevancy (by more than ``margin``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from nerftwin.errors import InputError
from nerftwin.semantic.encoders import ImageTextEncoder, unit_rows
from nerftwin.semantic.relevancy import (
    CANONICAL_PHRASES,
    Classification,
    Dictionaries,
    classify,
    phrase_counts,
    relevancy,
)

MODES = ("field", "project")
CHUNK = 65536
EmbedFn = Callable[[np.ndarray, float], np.ndarray]
"""(point indices (n,), scale in world units) → (n, D) unit embeddings."""


@dataclass
class RemovalConfig:
    """Settings of ``nerftwin remove``."""

    mode: str = "field"
    """field (the run's language head) or project (vote with the training images' crop embeddings)."""
    scale: float | None = None
    """Crop scale in world units for every phrase; None: chosen per phrase (auto)."""
    margin: float = 0.0
    """Removed only when the best remove relevancy exceeds the best keep relevancy by more than this;
    below 0 near-ties are removed too (the synthetic room: −0.01 in project mode, recall 0.888 → 0.917)."""
    auto_scales: int = 8
    """Candidate scales for auto, geometric over the training crop scales."""
    depth_tolerance: float = 0.03
    """project: a point is visible in a view when its distance is within this fraction (plus two
    pixel footprints) of the rendered depth."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise InputError(f"--mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.scale is not None and not self.scale > 0:
            raise InputError(f"--scale must be auto or a positive number (world units), got {self.scale}")
        if self.auto_scales < 1:
            raise InputError(f"auto_scales must be ≥ 1, got {self.auto_scales}")
        if self.depth_tolerance <= 0:
            raise InputError("depth_tolerance must be positive")


def parse_scale(text: str) -> float | None:
    """``--scale``: "auto" → None, else a positive number."""
    if text.strip().lower() == "auto":
        return None
    try:
        value = float(text)
    except ValueError as exc:
        raise InputError(f"--scale must be auto or a number (world units), got {text!r}") from exc
    if not value > 0:
        raise InputError(f"--scale must be positive, got {value}")
    return value


@dataclass
class RemovalResult:
    """The decision for N points and how it was reached."""

    classification: Classification
    dictionaries: Dictionaries
    scales: dict[str, float | None]
    """Phrase → median scale (world units) at which it won its points (None: it won none)."""
    candidates: list[float]
    unseen: int = 0
    """Points with no embedding (project: visible in no training view); they are kept."""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def removed(self) -> np.ndarray:
        """(N,) True for removed points."""
        return self.classification.removed

    def summary(self) -> dict[str, Any]:
        """The JSON-ready account: counts per phrase, thresholds, scales."""
        c, d = self.classification, self.dictionaries
        return {
            "n_points": int(len(c.removed)),
            "n_kept": int((~c.removed).sum()),
            "n_removed": int(c.removed.sum()),
            "n_unseen": int(self.unseen),
            "keep": phrase_counts(d.keep, c.keep_phrase, ~c.removed),
            "remove": phrase_counts(d.remove, c.remove_phrase, c.removed),
            "thresholds": {
                "rule": "removed when max remove-phrase relevancy > max keep-phrase relevancy + margin",
                "margin": self.extra.get("margin", 0.0),
                "relevancy": "min over canonical phrases of exp(phi.q) / (exp(phi.c) + exp(phi.q))",
            },
            "canonical": list(CANONICAL_PHRASES),
            "scales": dict(self.scales),
            "scale_candidates": [float(s) for s in self.candidates],
            "preset": d.preset,
            **{k: v for k, v in self.extra.items() if k != "margin"},
        }


def candidate_scales(lo: float, hi: float, n: int) -> np.ndarray:
    """(n,) scales spaced geometrically from lo to hi."""
    if not 0 < lo <= hi:
        raise InputError(f"crop scale range must satisfy 0 < lo ≤ hi, got {lo}, {hi}")
    return np.geomspace(lo, hi, n) if n > 1 else np.array([np.sqrt(lo * hi)])


def _relevancies(
    embed: EmbedFn, index: np.ndarray, scale: float, text: np.ndarray, canonical: np.ndarray
) -> np.ndarray:
    out = [relevancy(embed(index[s : s + CHUNK], scale), text, canonical) for s in range(0, len(index), CHUNK)]
    return np.concatenate(out) if out else np.zeros((0, len(text)), np.float32)


def remove_by_words(
    n_points: int,
    embed: EmbedFn,
    encoder: ImageTextEncoder,
    words: Dictionaries,
    candidates: np.ndarray,
    config: RemovalConfig = RemovalConfig(),
    on_progress: Callable[[int, int], None] | None = None,
) -> RemovalResult:
    """Decide, for each of ``n_points`` points, keep or remove.

    Args:
        embed: point embeddings at a scale (``EmbedFn``).
        encoder: embeds the phrases (the same space as ``embed``).
        candidates: scales tried by auto (ignored with ``config.scale``).
        on_progress: (done, total) over the scales.
    """
    phrases = list(words.keep) + list(words.remove)
    text = np.asarray(encoder.encode_text(phrases), dtype=np.float32)
    canonical = np.asarray(encoder.encode_text(list(CANONICAL_PHRASES)), dtype=np.float32)
    everything = np.arange(n_points)
    scales = np.array([float(config.scale)]) if config.scale is not None else np.asarray(candidates, dtype=np.float64)
    rel = np.full((n_points, len(phrases)), -1.0, dtype=np.float32)
    best = np.zeros((n_points, len(phrases)), dtype=np.int64)
    for k, s in enumerate(scales):
        r = _relevancies(embed, everything, float(s), text, canonical)
        better = r > rel
        rel = np.where(better, r, rel)
        best[better] = k
        if on_progress is not None:
            on_progress(k + 1, len(scales))
    p = len(words.keep)
    result = classify(rel[:, :p], rel[:, p:], config.margin)
    # the scale each point's winning phrase was scored at, summarised per phrase (median over its points)
    used = {}
    for j, phrase in enumerate(phrases):
        win = (result.keep_phrase == j) & ~result.removed if j < p else (result.remove_phrase == j - p) & result.removed
        used[phrase] = float(np.median(scales[best[win, j]])) if win.any() else None
    return RemovalResult(
        result, words, used, [float(s) for s in scales], extra={"margin": config.margin, "mode": config.mode}
    )


def field_embedder(head: Any, frame: Any, xyz: np.ndarray) -> EmbedFn:
    """``EmbedFn`` of a language head (``semantic.training.LanguageHead``) at world points ``xyz`` (N, 3)."""
    import torch

    device = head.field.box_min.device
    model_points = torch.as_tensor(
        frame.points_to_model(np.asarray(xyz, np.float64)), dtype=torch.float32, device=device
    )

    def embed(index: np.ndarray, scale: float) -> np.ndarray:
        with torch.no_grad():
            x = model_points[torch.as_tensor(index, device=device)]
            s = torch.full((len(x),), float(scale) * frame.scale, device=device)
            return head.field(x, s).cpu().numpy()

    return embed


@dataclass
class Sightings:
    """Where the points are visible: one entry per (point, view) pair, sorted by point."""

    point: np.ndarray
    image_id: np.ndarray
    u: np.ndarray
    v: np.ndarray
    size_per_fraction: np.ndarray
    """Crop size in world units per unit crop fraction at the point's distance: min(H, W) / f_y · distance."""


def sightings(
    xyz: np.ndarray,
    cameras: Any,
    indices: Sequence[int],
    depth_maps: Callable[[int], np.ndarray],
    tolerance: float = 0.03,
    on_view: Callable[[int, int], None] | None = None,
) -> Sightings:
    """Project world points (N, 3) into cameras ``indices`` and keep the views where they are visible.

    Args:
        cameras: ``cameras.Cameras`` at the resolution of the depth maps.
        depth_maps: frame index → (H, W) rendered distance along the ray (world units; inf for none).
        tolerance: relative distance tolerance (plus two pixel footprints).
    """
    from nerftwin.scene.rays import seen_on_distance_map

    xyz = np.asarray(xyz, dtype=np.float64)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("p", "i", "u", "v", "s")}
    for n, i in enumerate(indices):
        i = int(i)
        sel, pixels, distance = seen_on_distance_map(cameras, i, xyz, depth_maps(i), tolerance, pixels=2.0)
        parts["p"].append(sel)
        parts["i"].append(np.full(len(sel), i, dtype=np.int64))
        parts["u"].append(pixels[:, 0])
        parts["v"].append(pixels[:, 1])
        short = min(float(cameras.width[i]), float(cameras.height[i]))
        parts["s"].append(short / float(cameras.fy[i]) * distance)
        if on_view is not None:
            on_view(n + 1, len(indices))
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in parts.items()}
    order = np.argsort(cat["p"], kind="stable")
    return Sightings(
        cat["p"][order].astype(np.int64),
        cat["i"][order].astype(np.int64),
        cat["u"][order],
        cat["v"][order],
        cat["s"][order],
    )


def projection_embedder(seen: Sightings, pyramid: Any, n_points: int) -> EmbedFn:
    """``EmbedFn`` averaging the pyramid's crop embeddings over each point's sightings (zero when unseen)."""
    from scipy.sparse import csr_matrix

    fractions = pyramid.config.fractions
    starts = np.searchsorted(seen.point, np.arange(n_points + 1))

    def embed(index: np.ndarray, scale: float) -> np.ndarray:
        index = np.asarray(index, dtype=np.int64)
        lo, hi = starts[index], starts[index + 1]
        counts = hi - lo
        pairs = np.concatenate([np.arange(a, b) for a, b in zip(lo, hi)]) if counts.sum() else np.zeros(0, np.int64)
        if len(pairs) == 0:
            return np.zeros((len(index), pyramid.dim), np.float32)
        f = np.clip(scale / seen.size_per_fraction[pairs], fractions[0], fractions[-1])
        targets = pyramid.targets(seen.image_id[pairs], seen.u[pairs], seen.v[pairs], f)
        owner = np.repeat(np.arange(len(index)), counts)
        mean = (
            csr_matrix(
                (np.ones(len(pairs), np.float32), (owner, np.arange(len(pairs)))), shape=(len(index), len(pairs))
            )
            @ targets
        )
        return unit_rows(np.asarray(mean))

    return embed


def preview_colours(best_keep: np.ndarray, best_remove: np.ndarray) -> np.ndarray:
    """(N, 3) uint8: blue (kept) to red (removed) by best remove − best keep relevancy (coolwarm, symmetric range)."""
    from matplotlib import colormaps

    d = np.asarray(best_remove, np.float64) - np.asarray(best_keep, np.float64)
    top = float(np.quantile(np.abs(d), 0.99)) if len(d) else 1.0
    t = 0.5 + 0.5 * np.clip(d / max(top, 1e-6), -1.0, 1.0)
    return (colormaps["coolwarm"](t)[:, :3] * 255.0 + 0.5).astype(np.uint8)
