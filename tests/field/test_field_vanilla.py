"""The reference NeRF field and model, and the model registry."""

import pytest
import torch
from engine_fixtures import one_thread  # noqa: F401 (autouse fixture)

from nerftwin.errors import InputError
from nerftwin.field.registry import MODELS, build_model, model_config
from nerftwin.field.vanilla import NeRFMLP, VanillaConfig, VanillaNeRF
from nerftwin.render.model import Field, RadianceModel


def test_default_config_is_the_paper():
    c = VanillaConfig()
    assert (c.n_layers, c.width, c.skip_layer, c.pos_freqs, c.dir_freqs, c.view_width) == (8, 256, 4, 10, 4, 128)
    mlp = NeRFMLP(c)
    assert mlp.trunk[0].in_features == 63 and mlp.trunk[5].in_features == 256 + 63  # skip after layer 4
    assert mlp.view.in_features == 256 + 27
    assert sum(p.numel() for p in mlp.parameters()) == 595_844  # NeRF's 8×256 network


def test_field_interface_shapes_and_density():
    torch.manual_seed(0)
    field = NeRFMLP(VanillaConfig(n_layers=3, width=32, skip_layer=1, view_width=16), contraction="linf")
    assert isinstance(field, Field)
    x = torch.randn(10, 3) * 3
    d = torch.nn.functional.normalize(torch.randn(10, 3), dim=-1)
    rgb, sigma = field(x, d)
    assert (
        rgb.shape == (10, 3) and sigma.shape == (10,) and (rgb >= 0).all() and (rgb <= 1).all() and (sigma >= 0).all()
    )
    assert torch.allclose(field.density(x), sigma)


def test_render_rays_outputs_and_determinism():
    torch.manual_seed(0)
    model = build_model(
        "vanilla", VanillaConfig(n_layers=2, width=16, skip_layer=0, view_width=8, n_coarse=8, n_fine=16)
    )
    assert isinstance(model, RadianceModel) and model.field is model.fine
    o = torch.zeros(6, 3)
    d = torch.nn.functional.normalize(torch.randn(6, 3), dim=-1)
    near, far = torch.full((6,), 0.1), torch.full((6,), 2.0)
    out = model.render_rays(o, d, near, far, torch.ones(6, 3))
    assert out["rgb"].shape == (6, 3) and out["t"].shape == (6, 24) and out["weights"].shape == (6, 24)
    assert "rgb_coarse" in out and out["depth"].shape == (6,)
    again = model.render_rays(o, d, near, far, torch.ones(6, 3))
    assert torch.equal(out["rgb"], again["rgb"])  # no jitter → deterministic
    out["rgb"].sum().backward()
    assert model.fine.trunk[0].weight.grad is not None


def test_coarse_only_model():
    model = VanillaNeRF(VanillaConfig(n_layers=2, width=16, skip_layer=-1, view_width=8, n_coarse=4, n_fine=0))
    assert model.fine is None and model.field is model.coarse
    out = model.render_rays(
        torch.zeros(2, 3), torch.tensor([[0.0, 0.0, 1.0]] * 2), torch.ones(2), torch.full((2,), 2.0), torch.zeros(2, 3)
    )
    assert out["t"].shape == (2, 4) and "rgb_coarse" not in out


def test_registry_and_config_errors():
    assert "vanilla" in MODELS
    config = model_config(
        "vanilla", {"n_layers": "4", "width": "64", "skip_layer": "2", "density_activation": "softplus"}
    )
    assert config.n_layers == 4 and config.width == 64 and config.density_activation == "softplus"
    with pytest.raises(InputError, match="no option"):
        model_config("vanilla", {"depth": 3})
    with pytest.raises(InputError, match="not a valid"):
        model_config("vanilla", {"width": "wide"})
    with pytest.raises(InputError, match="unknown model"):
        build_model("instant")
    with pytest.raises(InputError, match="skip_layer"):
        VanillaConfig(n_layers=4)  # skip after layer 4 needs more layers
    with pytest.raises(InputError):
        VanillaConfig(density_activation="exp")
