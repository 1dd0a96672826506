"""Compare fast-model variants at equal step counts, interleaved in ONE process; prints JSON lines.

Every variant trains on the same synthetic (or real) data set; the variants take turns, one step
each, so they share whatever load the machine is under, and each one's own step time is summed
separately. At each step count of ``--steps`` every variant is evaluated on the test views:

    {"variant", "step", "train_s", "steps_per_s", "samples_per_ray", "occupied", "test_psnr", "test_ssim"}

Variants are ``NAME:key=value;key=value`` where a key is a ``TrainConfig`` field (e.g.
``background=white``) or a model option (``FastConfig``, e.g. ``occupancy_every=4``); ``NAME:``
alone is the default configuration.

Usage:
    python benchmarks/fast_variants.py --scene tabletop --steps 100,300,600 \
        --variant 'default:' --variant 'white:background=white'

With ``--record`` the table's row of the configuration run (data, step counts, variants, background) is replaced.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import tempfile
import time
from pathlib import Path
from typing import Any

from table import add_record_option, recorded, row_id, source_options

ROWS = {
    "fast_variants": {
        "data": None,
        "scene": "tabletop",
        "size": 100,
        "views": 69,
        "steps": (60, 150, 300),
        "variants": ("a:", "b:occupancy_alpha=0.001"),
        "background": "auto",
    }
}
"""Row id → the configuration it measured (``data``: the data set's folder name; None: the synthetic ``scene``)."""
GOAL = "fast-model variants interleaved in one process at equal steps"


def figure_text(records: list[dict]) -> str:
    """The table's figure from the JSON lines printed: each variant's PSNR at each step count, then its speed."""
    if not records:
        return "no evaluation"
    steps = sorted({r["step"] for r in records})
    parts = [
        f"step {step}: " + ", ".join(f"{r['variant']} {r['test_psnr']:.2f} dB" for r in records if r["step"] == step)
        for step in steps
    ]
    last = [r for r in records if r["step"] == steps[-1]]
    speed = ", ".join(
        f"{r['variant']} {r['steps_per_s']:.2f}"
        + ("" if r["samples_per_ray"] is None else f" ({r['samples_per_ray']:g} samples/ray)")
        for r in last
    )
    return f"{records[0]['scene']}: " + "; ".join(parts) + f"; steps/s {speed}"


def parse_variant(text: str) -> tuple[str, dict[str, str], dict[str, str]]:
    """``NAME:k=v;k=v`` → (name, training overrides, model overrides)."""
    from nerftwin.train.trainer import TrainConfig

    name, _, rest = text.partition(":")
    train_keys = {f.name for f in dataclasses.fields(TrainConfig)}
    train_over: dict[str, str] = {}
    model_over: dict[str, str] = {}
    for item in filter(None, (s.strip() for s in rest.split(";"))):
        key, _, value = item.partition("=")
        (train_over if key in train_keys else model_over)[key] = value
    return name, train_over, model_over


class Variant:
    """One model being trained step by step (the trainer's loop, without checkpoints or logs)."""

    def __init__(
        self, name: str, dataset: Any, train_over: dict[str, str], model_over: dict[str, str], default_background: str
    ) -> None:
        import torch

        from nerftwin.field.registry import build_model, model_config, train_defaults
        from nerftwin.render.frame import make_frame
        from nerftwin.train.rays import build_ray_pool
        from nerftwin.train.step import border_colour
        from nerftwin.train.trainer import TrainConfig, auto_background

        fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
        values: dict[str, Any] = {
            **train_defaults("fast"),
            "model": "fast",
            "background": default_background,
            "checkpoint_every": 10**9,
        }
        for key, value in train_over.items():
            kind = fields[key].type
            values[key] = value if kind in ("str", str) else (int(value) if kind in ("int", int) else float(value))
        self.name = name
        self.config = TrainConfig(**values)
        if self.config.background == "auto":  # as train() resolves it
            self.config = dataclasses.replace(self.config, background=auto_background(dataset, self.config.mask_mode))
        self.frame = make_frame(
            dataset.cameras.c2w,
            dataset.scene_box,
            dataset.near_far,
            self.config.contraction,
            self.config.near_plane,
            self.config.far_plane,
        )
        self.pool = build_ray_pool(
            dataset, dataset.split("train"), self.frame, self.config.downscale, self.config.mask_mode, "cpu"
        )
        self.mconfig = model_config("fast", model_over)
        torch.manual_seed(self.config.seed)
        self.model = build_model("fast", self.mconfig, self.frame.contraction)
        self.model.set_box(self.frame.box_min, self.frame.box_max)
        if self.config.background == "learned":  # as train() starts it
            with torch.no_grad():
                self.model.background_logit.copy_(torch.logit(border_colour(self.pool).clamp(0.02, 0.98)))
        self.model.train()
        self.optimizer = self.model.make_optimizer(self.config.lr)
        self.batch_gen = torch.Generator().manual_seed(self.config.seed)
        self.sample_gen = torch.Generator().manual_seed(self.config.seed + 1)
        self.step = 0
        self.seconds = 0.0
        self.samples: list[float] = []

    def train_step(self) -> None:
        from nerftwin.train.step import train_step
        from nerftwin.train.trainer import learning_rate

        start = time.perf_counter()
        if self.model.before_step(self.step):
            self.optimizer = self.model.make_optimizer(self.config.lr)
        lr = learning_rate(self.config, self.step)
        for group in self.optimizer.param_groups:
            group["lr"] = group.get("base_lr", self.config.lr) * lr / self.config.lr
        candidates = None
        train_step(
            self.model,
            self.optimizer,
            self.pool,
            candidates,
            self.config.batch_size,
            self.config.background,
            self.frame,
            self.batch_gen,
            self.sample_gen,
            self.pool.device,
        )
        self.step += 1
        self.seconds += time.perf_counter() - start
        self.samples.append(float(getattr(self.model, "last_samples_per_ray", float("nan"))))

    def evaluate(self, dataset: Any, run: Path) -> dict[str, float]:
        import numpy as np

        from nerftwin.evaluate.heldout import EvalConfig, evaluate_run
        from nerftwin.train.checkpoint import Checkpoint

        self.model.eval()
        ckpt = Checkpoint(
            self.model,
            "fast",
            self.mconfig,
            dataclasses.asdict(self.config),
            self.frame,
            dataset.cameras,
            [],
            dataset.splits,
            str(dataset.root),
            self.step,
            self.seconds,
            np.asarray(dataset.background),
        )
        metrics = evaluate_run(ckpt, dataset, run, EvalConfig(write_images=False))
        self.model.train()
        return {"test_psnr": round(metrics["psnr"]["mean"], 2), "test_ssim": round(metrics["ssim"]["mean"], 4)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="tabletop", help="synthetic scene (ignored with --data)")
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--views", type=int, default=69, help="69 views: 60 train, every 8th held out")
    parser.add_argument("--data", help="a real data set instead of a synthetic scene")
    parser.add_argument("--steps", default="100,300,600", help="comma-separated step counts at which to evaluate")
    parser.add_argument("--variant", action="append", default=[], help="NAME:key=value;key=value (repeatable)")
    parser.add_argument(
        "--background",
        default="auto",
        help="training background of every variant unless it sets its own (default: auto, as `nerftwin train`)",
    )
    parser.add_argument("--threads", type=int, default=2)
    add_record_option(parser)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    from nerftwin.scene.dataset import load_dataset

    default_background = args.background
    checkpoints = sorted(int(s) for s in args.steps.split(","))
    with tempfile.TemporaryDirectory() as tmp:
        if args.data:
            data, scene = args.data, Path(args.data).name
        else:
            from nerftwin.synthetic import write_synthetic

            data, scene = os.path.join(tmp, "data"), args.scene
            write_synthetic(args.scene, data, size=args.size, views=args.views, texture=True)
        dataset = load_dataset(data)
        variants = []
        for text in args.variant or ["default:"]:
            name, train_over, model_over = parse_variant(text)
            variants.append(Variant(name, dataset, train_over, model_over, default_background))
        load_start = os.getloadavg()[0]
        records = []
        for target in checkpoints:
            while variants[0].step < target:
                for v in variants:
                    v.train_step()
            for v in variants:
                figures = v.evaluate(dataset, Path(tmp) / f"eval_{v.name}")
                recent = [s for s in v.samples[-20:] if s == s]
                records.append(
                    {
                        "scene": scene,
                        "variant": v.name,
                        "step": v.step,
                        "train_s": round(v.seconds, 1),
                        "steps_per_s": round(v.step / v.seconds, 3),
                        "background": v.config.background,
                        "samples_per_ray": round(sum(recent) / len(recent), 1) if recent else None,
                        "occupied": round(float(v.model.grid.occupancy.float().mean()), 4),
                        **figures,
                        "load_avg": [round(load_start, 1), round(os.getloadavg()[0], 1)],
                        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
                    }
                )
                print(json.dumps(records[-1]), flush=True)
    config = {
        **source_options(args, "data", ("scene", "size", "views")),
        "steps": tuple(checkpoints),
        "variants": tuple(args.variant or ["default:"]),
        "background": args.background,
    }
    recorded(args, row_id("fast_variants", config, ROWS), "`fast_variants.py`", GOAL, figure_text(records))


if __name__ == "__main__":
    main()
