"""Quality bar: the reference NeRF (reduced size, same code) reaches ≥ 25 dB on held-out views of the
synthetic ``object`` scene, and its depth agrees with the exact ground truth."""

import numpy as np
import pytest
import torch
from engine_fixtures import one_thread  # noqa: F401 (autouse fixture)

from nerftwin.evaluate.heldout import EvalConfig, evaluate_run
from nerftwin.evaluate.lpips import LPIPS, save_lpips
from nerftwin.render.renderer import render_camera
from nerftwin.scene.dataset import load_dataset
from nerftwin.synthetic import write_synthetic
from nerftwin.train.checkpoint import load_checkpoint
from nerftwin.train.trainer import TrainConfig, train

REDUCED = {
    "n_layers": 4,
    "width": 64,
    "skip_layer": -1,
    "view_width": 32,
    "n_coarse": 24,
    "n_fine": 24,
    "pos_freqs": 6,
    "dir_freqs": 2,
}
"""4×64 instead of 8×256, 24 + 24 samples instead of 64 + 128, L = 6 / 2: the same code, CPU-sized."""


@pytest.mark.slow(25)
def test_reference_nerf_reaches_25_db_on_the_object_scene(tmp_path):
    data = tmp_path / "object"
    write_synthetic("object", data, size=40, views=40)
    dataset = load_dataset(data)
    config = TrainConfig(
        max_steps=250,
        batch_size=256,
        lr=5e-3,
        lr_decay_steps=1200,
        precrop_steps=100,
        checkpoint_every=200,
        log_every=20,
        device="cpu",
    )
    train(dataset, tmp_path / "run", config, REDUCED)
    ckpt = load_checkpoint(tmp_path / "run")
    torch.manual_seed(0)
    weights = save_lpips(LPIPS("alex"), tmp_path / "lpips.pt")  # random weights: exercises the LPIPS path only
    result = evaluate_run(ckpt, dataset, tmp_path / "run", EvalConfig(split="test", lpips_weights=str(weights)))
    print(
        f"object 40 px, 250 steps: test PSNR {result['psnr']['mean']:.2f} ± {result['psnr']['std']:.2f} dB, "
        f"SSIM {result['ssim']['mean']:.3f}"
    )
    assert result["psnr"]["mean"] >= 25.0
    assert result["ssim"]["mean"] >= 0.9
    assert result["lpips"] is not None and np.isfinite(result["lpips"]["mean"])

    # geometry: median depth along the ray vs the exact depth (along the optical axis) on the part
    from nerftwin.scene.rays import camera_rays

    gt_depth = np.load(data / "gt" / "depth.npz")["depth"]
    errors = []
    for i in dataset.split("test"):
        out = render_camera(ckpt.model, ckpt.frame, dataset.cameras, int(i), ckpt.render_background())
        _, dirs = camera_rays(dataset.cameras, int(i))
        cos = -(dirs @ dataset.cameras.c2w[i, :3, 2]).reshape(out["depth"].shape)  # ray · optical axis
        mask = dataset.mask(int(i)) if dataset.mask_paths[i] is not None else np.isfinite(gt_depth[i])
        mask = mask & np.isfinite(gt_depth[i])
        errors.append(np.abs(out["depth_median"] * cos - gt_depth[i])[mask])
    error = float(np.median(np.concatenate(errors)))
    print(f"median depth error on the part: {error * 1000:.1f} mm")
    assert error < 0.03  # a 40 px pixel is 1.8 cm wide at the part; the part is 0.5 m long
