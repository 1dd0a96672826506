"""The fine grid's warm start from the coarse pass (train.warm_start): the same world field in another frame,
checked by rendering the same world rays through both models; and a run that starts from it."""

from __future__ import annotations

import json

import numpy as np
import torch

from nerftwin.field.fast import FastConfig, FastModel
from nerftwin.render.frame import make_frame
from nerftwin.train.warm_start import warm_start

BLOB = np.array([0.1, -0.05, 0.02])
"""World centre of the coarse field's ball of density."""


def _coarse_model(frame) -> FastModel:
    """A 32-point coarse field over ``frame``: a soft ball of radius 0.15 m at ``BLOB`` (σ up to 40 per metre), its
    colour red-to-blue along world x; empty elsewhere."""
    model = FastModel(FastConfig(resolution=32, resolution_start=32, upsample_steps=()), "none")
    model.set_box(frame.box_min, frame.box_max)
    grid = model.grid
    world = frame.points_to_world(grid.grid_points().numpy().astype(np.float64))
    r = np.linalg.norm(world - BLOB, axis=1)
    sigma_world = 40.0 * np.clip(1.0 - r / 0.15, 0.0, 1.0) + 1e-4
    sigma_model = torch.as_tensor(sigma_world / frame.scale, dtype=torch.float32)  # optical depth per model unit
    coeffs = torch.zeros(len(world), 3, grid.n_sh)
    coeffs[:, 0, 0] = torch.as_tensor(3.0 * world[:, 0], dtype=torch.float32) / 0.28209479  # the DC term: C0 · c
    coeffs[:, 2, 0] = torch.as_tensor(-3.0 * world[:, 0], dtype=torch.float32) / 0.28209479
    grid.assign(sigma_model, coeffs)
    return model.eval()


def _render(model: FastModel, frame, origins: np.ndarray, directions: np.ndarray) -> dict[str, np.ndarray]:
    o, d = frame.rays_to_model(origins, directions)
    o = torch.as_tensor(o, dtype=torch.float32)
    d = torch.as_tensor(d, dtype=torch.float32)
    near, far = frame.near_far(o, d)
    with torch.no_grad():
        out = model.render_rays(o, d, near, far, torch.ones(len(o), 3))
    depth = frame.distances_to_world(origins, o.numpy(), d.numpy(), out["depth_median"].numpy())
    return {"rgb": out["rgb"].numpy(), "acc": out["accumulation"].numpy(), "depth": np.asarray(depth)}


def test_the_fine_grid_starts_as_the_coarse_field_in_its_own_frame() -> None:
    c2w = np.tile(np.eye(4), (4, 1, 1))
    region = np.array([[-1.0, -1.2, -0.8], [1.4, 1.0, 1.1]])  # the loose region searched
    box = np.array([[-0.2, -0.3, -0.25], [0.35, 0.25, 0.3]])  # the box found: another centre and scale
    coarse_frame, fine_frame = make_frame(c2w, region, None, "none"), make_frame(c2w, box, None, "none")
    assert coarse_frame.scale / fine_frame.scale < 0.3  # the frames differ: 0.83 and 3.6 model units a metre
    coarse = _coarse_model(coarse_frame)
    # no density floor (occupancy_alpha 0): the transfer alone, without the fog a floor leaves for the first steps
    fine = FastModel(FastConfig(resolution=96, resolution_start=64, sh_degree=2, occupancy_alpha=0.0), "none")
    fine.set_box(fine_frame.box_min, fine_frame.box_max)
    warm_start(fine, fine_frame, coarse, coarse_frame)
    fine.eval()

    # world rays through the ball from several directions, starting outside the fine box
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(200, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    targets = BLOB + rng.uniform(-0.12, 0.12, (200, 3))
    origins = targets - 0.8 * directions
    a, b = _render(coarse, coarse_frame, origins, directions), _render(fine, fine_frame, origins, directions)
    assert 0.2 < a["acc"].mean() < 0.99  # the ball is seen, not saturated
    # the fine grid interpolates its own raw values between exact copies of the coarse field: near a soft edge,
    # where softplus bends, the two interpolations part by up to ~0.1 of opacity
    for key in ("acc", "rgb"):
        gap = np.abs(b[key] - a[key])
        assert gap.mean() < 0.015 and gap.max() < 0.15, (key, gap.mean(), gap.max())
    solid = (a["acc"] > 0.7) & (b["acc"] > 0.7)  # a median depth near half opacity jumps along the ray
    np.testing.assert_allclose(b["depth"][solid], a["depth"][solid], atol=0.02)  # metres, the coarse voxel 0.08

    # and the density itself, at world points inside the ball: σ per metre agrees in both frames
    world = BLOB + rng.uniform(-0.045, 0.045, (300, 3))  # σ ≥ 18 per metre: where softplus is all but straight
    with torch.no_grad():
        sc = coarse.grid.density(torch.as_tensor(coarse_frame.points_to_model(world), dtype=torch.float32))
        sf = fine.grid.density(torch.as_tensor(fine_frame.points_to_model(world), dtype=torch.float32))
    np.testing.assert_allclose(sf.numpy() * fine_frame.scale, sc.numpy() * coarse_frame.scale, rtol=0.1)


def test_a_run_with_a_found_box_starts_from_the_coarse_field(tmp_path) -> None:
    """Two steps after a warm start the field already renders the object; two steps from the fog, over the same
    box (given), it does not."""
    from nerftwin.render.renderer import render_camera
    from nerftwin.scene.dataset import load_dataset
    from nerftwin.synthetic.formats import write_capture
    from nerftwin.train.checkpoint import load_checkpoint
    from nerftwin.train.rays import load_frame
    from nerftwin.train.trainer import TrainConfig, train

    capture = write_capture("object", tmp_path / "cap", fmt="blender", size=40, views=24, supersample=1)
    dataset = load_dataset(capture.root)
    settings = dict(model="fast", max_steps=2, batch_size=256, checkpoint_every=10)
    train(dataset, tmp_path / "warm", TrainConfig(**settings))
    choice = json.loads((tmp_path / "warm" / "config.json").read_text())["frame"]["choice"]
    assert choice["method"] == "coarse_pass" and choice["warm_start"] == "coarse_pass"
    train(dataset, tmp_path / "cold", TrainConfig(**settings, scene_box=tuple(np.ravel(choice["box"]))))
    cold_choice = json.loads((tmp_path / "cold" / "config.json").read_text())["frame"]["choice"]
    assert "warm_start" not in cold_choice

    def psnr(run) -> float:
        ckpt = load_checkpoint(run)
        errors = []
        for i in dataset.split("train")[:4]:
            rgb = render_camera(ckpt.model, ckpt.frame, dataset.cameras, int(i), ckpt.render_background(), 4096)["rgb"]
            premultiplied, alpha, _ = load_frame(dataset, int(i))
            truth = premultiplied + (1.0 - alpha[..., None]) * ckpt.render_background().numpy()
            errors.append(np.mean((rgb - truth) ** 2))
        return float(-10 * np.log10(np.mean(errors)))

    warm, cold = psnr(tmp_path / "warm"), psnr(tmp_path / "cold")
    assert warm > cold + 4.0, (warm, cold)
