"""Held-out quality of the reference NeRF after a training budget; prints JSON.

Trains on the synthetic ``object`` scene (or any data set given with --data, e.g.
../shared/data/lego_100) and evaluates PSNR / SSIM / LPIPS on its test split.

Usage:
    python benchmarks/vanilla_quality.py [--data DIR] [--size 64] [--views 60]
        [--config full|reduced] [--max-steps N] [--max-seconds S] [--device auto]
        [--lpips-weights lpips_alex.pt] [--threads N] [--record]

``full`` is the paper's network (8×256, 64 + 128 samples, 1024 rays, lr 5e-4); ``reduced`` is the
CI test's (4×64, 24 + 24 samples, 256 rays, lr 5e-3).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from nerftwin.evaluate.heldout import EvalConfig, evaluate_run
from nerftwin.scene.dataset import load_dataset
from nerftwin.synthetic import write_synthetic
from nerftwin.train.checkpoint import load_checkpoint
from nerftwin.train.trainer import TrainConfig, train
from table import add_record_option, recorded, row_id, source_options

CONFIGS = {
    "full": ({}, dict(batch_size=1024, lr=5e-4)),
    "reduced": (
        {
            "n_layers": 4,
            "width": 64,
            "skip_layer": -1,
            "view_width": 32,
            "n_coarse": 24,
            "n_fine": 24,
            "pos_freqs": 6,
            "dir_freqs": 2,
        },
        dict(batch_size=256, lr=5e-3, lr_decay_steps=1200, precrop_steps=100),
    ),
}

NETWORKS = {"full": "8×256, 64+128 samples", "reduced": "4×64, 24+24 samples"}
_BUDGET = {"max_seconds": 300.0, "max_steps": 200_000, "device": "cpu"}
ROWS = {
    "vanilla_quality-1": {"data": None, "size": 64, "views": 60, "config": "reduced", **_BUDGET},
    "vanilla_quality-2": {"data": "lego_100", "size": None, "views": None, "config": "reduced", **_BUDGET},
}
"""Row id → the configuration it measured (``data``: the data set's folder name; None: the synthetic object)."""


def configuration(args: argparse.Namespace, device: str) -> dict:
    """The configuration run (``device``: cpu or cuda, where it trained), as ``ROWS`` has them."""
    return {
        **source_options(args, "data", ("size", "views")),
        "config": args.config,
        "max_seconds": args.max_seconds,
        "max_steps": args.max_steps,
        "device": device,
    }


def goal_text(args: argparse.Namespace) -> str:
    """The table's goal: the data, the network (for a data set) and the budget."""
    budget = f"{args.max_seconds:g} s" + ("" if args.max_steps == 200_000 else f" or {args.max_steps} steps")
    if args.data:
        return f"{args.config} config on `{Path(args.data).name}`, {budget}"
    return f"reference NeRF, synthetic object {args.size} px × {args.views} views, {budget}"


def figure_text(result: dict) -> str:
    """The table's figure: steps trained and the test split's PSNR (mean ± std), SSIM and LPIPS."""
    psnr, ssim, lpips = result["test_psnr"], result["test_ssim"], result["test_lpips"]
    text = f"{result['steps']} steps, {psnr['mean']:.2f} ± {psnr['std']:.2f} dB, SSIM {ssim['mean']:.3f}, "
    text += f"LPIPS {lpips['mean']:.3f}" if lpips else "no LPIPS"
    if result["data"].startswith("synthetic object "):
        return f"{result['config']} ({NETWORKS[result['config']]}): {text}"
    return f"{text} ({result['n_test_images']} views)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--views", type=int, default=60)
    parser.add_argument("--config", choices=sorted(CONFIGS), default="full")
    parser.add_argument("--max-steps", type=int, default=200_000)
    parser.add_argument("--max-seconds", type=float, default=600.0)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--lpips-weights", default=None)
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    add_record_option(parser)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    model, train_kw = CONFIGS[args.config]
    with tempfile.TemporaryDirectory() as tmp:
        data = args.data
        if data is None:
            data = Path(tmp) / "object"
            write_synthetic("object", data, size=args.size, views=args.views)
        dataset = load_dataset(data)
        config = TrainConfig(
            max_steps=args.max_steps,
            max_seconds=args.max_seconds,
            device=args.device,
            checkpoint_every=10**9,
            log_every=50,
            **train_kw,
        )
        start = time.perf_counter()
        result = train(dataset, Path(tmp) / "run", config, model)
        wall = time.perf_counter() - start
        ckpt = load_checkpoint(
            Path(tmp) / "run", "cuda" if torch.cuda.is_available() and args.device != "cpu" else "cpu"
        )
        metrics = evaluate_run(
            ckpt,
            dataset,
            Path(tmp) / "run",
            EvalConfig(split="test", lpips_weights=args.lpips_weights, write_images=False),
        )
    report = {
        "data": str(args.data) if args.data else f"synthetic object {args.size}px x {args.views} views",
        "config": args.config,
        "device": str(ckpt.device),
        "threads": torch.get_num_threads(),
        "steps": result.step,
        "train_seconds": round(result.elapsed_s, 1),
        "wall_seconds": round(wall, 1),
        "steps_per_second": round(result.step / max(result.elapsed_s, 1e-9), 3),
        "test_psnr": metrics["psnr"],
        "test_ssim": metrics["ssim"],
        "test_lpips": metrics["lpips"],
        "lpips_reason": metrics["lpips_reason"],
        "n_test_images": metrics["n_images"],
    }
    print(json.dumps(report, indent=2))
    row = row_id("vanilla_quality", configuration(args, ckpt.device.type), ROWS)
    recorded(args, row, "`vanilla_quality.py`", goal_text(args), figure_text(report))


if __name__ == "__main__":
    main()
