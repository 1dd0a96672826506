"""Train for fixed wall-clock budgets and report held-out quality; prints JSON lines.

Each budget runs in its own process (so its peak memory is its own):
    {"scene", "size", "views", "model", "budget_s", "steps", "test_psnr", "test_ssim", "peak_rss_mb", "threads"}

Usage:
    python benchmarks/train_speed.py --scene object --size 100 --views 69 --budgets 10,120,300
    python benchmarks/train_speed.py --data ../shared/data/lego_100 --budgets 300
    python benchmarks/train_speed.py --data ../shared/data/lego_200 --budgets 120 --device cuda  # GPU: adds peak_gpu_mb
    python benchmarks/train_speed.py ... --peer-venv /tmp/peer      # also nerfstudio's nerfacto (separate venv)

``--views 69`` gives 60 training views (every 8th view is held out for test).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path


def child(args: argparse.Namespace) -> None:
    import torch

    torch.set_num_threads(args.threads)
    from nerftwin.evaluate.heldout import EvalConfig, evaluate_run
    from nerftwin.field.registry import train_defaults
    from nerftwin.scene.dataset import load_dataset
    from nerftwin.train.checkpoint import load_checkpoint
    from nerftwin.train.trainer import TrainConfig, train

    dataset = load_dataset(args.data_path)
    run = Path(args.run)
    config = TrainConfig(
        model=args.model,
        max_seconds=args.budget,
        background=args.background,
        checkpoint_every=10**9,
        device=args.device,
        **{**train_defaults(args.model), "max_steps": 10**9},
    )
    result = train(dataset, run, config, overwrite=True)
    metrics = evaluate_run(load_checkpoint(run), dataset, run, EvalConfig(write_images=False))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    gpu = (
        {"peak_gpu_mb": round(torch.cuda.max_memory_allocated() / 2**20, 1), "gpu": torch.cuda.get_device_name()}
        if torch.cuda.is_initialized()
        else {}
    )
    print(
        json.dumps(
            {
                **gpu,
                "steps": result.step,
                "train_s": round(result.elapsed_s, 1),
                "test_psnr": round(metrics["psnr"]["mean"], 2),
                "test_ssim": round(metrics["ssim"]["mean"], 4),
                "peak_rss_mb": round(peak, 1),
            }
        )
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="object", help="synthetic scene (ignored with --data)")
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--views", type=int, default=69)
    parser.add_argument("--data", help="a real data set instead of a synthetic scene")
    parser.add_argument("--model", default="fast")
    parser.add_argument("--budgets", default="120,300", help="comma-separated seconds")
    parser.add_argument("--background", default="auto", help="training background (default: auto, as `nerftwin train`)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--device", default="auto", help="auto (CUDA when available), cpu or cuda, as `nerftwin train --device`"
    )
    parser.add_argument(
        "--peer-venv", help="nerfstudio venv prefix (see ../shared/peers/nerfstudio); runs nerfacto on the same data"
    )
    parser.add_argument("--_child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--data-path", help=argparse.SUPPRESS)
    parser.add_argument("--run", help=argparse.SUPPRESS)
    parser.add_argument("--budget", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args._child:
        child(args)
        return
    background = args.background
    with tempfile.TemporaryDirectory() as tmp:
        if args.data:
            data, scene = args.data, Path(args.data).name
        else:
            from nerftwin.synthetic import write_synthetic

            data, scene = os.path.join(tmp, "data"), args.scene
            write_synthetic(args.scene, data, size=args.size, views=args.views, texture=True)
        for budget in [float(b) for b in args.budgets.split(",")]:
            cmd = [
                sys.executable,
                __file__,
                "--_child",
                "--data-path",
                data,
                "--run",
                os.path.join(tmp, f"run_{budget:g}"),
                "--budget",
                str(budget),
                "--model",
                args.model,
                "--background",
                background,
                "--threads",
                str(args.threads),
                "--device",
                args.device,
            ]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                print(json.dumps({"scene": scene, "budget_s": budget, "error": proc.stderr.strip().splitlines()[-1:]}))
                continue
            figures = json.loads(proc.stdout.strip().splitlines()[-1])
            print(
                json.dumps(
                    {
                        "scene": scene,
                        "size": None if args.data else args.size,
                        "views": None if args.data else args.views,
                        "model": args.model,
                        "budget_s": budget,
                        "threads": args.threads,
                        **figures,
                    }
                ),
                flush=True,
            )
            if args.peer_venv:
                script = (
                    Path(__file__).resolve().parents[1].parent / "shared" / "peers" / "nerfstudio" / "run_nerfacto.sh"
                )
                out = os.path.join(tmp, f"peer_{budget:g}")
                env = {**os.environ, "PEER": str(Path(args.peer_venv)), "VENV": str(Path(args.peer_venv) / "venv")}
                peer = subprocess.run(
                    ["bash", str(script), data, str(int(budget)), out], capture_output=True, text=True, env=env
                )
                summary = Path(out) / "summary.json"
                record = (
                    json.loads(summary.read_text())
                    if summary.is_file()
                    else {"error": peer.stderr.strip().splitlines()[-1:]}
                )
                print(
                    json.dumps(
                        {"scene": scene, "model": "nerfacto (nerfstudio 1.1.5, CPU)", "budget_s": budget, **record}
                    ),
                    flush=True,
                )


if __name__ == "__main__":
    main()
