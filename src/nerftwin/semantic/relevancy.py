"""LERF's relevancy score and 001's keep/remove classification with two dictionaries.

Relevancy of a query q at an embedding φ (LERF; 001 §2.1.2), with canonical phrases c_i
("object", "things", "stuff", "texture"):

    rel(φ, q) = min_i exp(φ·q) / (exp(φ·c_i) + exp(φ·q))

— the pairwise softmax of the query against each canonical phrase, the worst case over them.
001 §2.3.1 keeps a point when the best relevancy among the positive (kept) phrases is at least the
best among the negative (removed) ones; ``margin`` > 0 removes only points whose best negative
relevancy beats the best positive one by more than that.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from nerftwin.errors import InputError

CANONICAL_PHRASES = ("object", "things", "stuff", "texture")
"""LERF's canonical phrases."""

HERITAGE_KEEP = ("wall", "floor", "door", "doorframe", "ceiling", "structural beam", "window", "windowsill")
"""001 Table 1, positive phrases (conserved)."""
HERITAGE_REMOVE = (
    "object",
    "stuff",
    "things",
    "texture",
    "desk",
    "table",
    "furniture",
    "bookshelf",
    "computer",
    "couch",
    "curtains",
    "bed",
    "chair",
    "box",
    "lamp",
    "light fixture",
    "cable",
    "poster",
    "artwork",
    "television",
    "shelf",
    "plant",
    "instrument",
)
"""001 Table 1, negative phrases (removed), in the table's order ("Bookshelf", listed twice there, once)."""
PRESETS = {"heritage": (HERITAGE_KEEP, HERITAGE_REMOVE)}
"""Named dictionary pairs: name → (keep phrases, remove phrases)."""


@dataclass(frozen=True)
class Dictionaries:
    """The phrases whose points are kept and those whose points are removed."""

    keep: tuple[str, ...]
    remove: tuple[str, ...]
    preset: str | None = None


def parse_phrases(text: str, option: str = "--keep") -> tuple[str, ...]:
    """ "wall; floor;door" → ("wall", "floor", "door") (``;``-separated, blanks dropped, order kept, no repeats)."""
    phrases = []
    for part in text.split(";"):
        phrase = " ".join(part.split())
        if phrase and phrase not in phrases:
            phrases.append(phrase)
    if not phrases:
        raise InputError(
            f"{option} {text!r} holds no phrase; give phrases separated by ';', e.g. {option} \"wall;floor;door\""
        )
    return tuple(phrases)


def dictionaries(preset: str | None = "heritage", keep: str | None = None, remove: str | None = None) -> Dictionaries:
    """The two dictionaries from a preset, with ``keep`` / ``remove`` (``;``-separated) replacing its lists.

    Args:
        preset: a name in ``PRESETS``, or None / "none" for no preset (then both lists must be given).

    Raises:
        InputError: unknown preset, an empty list, or a phrase in both lists.
    """
    if preset in (None, "", "none"):
        base: tuple[tuple[str, ...], tuple[str, ...]] = ((), ())
        preset = None
    elif preset in PRESETS:
        base = PRESETS[preset]
    else:
        raise InputError(
            f"unknown phrase preset {preset!r}; choose one of {', '.join(PRESETS)} "
            "or none (then give --keep and --remove)"
        )
    kept = parse_phrases(keep, "--keep") if keep is not None else base[0]
    removed = parse_phrases(remove, "--remove") if remove is not None else base[1]
    if not kept:
        raise InputError('the keep dictionary is empty; give --keep "wall;floor;..." or --preset heritage')
    if not removed:
        raise InputError('the remove dictionary is empty; give --remove "chair;table;..." or --preset heritage')
    both = sorted(set(kept) & set(removed))
    if both:
        raise InputError(f"phrases in both --keep and --remove: {', '.join(both)}; each phrase belongs to one list")
    return Dictionaries(tuple(kept), tuple(removed), preset)


def relevancy(embeddings: np.ndarray, queries: np.ndarray, canonical: np.ndarray) -> np.ndarray:
    """LERF relevancy of each query at each embedding.

    Args:
        embeddings: (N, D) unit embeddings φ.
        queries: (M, D) unit phrase embeddings q.
        canonical: (C, D) unit canonical-phrase embeddings c_i.

    Returns:
        (N, M) min over i of exp(φ·q) / (exp(φ·c_i) + exp(φ·q)), in (0, 1).
    """
    phi = np.asarray(embeddings, dtype=np.float32)
    q = phi @ np.asarray(queries, dtype=np.float32).T  # (N, M)
    c = phi @ np.asarray(canonical, dtype=np.float32).T  # (N, C)
    if c.shape[1] == 0:
        raise InputError("relevancy needs at least one canonical phrase")
    # exp(q) / (exp(c) + exp(q)) = 1 / (1 + exp(c − q)); the minimum over i is at the largest φ·c_i
    return (1.0 / (1.0 + np.exp(c.max(axis=1, keepdims=True) - q))).astype(np.float32)


def relevancy_reference(embeddings: np.ndarray, queries: np.ndarray, canonical: np.ndarray) -> np.ndarray:
    """The same, term by term as LERF writes it (slow; for tests)."""
    out = np.zeros((len(embeddings), len(queries)))
    for n, phi in enumerate(np.asarray(embeddings, dtype=np.float64)):
        for m, q in enumerate(np.asarray(queries, dtype=np.float64)):
            out[n, m] = min(
                np.exp(phi @ q) / (np.exp(phi @ c) + np.exp(phi @ q)) for c in np.asarray(canonical, dtype=np.float64)
            )
    return out


@dataclass
class Classification:
    """Per-point decision: N entries each.

    Attributes:
        removed: (N,) bool. best_keep, best_remove: (N,) best relevancy in each dictionary.
        keep_phrase, remove_phrase: (N,) index of the phrase giving it.
    """

    removed: np.ndarray
    best_keep: np.ndarray
    best_remove: np.ndarray
    keep_phrase: np.ndarray
    remove_phrase: np.ndarray


def classify(keep_relevancy: np.ndarray, remove_relevancy: np.ndarray, margin: float = 0.0) -> Classification:
    """001's rule: removed where max remove relevancy > max keep relevancy + ``margin``.

    Args:
        keep_relevancy: (N, P); remove_relevancy: (N, Q).
    """
    keep_relevancy, remove_relevancy = np.asarray(keep_relevancy), np.asarray(remove_relevancy)
    if keep_relevancy.shape[1] == 0 or remove_relevancy.shape[1] == 0:
        raise InputError("both dictionaries need at least one phrase")
    kp, rp = keep_relevancy.argmax(axis=1), remove_relevancy.argmax(axis=1)
    bk = np.take_along_axis(keep_relevancy, kp[:, None], axis=1)[:, 0]
    br = np.take_along_axis(remove_relevancy, rp[:, None], axis=1)[:, 0]
    return Classification(br > bk + margin, bk, br, kp, rp)


def phrase_counts(phrases: Sequence[str], winner: np.ndarray, selected: np.ndarray) -> dict[str, int]:
    """Points of ``selected`` (N,) bool whose best phrase (``winner`` (N,) indices) is each phrase."""
    counts = np.bincount(np.asarray(winner)[np.asarray(selected, bool)], minlength=len(phrases))
    return {p: int(c) for p, c in zip(phrases, counts)}
