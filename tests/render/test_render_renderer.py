"""Novel views (orbit, data-set cameras, PNG/MP4, depth) and held-out evaluation (eval.json)."""

import json

import numpy as np
import pytest
import torch
from engine_fixtures import TINY_MODEL, one_thread, tiny_object  # noqa: F401 (autouse fixture)

from nerftwin.errors import DatasetError, InputError
from nerftwin.evaluate.heldout import EvalConfig, evaluate_run
from nerftwin.evaluate.images import psnr
from nerftwin.evaluate.lpips import LPIPS, save_lpips
from nerftwin.io.images import read_image
from nerftwin.io.video import count_video_frames
from nerftwin.render.renderer import render_camera
from nerftwin.render.views import orbit_cameras, render_views, write_views
from nerftwin.scene.dataset import load_dataset
from nerftwin.train.checkpoint import load_checkpoint
from nerftwin.train.trainer import TrainConfig, train


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    data = tiny_object(tmp_path_factory.mktemp("object"))
    run = tmp_path_factory.mktemp("run")
    train(load_dataset(data), run, TrainConfig(max_steps=6, batch_size=64, lr=5e-3, device="cpu"), TINY_MODEL)
    return data, run


def test_orbit_cameras_circle_the_centre():
    from nerftwin.synthetic import camera_path

    cams = camera_path("object", 12, 16)
    orbit = orbit_cameras(cams, np.zeros(3), 8, elevation_deg=30.0, radius=2.0)
    assert len(orbit) == 8 and np.allclose(np.linalg.norm(orbit.centers, axis=1), 2.0)
    assert np.allclose(orbit.centers[:, 2], 2.0 * np.sin(np.deg2rad(30.0)), atol=0.05)  # world z up (mean camera up)
    forward = -orbit.c2w[:, :3, 2]
    to_centre = -orbit.centers / np.linalg.norm(orbit.centers, axis=1, keepdims=True)
    assert np.allclose(forward, to_centre, atol=1e-9) and orbit.width[0] == 16
    default = orbit_cameras(cams, np.zeros(3), 4)
    assert np.allclose(np.linalg.norm(default.centers, axis=1), 1.0)  # the capture's radius
    with pytest.raises(InputError):
        orbit_cameras(cams, np.zeros(3), 0)


def test_renders_are_deterministic_and_depth_is_in_world_units(trained):
    _, run = trained
    ckpt = load_checkpoint(run)
    a = render_camera(ckpt.model, ckpt.frame, ckpt.cameras, 3, ckpt.render_background(), chunk=50)
    b = render_camera(ckpt.model, ckpt.frame, ckpt.cameras, 3, ckpt.render_background(), chunk=4096)
    assert a["rgb"].shape == (16, 16, 3) and a["depth"].shape == (16, 16)
    assert np.array_equal(a["rgb"], b["rgb"])  # chunking changes nothing
    # rays through the box start ≥ 0.7 and end ≤ 1.3 from a camera at distance 1 from the centre
    inside = a["accumulation"] > 1e-3
    assert inside.any() and (a["depth"][inside] > 0.45).all() and (a["depth"][inside] < 1.55).all()


def test_write_views_mp4_and_png(trained, tmp_path):
    _, run = trained
    ckpt = load_checkpoint(run)
    frames = render_views(ckpt, orbit_cameras(ckpt.cameras, np.zeros(3), 3))
    video = write_views(tmp_path / "orbit.mp4", frames, depth=True)
    assert count_video_frames(video.rgb) == 3 and count_video_frames(video.depth) == 3
    folder = write_views(tmp_path / "frames", frames, depth=True)
    assert sorted(p.name for p in folder.rgb.iterdir()) == [
        f"{k}_{i:05d}.png" for k in ("depth", "rgb") for i in range(3)
    ]
    assert np.allclose(read_image(tmp_path / "frames" / "rgb_00001.png"), frames[1]["rgb"], atol=1 / 255)
    with pytest.raises(InputError):
        write_views(tmp_path / "x.gif", frames)
    with pytest.raises(InputError):
        write_views(tmp_path / "y.mp4", [])


