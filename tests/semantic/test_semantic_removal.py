"""Per-point removal pieces: auto and fixed scales, visibility by projection, the projection vote, options."""

import numpy as np
import pytest

from nerftwin.cameras import Cameras, look_at
from nerftwin.errors import InputError
from nerftwin.semantic.relevancy import dictionaries
from nerftwin.semantic.removal import (
    RemovalConfig,
    candidate_scales,
    parse_scale,
    preview_colours,
    projection_embedder,
    remove_by_words,
    sightings,
)
from nerftwin.synthetic.encoder import SyntheticColourEncoder


def test_auto_scores_each_point_at_its_best_scale():
    enc = SyntheticColourEncoder()
    wall, chair = enc.encode_text(["wall", "chair"])

    def embed(index, scale):
        # points 0-1: chair at every scale; point 2: chair at the small scale, mostly wall (0.8, 0.6) at the
        # large one; point 3: wall. Point 2, auto: chair 1/(1+e^-1) = 0.731 beats wall 1/(1+e^-0.8) = 0.690
        out = np.tile(wall, (len(index), 1))
        out[index < 2] = chair
        out[index == 2] = chair if scale < 0.5 else 0.8 * wall + 0.6 * chair
        return out

    words = dictionaries("heritage")
    auto = remove_by_words(4, embed, enc, words, np.array([0.1, 1.0]))
    assert auto.removed.tolist() == [True, True, True, False]
    fixed = remove_by_words(4, embed, enc, words, np.array([0.1, 1.0]), RemovalConfig(scale=1.0))
    assert fixed.removed.tolist() == [True, True, False, False] and fixed.candidates == [1.0]
    summary = auto.summary()
    assert summary["remove"]["chair"] == 3 and summary["keep"]["wall"] == 1 and summary["n_removed"] == 3
    assert summary["scales"]["chair"] == pytest.approx(0.1) and summary["scales"]["door"] is None
    # the relevancies are LERF's: chair at a pure chair embedding is 1 / (1 + e^-1) (canonical phrases are orthogonal)
    assert auto.classification.best_remove[0] == pytest.approx(1 / (1 + np.exp(-1.0)), abs=1e-6)


def test_sightings_keep_only_visible_views_and_projection_votes():
    # two cameras 2 m in front of the plane z = 0 looking at it; a depth map of that plane
    poses = np.stack(
        [
            look_at(np.array([0.0, 0.0, 2.0]), np.zeros(3), up=np.array([0.0, 1.0, 0.0])),
            look_at(np.array([0.5, 0.0, 2.0]), np.array([0.5, 0.0, 0.0]), up=np.array([0.0, 1.0, 0.0])),
        ]
    )
    cams = Cameras(poses, 20.0, 20.0, 10.0, 10.0, 20, 20)
    from nerftwin.scene.rays import camera_rays

    def depth(i):
        o, d = camera_rays(cams, i)
        return (-o[:, 2] / d[:, 2]).reshape(20, 20)

    points = np.array(
        [[0.1, 0.1, 0.0], [0.1, 0.1, -0.5], [5.0, 0.0, 0.0]]
    )  # on the plane, behind it, outside both views
    seen = sightings(points, cams, [0, 1], depth)
    assert seen.point.tolist() == [0, 0]
    assert seen.size_per_fraction[0] == pytest.approx(20 / 20 * np.linalg.norm(points[0] - [0, 0, 2]))

    class Pyramid:  # embeds every pixel as its view: view 0 → e0, view 1 → e1
        dim = 2

        class config:
            fractions = np.array([0.05, 0.5])

        @staticmethod
        def targets(image_ids, u, v, f):
            return np.eye(2)[image_ids]

    emb = projection_embedder(seen, Pyramid, 3)(np.arange(3), 0.1)
    np.testing.assert_allclose(emb, [[2**-0.5, 2**-0.5], [0, 0], [0, 0]], atol=1e-6)  # mean of both views; unseen: zero


def test_options_and_helpers():
    assert parse_scale("auto") is None and parse_scale("0.25") == 0.25
    with pytest.raises(InputError):
        parse_scale("big")
    with pytest.raises(InputError):
        parse_scale("-1")
    with pytest.raises(InputError):
        RemovalConfig(mode="magic")
    np.testing.assert_allclose(candidate_scales(0.1, 10.0, 3), [0.1, 1.0, 10.0])
    colours = preview_colours(np.array([0.7, 0.5]), np.array([0.5, 0.7]))
    assert colours[0, 2] > colours[0, 0] and colours[1, 0] > colours[1, 2]  # kept blue, removed red
