"""Train for fixed wall-clock budgets and report held-out quality; prints JSON lines.

Each budget runs in its own process (so its peak memory is its own):
    {"scene", "size", "views", "model", "budget_s", "steps", "test_psnr", "test_ssim", "peak_rss_mb", "threads"}

Usage:
    python benchmarks/train_speed.py --scene object --size 100 --views 69 --budgets 10,120,300
    python benchmarks/train_speed.py --data ../shared/data/lego_100 --budgets 300
    python benchmarks/train_speed.py --data ../shared/data/lego_200 --budgets 120 --device cuda  # GPU: adds peak_gpu_mb
    python benchmarks/train_speed.py ... --peer-venv /tmp/peer      # also nerfstudio's nerfacto (separate venv)

``--views 69`` gives 60 training views (every 8th view is held out for test). With ``--record`` the table's row of
the configuration run (data, model, budgets, background, device) is replaced.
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

from table import add_record_option, gigabytes, recorded, row_id, source_options, tick

_SYNTHETIC = {"data": None, "views": 69, "model": "fast", "background": "auto", "device": "cpu"}
_REAL = {**_SYNTHETIC, "views": None, "scene": None, "size": None, "budgets": (300.0,)}
ROWS = {
    "train_speed-1": {**_SYNTHETIC, "scene": "object", "size": 100, "budgets": (120.0, 300.0)},
    "train_speed-2": {**_SYNTHETIC, "scene": "object", "size": 200, "budgets": (300.0,)},
    "train_speed-3": {**_SYNTHETIC, "scene": "tabletop", "size": 100, "budgets": (120.0, 300.0)},
    "train_speed-4": {**_REAL, "data": "lego_100"},
    "train_speed-5": {**_REAL, "data": "lego_200"},
}
"""Row id → the configuration it measured (``data``: the data set's folder name; None: the synthetic ``scene``)."""
BARS = {
    ("object", 100, 69): {120.0: 30.0, 300.0: 32.0},
    ("tabletop", 100, 69): {120.0: 30.0, 300.0: 32.0},
    ("lego_100", None, None): {300.0: 28.0},
}
"""(scene or data set, size, views) → budget (s) → the test PSNR (dB) it must reach."""


def child(args: argparse.Namespace) -> None:
    import torch

    torch.set_num_threads(args.threads)
    from nerftwin.evaluate.heldout import EvalConfig, evaluate_run
    from nerftwin.field.registry import train_defaults
    from nerftwin.scene.dataset import load_dataset
    from nerftwin.train.checkpoint import load_checkpoint
    from nerftwin.train.trainer import TrainConfig, train

    dataset = load_dataset(args.data_path)
    views = {"train_views": len(dataset.split("train")), "test_views": len(dataset.split("test"))}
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
                **views,
                "steps": result.step,
                "train_s": round(result.elapsed_s, 1),
                "test_psnr": round(metrics["psnr"]["mean"], 2),
                "test_ssim": round(metrics["ssim"]["mean"], 4),
                "peak_rss_mb": round(peak, 1),
            }
        )
    )


def configuration(args: argparse.Namespace, device: str) -> dict:
    """The configuration run (``device``: cpu or cuda, where it trained), as ``ROWS`` has them."""
    return {
        **source_options(args, "data", ("scene", "size", "views")),
        "model": args.model,
        "budgets": tuple(float(b) for b in args.budgets.split(",")),
        "background": args.background,
        "device": device,
    }


def bars(args: argparse.Namespace) -> dict[float, float]:
    """Budget → the PSNR bar of this data (none for most)."""
    key = (Path(args.data).name, None, None) if args.data else (args.scene, args.size, args.views)
    return BARS.get(key, {}) if args.model == "fast" else {}


def goal_text(args: argparse.Namespace, records: list[dict]) -> str:
    """The table's goal: model, data, and the bars of the budgets run (or the budgets)."""
    first = next((r for r in records if "train_views" in r), {})
    if args.data:
        goal = f"`{Path(args.data).name}`"
        if first:
            goal += f" ({first['train_views']} train, {first['test_views']} test views)"
    else:
        train_views = first.get("train_views", args.views - len(range(0, args.views, 8)))
        goal = f"synthetic `{args.scene}` {args.size}² × {train_views} views"
    if args.model != "fast":
        goal = f"{args.model} model, {goal}"
    budgets = [float(b) for b in args.budgets.split(",")]
    met = [f"≥ {bars(args)[b]:g} dB at {b:g} s" for b in budgets if b in bars(args)]
    return f"{goal}: {', '.join(met)}" if met else f"{goal}, {', '.join(f'{b:g}' for b in budgets)} s"


def _is_peer(record: dict) -> bool:
    return str(record.get("model", "")).startswith("nerfacto")


def _budget_text(record: dict) -> str:
    """``1098 steps, **37.90 dB**, SSIM 0.996, 1.9 GB``: one budget's figures."""
    if "error" in record:
        return f"error: {' '.join(record['error'])}"
    if _is_peer(record):
        evals = record.get("evals") or {}
        if not evals:
            return "no evaluation"
        step = max(evals, key=int)
        return f"{step} steps, {evals[step]['psnr']:.2f} dB, SSIM {evals[step]['ssim']:.3f}"
    text = f"{record['steps']} steps, **{record['test_psnr']:.2f} dB**, SSIM {record['test_ssim']:.3f}, "
    text += gigabytes(record["peak_rss_mb"])
    return text + (f", GPU {gigabytes(record['peak_gpu_mb'])}" if "peak_gpu_mb" in record else "")


def figure_text(records: list[dict], bar: dict[float, float] | None = None) -> str:
    """The table's figure from the JSON lines printed (``bar``: budget → PSNR bar), one part per budget."""
    ours = [r for r in records if not _is_peer(r)]
    parts = []
    for record in records:
        label = f"{'nerfacto ' if _is_peer(record) else ''}{record['budget_s']:g} s: "
        parts.append(("" if len(ours) == 1 and not _is_peer(record) else label) + _budget_text(record))
    checked = [r for r in ours if r["budget_s"] in (bar or {})]
    passed = all("error" not in r and r["test_psnr"] >= bar[r["budget_s"]] for r in checked) if checked else None
    return "; ".join(parts) + tick(passed)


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
    add_record_option(parser)
    parser.add_argument("--_child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--data-path", help=argparse.SUPPRESS)
    parser.add_argument("--run", help=argparse.SUPPRESS)
    parser.add_argument("--budget", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args._child:
        child(args)
        return
    background = args.background
    records: list[dict] = []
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
                records.append({"scene": scene, "budget_s": budget, "error": proc.stderr.strip().splitlines()[-1:]})
                print(json.dumps(records[-1]))
                continue
            figures = json.loads(proc.stdout.strip().splitlines()[-1])
            records.append(
                {
                    "scene": scene,
                    "size": None if args.data else args.size,
                    "views": None if args.data else args.views,
                    "model": args.model,
                    "budget_s": budget,
                    "threads": args.threads,
                    **figures,
                }
            )
            print(json.dumps(records[-1]), flush=True)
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
                records.append(
                    {"scene": scene, "model": "nerfacto (nerfstudio 1.1.5, CPU)", "budget_s": budget, **record}
                )
                print(json.dumps(records[-1]), flush=True)
    from nerftwin.device import torch_device

    device = "cuda" if any("gpu" in r for r in records) else torch_device(args.device).type
    figure = figure_text(records, bars(args))
    row = row_id("train_speed", configuration(args, device), ROWS)
    recorded(args, row, "`train_speed.py`", goal_text(args, records), figure)


if __name__ == "__main__":
    main()