def test_eval_json_images_and_lpips(trained, tmp_path, monkeypatch):
    data, run = trained
    monkeypatch.delenv("NERFTWIN_LPIPS_WEIGHTS", raising=False)
    ckpt = load_checkpoint(run)
    dataset = load_dataset(data)
    result = evaluate_run(ckpt, dataset, run)
    saved = json.loads((run / "eval.json").read_text())
    assert (
        saved["split"] == "test"
        and saved["n_images"] == 2
        and saved["lpips"] is None
        and "--lpips-weights" in saved["lpips_reason"]
    )
    assert set(saved["psnr"]) == {"mean", "std"} and len(saved["per_image"]) == 2
    # independent check of one entry: render again, compare with the image file
    first = saved["per_image"][0]
    render = render_camera(ckpt.model, ckpt.frame, ckpt.cameras, first["index"], ckpt.render_background())["rgb"]
    assert first["psnr"] == pytest.approx(psnr(dataset.image(first["index"]), render), abs=1e-9)
    assert np.isclose(saved["psnr"]["mean"], np.mean([e["psnr"] for e in result["per_image"]]))
    panel = read_image(run / "eval" / f"test_{first['index']:05d}.png")
    assert panel.shape == (16, 48, 3)
    torch.manual_seed(0)
    weights = save_lpips(LPIPS("alex"), tmp_path / "lpips.pt")
    with_lpips = evaluate_run(
        ckpt, dataset, tmp_path / "run2", EvalConfig(split="val", lpips_weights=str(weights), write_images=False)
    )
    assert with_lpips["lpips"] is None and "31 px" in with_lpips["lpips_reason"]  # 16 px images: too small for AlexNet
    assert not (tmp_path / "run2" / "eval").exists()
    with pytest.raises(DatasetError):
        evaluate_run(ckpt, dataset.subset(np.arange(8)), tmp_path / "run3")


class _Sphere(torch.nn.Module):
    """An analytic field: an opaque red ball of radius ``r`` (model units) at the origin."""

    def __init__(self, r: float) -> None:
        super().__init__()
        self.r = r

    def density(self, x):
        return torch.where(x.norm(dim=-1) < self.r, torch.full_like(x[:, 0], 1e4), torch.zeros_like(x[:, 0]))

    def forward(self, x, d):
        rgb = torch.zeros_like(x)
        rgb[:, 0] = 1.0
        return rgb, self.density(x)


@pytest.mark.parametrize("weight_filter", [True, False])
def test_render_an_analytic_sphere_gives_exact_depth_and_silhouette(weight_filter):
    """Frame, rays, samplers, hierarchical sampling and compositing against a closed form."""
    from nerftwin.field.vanilla import VanillaConfig, VanillaNeRF
    from nerftwin.render.frame import make_frame
    from nerftwin.scene.rays import camera_rays
    from nerftwin.synthetic import camera_path

    cams = camera_path("object", 4, 24)
    frame = make_frame(cams.c2w, scene_box=np.array([[-0.3] * 3, [0.3] * 3]))
    radius_world = 0.15
    model = VanillaNeRF(
        VanillaConfig(
            n_layers=1, width=4, skip_layer=-1, view_width=4, n_coarse=64, n_fine=64, weight_filter=weight_filter
        )
    )
    model.coarse = _Sphere(radius_world * frame.scale)
    model.fine = _Sphere(radius_world * frame.scale)
    out = render_camera(model, frame, cams, 1, torch.ones(3))
    o, d = camera_rays(cams, 1)
    b = (o * d).sum(-1)
    disc = b**2 - ((o * o).sum(-1) - radius_world**2)
    hit = (disc > 0).reshape(24, 24)
    t_true = (-b - np.sqrt(np.maximum(disc, 0))).reshape(24, 24)
    inner = hit & (disc.reshape(24, 24) > 0.2 * radius_world**2)  # away from the silhouette
    assert np.allclose(out["accumulation"][inner], 1.0, atol=1e-4) and np.allclose(
        out["accumulation"][~hit], 0.0, atol=1e-6
    )
    assert np.allclose(out["rgb"][inner], [1.0, 0.0, 0.0], atol=1e-3) and np.allclose(out["rgb"][~hit], 1.0, atol=1e-5)
    # coarse intervals are ≈ 0.6 m / 64 ≈ 9 mm: with the weight filter the fine samples straddle the
    # surface (error ≪ 9 mm); the original NeRF can land up to half an interval behind it
    tolerance = 2e-3 if weight_filter else 0.5 * 0.6 * np.sqrt(3) / 64
    error = np.abs(out["depth_median"][inner] - t_true[inner])
    assert error.max() < tolerance and np.abs(out["depth"][inner] - t_true[inner]).max() < tolerance
    assert (out["depth_median"][inner] >= t_true[inner] - 1e-4).all()  # never in front of the surface
