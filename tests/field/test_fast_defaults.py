"""Training defaults of the fast model: the background chosen from the data ("auto")."""

import pytest
import torch

from nerftwin.scene.dataset import load_dataset
from nerftwin.synthetic import write_synthetic
from nerftwin.train.checkpoint import load_checkpoint
from nerftwin.train.trainer import TrainConfig, auto_background, train


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("tabletop")
    write_synthetic("tabletop", root, size=16, views=9, supersample=1)
    return root


def test_auto_background_is_learned_only_for_opaque_images_of_unbounded_scenes(data):
    dataset = load_dataset(data)  # RGB renders: the green screen and the grey beyond it are in the images
    assert dataset.alpha(0) is None
    assert auto_background(dataset, "loss", "linf") == "learned"
    assert auto_background(dataset, "loss", "none") == "white"  # a box: the world beyond is painted on its faces
    dataset.mask_paths = [data / "gt" / "masks" / p.name for p in dataset.image_paths]
    assert auto_background(dataset, "alpha", "linf") == "white"  # masks as alpha: composited on white
    assert auto_background(dataset, "loss", "linf") == "learned"  # masks only restrict the loss


def test_training_with_auto_stores_the_resolved_background(data, tmp_path):
    torch.set_num_threads(1)
    for contraction, resolved in (("none", "white"), ("linf", "learned")):
        config = TrainConfig(
            model="fast",
            background="auto",
            max_steps=2,
            batch_size=64,
            checkpoint_every=10,
            precrop_steps=0,
            contraction=contraction,
        )
        train(
            load_dataset(data),
            tmp_path / contraction,
            config,
            {"resolution_start": 8, "resolution": 8, "upsample_steps": ""},
        )
        ckpt = load_checkpoint(tmp_path / contraction)
        assert ckpt.train_config["background"] == resolved
        expected = torch.sigmoid(ckpt.model.background_logit.detach()) if resolved == "learned" else torch.ones(3)
        torch.testing.assert_close(ckpt.render_background(), expected)


def test_a_learned_background_starts_from_the_border_colour(data, tmp_path):
    import numpy as np

    torch.set_num_threads(1)
    dataset = load_dataset(data)
    ring = []
    for i in dataset.split("train"):  # pixels whose centre is at least 0.9 of the half-size from the image centre
        image = dataset.image(int(i))
        h, w = image.shape[:2]
        rows, cols = np.meshgrid(np.arange(h) + 0.5, np.arange(w) + 0.5, indexing="ij")
        centrality = np.maximum(np.abs(cols - w / 2) / (w / 2), np.abs(rows - h / 2) / (h / 2))
        ring.append(image[centrality >= 0.9])
    expected = np.median(np.concatenate(ring), axis=0)
    config = TrainConfig(
        model="fast", background="learned", max_steps=0, batch_size=64, checkpoint_every=10, precrop_steps=0
    )
    train(dataset, tmp_path / "run", config, {"resolution_start": 8, "resolution": 8, "upsample_steps": ""})
    start = load_checkpoint(tmp_path / "run").model.learned_background()
    np.testing.assert_allclose(start.detach().numpy(), expected, atol=2e-3)
