"""Time the fast field's C kernels against their PyTorch reference, in one process; prints JSON.

Two workloads, each run both ways (``NERFTWIN_NATIVE=1`` and ``0``) in alternation, best of ``--repeats``:

- rendering ``--rays`` rays without gradient (what eval, render and export do);
- a training step of 4,096 rays: march, both passes, backward and ``LazyAdam``.

The field is a trained checkpoint (``--run``; a fox run is the case issue 25 names) or, without one, a
hazy grid made here: ``--resolution`` points a side, dense blobs in a haze of random density, random colours.
The outputs of the two ways are compared too (largest colour difference).

Usage: python benchmarks/kernel_speed.py [--run RUN] [--resolution 160] [--rays 200000] [--repeats 3] [--record]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import torch

from table import add_record_option, recorded, row_id, source_options

ROWS = {"kernel_speed": {"run": None, "resolution": 160, "rays": 200000}}
"""Row id → the configuration it measured (``run``: the name of a given run folder; None: the grid made here)."""


def hazy_model(resolution: int, seed: int = 0):
    """A fast model of ``resolution``³ points over [−1, 1]³: 12 dense blobs in a haze, random SH colours, its
    occupancy, in eval mode."""
    from nerftwin.field.fast import FastConfig, FastModel

    model = FastModel(FastConfig(resolution_start=resolution, resolution=resolution, upsample_steps=()), "none")
    grid = model.grid
    generator = torch.Generator().manual_seed(seed)
    points = grid.grid_points()
    raw = -6.0 + 2.0 * torch.randn(len(points), generator=generator)
    for _ in range(12):
        centre = torch.rand(3, generator=generator) * 1.4 - 0.7
        inside = ((points - centre) ** 2).sum(dim=1) < (0.1 + 0.2 * float(torch.rand(1, generator=generator))) ** 2
        raw[inside] = 4.0 + 2.0 * torch.randn(int(inside.sum()), generator=generator)
    with torch.no_grad():
        grid.density_grid[:, 0] = raw
        grid.colour_grid.normal_(0, 1, generator=generator)
    grid.update_occupancy()
    return model.eval()


def random_rays(n: int, seed: int) -> tuple[torch.Tensor, ...]:
    """Rays from a sphere of radius 3 into [−0.8, 0.8]³: origins, directions, near, far, background."""
    generator = torch.Generator().manual_seed(seed)
    origins = torch.nn.functional.normalize(torch.randn(n, 3, generator=generator), dim=1) * 3.0
    targets = torch.rand(n, 3, generator=generator) * 1.6 - 0.8
    directions = torch.nn.functional.normalize(targets - origins, dim=1)
    return origins, directions, torch.full((n,), 0.5), torch.full((n,), 6.0), torch.ones(n, 3)


def checkpoint_rays(checkpoint, n: int, seed: int) -> tuple[torch.Tensor, ...]:
    """``n`` rays through random pixels of a run's training cameras, in its model frame."""
    import numpy as np

    from nerftwin.scene.rays import camera_rays, pixel_centres

    rng = np.random.default_rng(seed)
    cameras = checkpoint.cameras
    index = rng.integers(len(cameras), size=n)
    numbers = rng.integers(cameras.width[index] * cameras.height[index])
    uv = np.concatenate(
        [pixel_centres(int(cameras.width[i]), int(cameras.height[i]), numbers[index == i]) for i in range(len(cameras))]
    )
    order = np.concatenate([np.nonzero(index == i)[0] for i in range(len(cameras))])
    world = camera_rays(cameras, index[order], uv)
    o, d = (torch.as_tensor(a, dtype=torch.float32) for a in checkpoint.frame.rays_to_model(*world))
    near, far = checkpoint.frame.near_far(o, d)
    return o, d, near, far, checkpoint.render_background()[None].expand(n, 3).contiguous()


def time_both(work, repeats: int) -> dict[str, float]:
    """Best seconds of ``work()`` with the kernels on ("native") and off ("torch"), alternating."""
    best = {"native": float("inf"), "torch": float("inf")}
    for _ in range(repeats):
        for name, flag in (("native", "1"), ("torch", "0")):
            os.environ["NERFTWIN_NATIVE"] = flag
            start = time.perf_counter()
            work()
            best[name] = min(best[name], time.perf_counter() - start)
    os.environ.pop("NERFTWIN_NATIVE")
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", help="a trained fast-model run folder (default: a hazy grid made here)")
    parser.add_argument("--resolution", type=int, default=160, help="points a side of the grid made here")
    parser.add_argument("--rays", type=int, default=200_000, help="rays rendered per timing")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    add_record_option(parser)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    from nerftwin.render import grid_march

    if not grid_march.available():
        from nerftwin.render import native

        raise SystemExit(f"the kernels are not available: {native.unavailable_reason(grid_march.KERNEL)}")
    if args.run:
        from nerftwin.train.checkpoint import load_checkpoint

        checkpoint = load_checkpoint(args.run)
        model = checkpoint.model.eval()
        rays = checkpoint_rays(checkpoint, args.rays, 0)
        batch = checkpoint_rays(checkpoint, 4096, 1)
    else:
        model = hazy_model(args.resolution)
        rays, batch = random_rays(args.rays, 0), random_rays(4096, 1)
    renders: dict[str, torch.Tensor] = {}

    def render() -> None:
        with torch.no_grad():
            renders[os.environ["NERFTWIN_NATIVE"]] = model.render_rays(*rays)["rgb"]

    optimizer = model.make_optimizer(5e-4)
    generator = torch.Generator().manual_seed(2)

    def step() -> None:
        model.train()
        out = model.render_rays(*batch, perturb=True, generator=generator)
        loss = ((out["rgb"] - 0.5) ** 2).mean() + out.get("loss_tv", 0.0) + out.get("loss_sparsity", 0.0)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        model.eval()

    step()  # the optimiser's state, and the kernels built, before timing
    render_s = time_both(render, args.repeats)
    step_s = time_both(step, args.repeats)
    result = {
        "field": args.run or f"hazy grid {args.resolution}³",
        "grid": [int(n) for n in model.grid.shape],
        "rays": args.rays,
        "render_s": {k: round(v, 3) for k, v in render_s.items()},
        "render_speedup": round(render_s["torch"] / render_s["native"], 2),
        "step_s": {k: round(v, 4) for k, v in step_s.items()},
        "step_speedup": round(step_s["torch"] / step_s["native"], 2),
        "render_max_rgb_difference": float((renders["1"] - renders["0"]).abs().max()),
        "threads": args.threads,
    }
    print(json.dumps(result))
    figure = (
        f"grid {' × '.join(str(n) for n in result['grid'])}: {args.rays:,} rays rendered in "
        f"**{render_s['native']:.2f} s** (PyTorch {render_s['torch']:.2f} s, ×{result['render_speedup']}), a 4,096-ray "
        f"step **{step_s['native']:.3f} s** (PyTorch {step_s['torch']:.3f} s, ×{result['step_speedup']}); colours "
        f"within {result['render_max_rgb_difference']:.1e}"
    )
    config = {**source_options(args, "run"), "resolution": None if args.run else args.resolution, "rays": args.rays}
    goal = "the C kernels against their PyTorch reference: rendering and a training step, same outputs"
    recorded(args, row_id("kernel_speed", config, ROWS), "`kernel_speed.py`", goal, figure)


if __name__ == "__main__":
    main()
