"""LERF relevancy, 001's classification and the dictionaries (presets, parsing, errors)."""

import math

import numpy as np
import pytest

from nerftwin.errors import InputError
from nerftwin.semantic.relevancy import (
    CANONICAL_PHRASES,
    HERITAGE_KEEP,
    HERITAGE_REMOVE,
    classify,
    dictionaries,
    parse_phrases,
    phrase_counts,
    relevancy,
    relevancy_reference,
)


def test_relevancy_hand_computed():
    # φ = e0; query q = e0 (φ·q = 1); canonicals c1 = e1 (φ·c = 0), c2 = (0.6, 0.8) (φ·c = 0.6)
    # pairwise softmaxes: e/(1+e) = 0.7311 and e/(e^0.6+e) = 1/(1+e^-0.4) = 0.5987; min = 0.5987
    phi = np.array([[1.0, 0.0]])
    q = np.array([[1.0, 0.0]])
    c = np.array([[0.0, 1.0], [0.6, 0.8]])
    assert relevancy(phi, q, c)[0, 0] == pytest.approx(1 / (1 + math.exp(-0.4)), abs=1e-6)
    assert relevancy(phi, q, c[:1])[0, 0] == pytest.approx(math.e / (1 + math.e), abs=1e-6)
    # a query equal to a canonical phrase scores exactly 1/2
    assert relevancy(phi, c[1:], c)[0, 0] == pytest.approx(0.5, abs=1e-6)


def test_relevancy_matches_reference():
    rng = np.random.default_rng(0)
    unit = lambda a: a / np.linalg.norm(a, axis=1, keepdims=True)  # noqa: E731
    phi, q, c = unit(rng.normal(size=(50, 8))), unit(rng.normal(size=(6, 8))), unit(rng.normal(size=(4, 8)))
    np.testing.assert_allclose(relevancy(phi, q, c), relevancy_reference(phi, q, c), atol=1e-6)
    with pytest.raises(InputError):
        relevancy(phi, q, np.zeros((0, 8)))


def test_classify_rule_and_margin():
    keep = np.array([[0.6, 0.7], [0.6, 0.5], [0.55, 0.5]])
    remove = np.array([[0.65, 0.1], [0.2, 0.62], [0.5, 0.58]])
    result = classify(keep, remove)
    np.testing.assert_array_equal(result.removed, [False, True, True])  # 0.65 < 0.7; 0.62 > 0.6; 0.58 > 0.55
    np.testing.assert_array_equal(result.keep_phrase, [1, 0, 0])
    np.testing.assert_array_equal(result.remove_phrase, [0, 1, 1])
    np.testing.assert_allclose(result.best_remove, [0.65, 0.62, 0.58])
    np.testing.assert_array_equal(classify(keep, remove, margin=0.025).removed, [False, False, True])
    # a negative margin sends near-ties to removal: 0.65 > 0.7 − 0.06, but not > 0.7 − 0.04
    np.testing.assert_array_equal(classify(keep, remove, margin=-0.06).removed, [True, True, True])
    np.testing.assert_array_equal(classify(keep, remove, margin=-0.04).removed, [False, True, True])
    assert phrase_counts(["a", "b"], result.remove_phrase, result.removed) == {"a": 0, "b": 2}
    with pytest.raises(InputError):
        classify(keep, np.zeros((3, 0)))


def test_heritage_preset_is_table_1():
    words = dictionaries("heritage")
    assert words.keep == HERITAGE_KEEP and words.remove == HERITAGE_REMOVE
    assert set(words.keep) == {
        "wall",
        "floor",
        "door",
        "doorframe",
        "ceiling",
        "structural beam",
        "window",
        "windowsill",
    }
    assert len(words.remove) == 23 and {
        "chair",
        "table",
        "lamp",
        "shelf",
        "bookshelf",
        "furniture",
        "instrument",
    } <= set(words.remove)
    assert set(CANONICAL_PHRASES) == {"object", "things", "stuff", "texture"}


def test_phrase_lists_replace_the_preset_and_errors():
    words = dictionaries("heritage", remove=" chair ; table;;chair ")
    assert words.remove == ("chair", "table") and words.keep == HERITAGE_KEEP
    words = dictionaries("none", keep="wall", remove="chair")
    assert words.keep == ("wall",) and words.preset is None
    assert parse_phrases("light   fixture;lamp") == ("light fixture", "lamp")
    with pytest.raises(InputError, match="unknown phrase preset"):
        dictionaries("museum")
    with pytest.raises(InputError, match="holds no phrase"):
        dictionaries("heritage", keep=" ; ")
    with pytest.raises(InputError, match="remove dictionary is empty"):
        dictionaries("none", keep="wall")
    with pytest.raises(InputError, match="both"):
        dictionaries("heritage", keep="wall;chair")
