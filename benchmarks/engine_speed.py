"""Speed of the engine's hot paths; prints JSON (medians of --repeats).

* training step (rays/s) and full-image rendering (rays/s) of the reference NeRF, paper-sized
  (8×256, 64 + 128 samples) and CI-sized (4×64, 24 + 24);
* SSIM of a 400×400 RGB image: ``ssim_torch`` vs scikit-image (what ``ssim`` uses).

Usage: python benchmarks/engine_speed.py [--repeats 3] [--threads 0] [--device auto] [--record]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from nerftwin.evaluate.images import ssim_torch
from nerftwin.field.registry import build_model, model_config
from table import add_record_option, recorded, row_id

SIZES = {
    "full": {},
    "reduced": {
        "n_layers": 4,
        "width": 64,
        "skip_layer": -1,
        "view_width": 32,
        "n_coarse": 24,
        "n_fine": 24,
        "pos_freqs": 6,
        "dir_freqs": 2,
    },
}

ROWS = {"engine_speed": {"device": "cpu"}}
"""Row id → the configuration it measured."""
GOAL = "train step and render speed; SSIM torch vs scikit-image"


def figure_text(result: dict) -> str:
    """The table's figure: each size's step time and render speed, SSIM's two timings."""
    parts = []
    for name in SIZES:
        r = result[name]
        step = f"{r['train_step_s']:.{3 if r['train_step_s'] >= 1 else 2}g}"  # 12.4, 0.049
        parts.append(f"{name}: {step} s per {r['batch_rays']}-ray step, {r['render_rays_per_s']:,} rays/s rendered")
    ssim = result["ssim_400x400"]
    parts.append(
        f"SSIM 400×400: torch {ssim['ssim_torch_s']:.2g} s, skimage {ssim['skimage_s']:.2g} s "
        f"(difference {ssim['abs_difference']:.0e})"
    )
    return "; ".join(parts)


def _time(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    add_record_option(parser)
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--device", default="auto")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device("cuda" if args.device in ("auto", "cuda") and torch.cuda.is_available() else "cpu")
    results: dict = {"device": str(device), "threads": torch.get_num_threads()}
    for name, overrides in SIZES.items():
        torch.manual_seed(0)
        model = build_model("vanilla", model_config("vanilla", overrides)).to(device)
        opt = torch.optim.Adam(model.parameters(), lr=5e-4)
        batch = 1024 if name == "full" else 256
        o = torch.randn(batch, 3, device=device) * 0.1 + torch.tensor([0.0, 0.0, -3.0], device=device)
        d = torch.nn.functional.normalize(
            torch.randn(batch, 3, device=device) * 0.1 + torch.tensor([0.0, 0.0, 1.0], device=device), dim=-1
        )
        near, far = torch.full((batch,), 2.0, device=device), torch.full((batch,), 4.0, device=device)
        bg = torch.ones(batch, 3, device=device)
        gen = torch.Generator(device=device).manual_seed(0)

        def step() -> None:
            out = model.render_rays(o, d, near, far, bg, perturb=True, generator=gen)
            loss = ((out["rgb"] - 0.5) ** 2).mean() + ((out["rgb_coarse"] - 0.5) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()

        @torch.no_grad()
        def render() -> None:
            model.render_rays(o, d, near, far, bg)

        t_step, t_render = _time(step, args.repeats), _time(render, args.repeats)
        results[name] = {
            "batch_rays": batch,
            "train_step_s": round(t_step, 4),
            "train_rays_per_s": round(batch / t_step),
            "render_rays_per_s": round(batch / t_render),
            "seconds_per_100x100_image": round(1e4 / (batch / t_render), 2),
        }
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 1, (400, 400, 3))
    b = np.clip(a + rng.normal(0, 0.05, a.shape), 0, 1)
    from skimage.metrics import structural_similarity

    t_ours = _time(lambda: ssim_torch(a, b), args.repeats)
    t_sk = _time(
        lambda: structural_similarity(
            a, b, gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=1.0, channel_axis=-1
        ),
        args.repeats,
    )
    results["ssim_400x400"] = {
        "ssim_torch_s": round(t_ours, 4),
        "skimage_s": round(t_sk, 4),
        "abs_difference": abs(
            ssim_torch(a, b)
            - structural_similarity(
                a, b, gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=1.0, channel_axis=-1
            )
        ),
    }
    print(json.dumps(results, indent=2))
    row = row_id("engine_speed", {"device": device.type}, ROWS)
    recorded(args, row, "`engine_speed.py`", GOAL, figure_text(results))


if __name__ == "__main__":
    main()
