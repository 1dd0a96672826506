"""Does the field find its own scene? (issue 25); prints one JSON line per capture, then a summary.

Synthetic: random captures of the ``synthetic.formats`` family (tabletop or object, 0.2–3 m, 100–400 px,
orbit or forward-facing, written in Blender / LLFF / instant-ngp / nerfstudio format **without** a scene
box), each trained twice for the same budget with the default ``nerftwin train`` settings: once as a user
would (the box found from the data) and once with the true box given (``--scene-box``). For each: test
PSNR, the box chosen against the true extent, and the exported cloud's share of points within 2 cm and
1 % of the extent of a true surface and its F-score at 5 mm and at 1 % of the extent (against the true
surfaces the training views see).

Real (``--real``): lego_100, fern, fox (its listed frames whose images are present, every 8th held out),
trained once with the defaults; and ``temple`` (``--temple``): the box found from its calibrated cameras
against the published tight box (no training beyond the coarse pass).

Usage:
    python benchmarks/bounds_quality.py --scenes 10 --first-seed 500 --seconds 120
    python benchmarks/bounds_quality.py --real --seconds 300
    python benchmarks/bounds_quality.py --temple
    python benchmarks/bounds_quality.py --scenes 0 --tabletop 200 --seconds 300

With ``--record`` each part run (synthetic, real, tabletop, temple) replaces the table's row of its configuration.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from table import add_record_option, gigabytes, recorded, row_id, seeds_text, signed, tick


def _shared_data() -> Path:
    """``../shared/data`` beside the repository (also from a git worktree elsewhere), or $NERFTWIN_SHARED_DATA."""
    if "NERFTWIN_SHARED_DATA" in os.environ:
        return Path(os.environ["NERFTWIN_SHARED_DATA"])
    here = Path(__file__).resolve().parents[1]
    beside = here.parent / "shared" / "data"
    if beside.exists():
        return beside
    import subprocess

    common = subprocess.run(["git", "-C", str(here), "rev-parse", "--git-common-dir"], capture_output=True, text=True)
    return (here / common.stdout.strip()).resolve().parent.parent / "shared" / "data"


SHARED = _shared_data()
FORMATS = ("blender", "llff", "instant_ngp", "nerfstudio")
TEMPLE_TIGHT_BOX = np.array([[-0.073568, 0.021728, -0.012445], [0.028855, 0.181892, 0.062736]])
"""The published tight box of templeSparseRing (its README.txt)."""
GAP_BAR_DB = 0.5
"""Synthetic: the found box's test PSNR at most this far below the true box's."""
REAL_BARS = {"fern": 24.0, "lego_100": 32.0}
"""Real captures: the test PSNR (dB) each must reach."""
TABLETOP_BARS = {"within_2cm": 0.99, "f_5mm": 0.85, "sphere_chamfer_mm": 3.0}
TEMPLE_RATIO_BAR = 1.5
ROWS = {
    "bounds_quality-1": {"part": "synthetic", "seconds": 60.0},
    "bounds_quality-2": {"part": "real", "seconds": 300.0, "captures": ("fern", "lego_100")},
    "bounds_quality-3": {"part": "tabletop", "seconds": 300.0, "tabletop": 200},
    "bounds_quality-4": {"part": "temple"},
}
"""Row id → the configuration of the part it measured (the seeds and number of synthetic scenes are its figure's)."""


def train_and_eval(data: Path, run: Path, seconds: float, scene_box: np.ndarray | None = None) -> dict:
    """Train with ``nerftwin train``'s defaults for ``seconds``, evaluate the test split; the figures."""
    from nerftwin.evaluate.heldout import EvalConfig, evaluate_run
    from nerftwin.field.registry import train_defaults
    from nerftwin.scene.dataset import load_dataset
    from nerftwin.train.checkpoint import load_checkpoint
    from nerftwin.train.trainer import TrainConfig, train

    dataset = load_dataset(data, missing_images="drop")
    defaults = {**train_defaults("fast"), "max_steps": 10**7}
    box = None if scene_box is None else tuple(float(v) for v in np.asarray(scene_box).ravel())
    config = TrainConfig(
        model="fast", background="auto", max_seconds=seconds, checkpoint_every=10**9, scene_box=box, **defaults
    )
    result = train(dataset, run, config, overwrite=True)
    ckpt = load_checkpoint(run)
    start = time.perf_counter()
    report = evaluate_run(ckpt, dataset, run, EvalConfig(split="test"))
    eval_s = time.perf_counter() - start
    return {
        "steps": result.step,
        "train_s": round(result.elapsed_s, 1),
        "psnr": round(report["psnr"]["mean"], 3),
        "psnr_min": round(min(p["psnr"] for p in report["per_image"]), 3),
        "ssim": round(report["ssim"]["mean"], 4),
        "eval_s_per_view": round(eval_s / max(report["n_images"], 1), 2),
        "box": ckpt.frame.scene_box_world.tolist(),
        "bounds": {k: v for k, v in ckpt.frame.choice.items() if k != "region"},
        "ndc": ckpt.frame.is_ndc,
        "ckpt": ckpt,
        "dataset": dataset,
    }


def cloud_scores(ckpt: object, dataset: object, data: Path, extent: float) -> dict:
    """The exported cloud (default settings) against the true surfaces the training views see."""
    from nerftwin.evaluate.clouds import fscore_from_distances, nearest_distances
    from nerftwin.evaluate.visibility import visible_mask
    from nerftwin.export.fromrun import export_cloud
    from nerftwin.io.ply import read_ply

    cloud, _ = export_cloud(ckpt)  # type: ignore[arg-type]
    truth = read_ply(data / "gt" / "points.ply").xyz.astype(np.float64)
    train_views = dataset.split("train")  # type: ignore[attr-defined]
    depth = np.load(data / "gt" / "depth.npz")["depth"][train_views]
    seen = visible_mask(truth, dataset.cameras[train_views], depth)  # type: ignore[attr-defined]
    xyz = cloud.xyz.astype(np.float64)
    if len(xyz) == 0:
        return {"points": 0}
    to_truth, _ = nearest_distances(xyz, truth[seen])
    to_cloud, _ = nearest_distances(truth[seen], xyz)
    near, _ = nearest_distances(xyz, truth)
    relative = 0.01 * extent
    return {
        "points": int(len(xyz)),
        "within_2cm": round(float(np.mean(near <= 0.02)), 4),
        "within_1pct": round(float(np.mean(near <= relative)), 4),
        "f_5mm": round(fscore_from_distances(to_truth, to_cloud, 0.005).f, 4),
        "f_1pct": round(fscore_from_distances(to_truth, to_cloud, relative).f, 4),
    }


def box_against(box: list, extent: np.ndarray) -> dict:
    """How a chosen box compares with the true extent: does it hold it, and how much larger is it per axis."""
    box = np.asarray(box, dtype=np.float64)
    size = extent[1] - extent[0]
    holds = bool(np.all(box[0] <= extent[0] + 1e-3 * size.max()) and np.all(box[1] >= extent[1] - 1e-3 * size.max()))
    return {"holds_extent": holds, "size_ratio": np.round((box[1] - box[0]) / np.maximum(size, 1e-9), 3).tolist()}


def synthetic(args: argparse.Namespace, base: Path) -> list[dict]:
    from nerftwin.synthetic.formats import write_random_capture

    rows = []
    for k in range(args.scenes):
        seed = args.first_seed + k
        fmt = FORMATS[k % len(FORMATS)]
        data = base / f"scene_{seed}"
        capture = write_random_capture(data, seed, fmt)
        spec = capture.spec
        extent = float((capture.extent[1] - capture.extent[0]).max())
        row = {
            "seed": seed,
            "format": fmt,
            "scene": spec.scene,
            "layout": spec.layout,
            "size": spec.size,
            "views": spec.views,
            "extent_m": round(extent, 3),
            "true_box": capture.scene_box.tolist(),
        }
        for name, box in (("found", None), ("true_box", capture.scene_box)):
            got = train_and_eval(data, base / f"run_{seed}_{name}", args.seconds, box)
            ckpt, dataset = got.pop("ckpt"), got.pop("dataset")
            got["against_extent"] = box_against(got["box"], capture.extent)
            if not args.no_cloud:
                got["cloud"] = cloud_scores(ckpt, dataset, data, extent)
            row[name] = got
        row["psnr_gap"] = round(row["true_box"]["psnr"] - row["found"]["psnr"], 3)
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def real(args: argparse.Namespace, base: Path) -> list[dict]:
    rows = []
    for name in args.captures.split(","):
        data = SHARED / name
        if not data.exists():
            print(json.dumps({"capture": name, "error": f"{data} not found"}), flush=True)
            continue
        got = train_and_eval(data, base / f"run_{name}", args.seconds)
        got.pop("ckpt"), got.pop("dataset")
        row = {"capture": name, **got}
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def tabletop(args: argparse.Namespace, base: Path) -> dict:
    """The tabletop in plain Blender format (RGBA, no box) at ``--tabletop`` px: test PSNR, the cloud's
    accuracy and F@5 mm, and the Chamfer distance of the yellow sphere's mesh cropped by its box (+1 cm)."""
    from nerftwin.evaluate.clouds import chamfer
    from nerftwin.export.fromrun import export_mesh
    from nerftwin.export.mesh import MeshConfig
    from nerftwin.io.ply import read_ply
    from nerftwin.synthetic.formats import write_capture

    data = base / f"tabletop_{args.tabletop}"
    capture = write_capture("tabletop", data, fmt="blender", size=args.tabletop, views=69, texture=True)
    got = train_and_eval(data, base / f"run_tabletop_{args.tabletop}", args.seconds)
    ckpt, dataset = got.pop("ckpt"), got.pop("dataset")
    row = {
        "capture": f"tabletop {args.tabletop}² blender",
        **got,
        "against_extent": box_against(got["box"], capture.extent),
        "cloud": cloud_scores(ckpt, dataset, data, float((capture.extent[1] - capture.extent[0]).max())),
    }
    scene = json.loads((data / "gt" / "scene.json").read_text())
    sphere = next(obj for obj in scene["objects"] if obj["name"] == "yellow_sphere")
    lo, hi = np.array(sphere["bbox_min"]) - 0.01, np.array(sphere["bbox_max"]) + 0.01
    lo[2] = sphere["bbox_min"][2] + 0.01  # the floor it stands on stays out
    mesh, _ = export_mesh(ckpt, MeshConfig(), box=(lo, hi))
    truth = read_ply(data / "gt" / "points.ply")
    target = truth.xyz[(truth.extra["label"] == sphere["label"]) & ((truth.xyz >= lo) & (truth.xyz <= hi)).all(axis=1)]
    inside = ((mesh.vertices >= lo - 1e-9) & (mesh.vertices <= hi + 1e-9)).all(axis=1)
    faces = mesh.faces[inside[mesh.faces].all(axis=1)]  # the crop's caps lie on the box: left out
    import trimesh

    surface = trimesh.Trimesh(mesh.vertices, faces, process=False)
    samples, _ = trimesh.sample.sample_surface(surface, max(len(target), 20_000), seed=0)
    row["sphere_chamfer_mm"] = round(1000 * chamfer(np.asarray(samples), target.astype(np.float64)).chamfer, 3)
    print(json.dumps(row), flush=True)
    return row


def temple(base: Path) -> dict:
    """The box found for templeSparseRing against its published tight box."""
    import shutil
    import subprocess
    import sys

    import torch

    from nerftwin.scene.dataset import load_dataset
    from nerftwin.train.bounds import CoarseSearch, find_bounds

    data = base / "temple"
    shutil.copytree(SHARED / "temple", data)
    subprocess.run(
        [sys.executable, "-m", "nerftwin", "poses", str(data), "--from-middlebury", str(data / "templeSR_par.txt")],
        check=True,
        capture_output=True,
    )
    dataset = load_dataset(data)

    choice = find_bounds(dataset, coarse=CoarseSearch(dataset, "loss", "white", torch.device("cpu")))
    row = {
        "capture": "temple",
        "method": choice.method,
        "layout": choice.layout,
        "seconds": round(choice.seconds, 1),
        "box": None if choice.box is None else choice.box.tolist(),
    }
    if choice.box is not None:
        row.update(box_against(choice.box.tolist(), TEMPLE_TIGHT_BOX))
        row["bar"] = bool(row["holds_extent"] and max(row["size_ratio"]) <= TEMPLE_RATIO_BAR)
    print(json.dumps(row), flush=True)
    return row


def synthetic_figure(rows: list[dict]) -> str:
    """The synthetic part's figure: each seed's PSNR gap (true box − found), how many within the bar and held."""
    gaps = [r["psnr_gap"] for r in rows]
    within = sum(g <= GAP_BAR_DB for g in gaps)
    holds = sum(r["found"]["against_extent"]["holds_extent"] for r in rows)
    return (
        f"{seeds_text([r['seed'] for r in rows])}: {', '.join(signed(g, 2) for g in gaps)} dB "
        f"({within}/{len(rows)} within); "
        f"the found box held the true extent in {holds}/{len(rows)}{tick(within == len(rows))}"
    )


def real_figure(rows: list[dict], asked: list[str], peak_mb: float) -> str:
    """The real part's figure: each capture's test PSNR against its bar, the peak memory."""
    found = {r["capture"]: r for r in rows}
    parts = []
    for name in asked:
        if name not in found:
            parts.append(f"{name} not found")
            continue
        row = found[name]
        bar = REAL_BARS.get(name)
        parts.append(
            f"{name}{' (NDC)' if row['ndc'] else ''} **{row['psnr']:.2f} dB**"
            + ("" if bar is None else tick(row["psnr"] >= bar))
        )
    return f"{', '.join(parts)}; peak {gigabytes(peak_mb)}"


def tabletop_figure(row: dict) -> str:
    """The tabletop part's figure: test PSNR, the cloud's accuracy and F-score, the sphere mesh's Chamfer."""
    cloud, bars = row["cloud"], TABLETOP_BARS
    if not cloud.get("points"):
        return f"{row['psnr']:.2f} dB; the cloud has no points{tick(False)}"
    passed = (
        cloud["within_2cm"] >= bars["within_2cm"]
        and cloud["f_5mm"] >= bars["f_5mm"]
        and row["sphere_chamfer_mm"] < bars["sphere_chamfer_mm"]
    )
    return (
        f"{row['psnr']:.2f} dB; cloud {100 * cloud['within_2cm']:.1f} % within 2 cm "
        f"(bar {100 * bars['within_2cm']:g} %), F@5 mm {cloud['f_5mm']:.3f} (bar {bars['f_5mm']:g}); "
        f"sphere mesh {row['sphere_chamfer_mm']:.2f} mm (bar {bars['sphere_chamfer_mm']:g}){tick(passed)}"
    )


def temple_figure(row: dict) -> str:
    """The temple part's figure: does the box found hold the tight box, and how much larger it is."""
    if row["box"] is None:
        return f"no box found ({row['method']}){tick(False)}"
    ratio = " × ".join(f"{v:.1f}" for v in row["size_ratio"])
    return f"{'holds' if row['holds_extent'] else 'does not hold'} it; {ratio} its size{tick(row['bar'])}"


def part_row(args: argparse.Namespace, part: str) -> str:
    """The row id of ``part`` (synthetic, real, tabletop or temple) as ``args`` ran it."""
    captures = tuple(sorted(c.strip() for c in args.captures.split(",")))
    config = {
        "synthetic": {"part": "synthetic", "seconds": args.seconds},
        "real": {"part": "real", "seconds": args.seconds, "captures": captures},
        "tabletop": {"part": "tabletop", "seconds": args.seconds, "tabletop": args.tabletop},
        "temple": {"part": "temple"},
    }[part]
    return row_id(f"bounds_quality-{part}", config, {rid: c for rid, c in ROWS.items() if c["part"] == part})


def record_parts(args: argparse.Namespace, parts: dict[str, tuple[str, str]]) -> None:
    """With ``--record``: each part run (name → goal, figure) replaces the row of its configuration."""
    for part, (goal, figure) in parts.items():
        recorded(args, part_row(args, part), "`bounds_quality.py`", goal, figure)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=10, help="random synthetic captures (0: none)")
    parser.add_argument("--first-seed", type=int, default=500, help="seed of the first capture (they follow on)")
    parser.add_argument("--seconds", type=float, default=120.0, help="training budget of every run")
    parser.add_argument("--real", action="store_true", help="also the real captures of --captures from ../shared/data")
    parser.add_argument("--captures", default="lego_100,fern,fox", help="--real: which captures (comma-separated)")
    parser.add_argument("--temple", action="store_true", help="also the box found for temple against its tight box")
    parser.add_argument(
        "--tabletop", type=int, default=0, help="also the tabletop in plain Blender format at this size (px)"
    )
    parser.add_argument("--no-cloud", action="store_true", help="skip the cloud export and its scores")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--keep", help="keep data and runs in this folder")
    add_record_option(parser)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.keep or tmp)
        base.mkdir(parents=True, exist_ok=True)
        rows = synthetic(args, base) if args.scenes else []
        real_rows = real(args, base) if args.real else []
        temple_row = temple(base) if args.temple else None
        tabletop_row = tabletop(args, base) if args.tabletop else None
    seeds = [args.first_seed, args.first_seed + args.scenes - 1] if rows else None
    summary: dict = {"summary": True, "seconds": args.seconds, "seeds": seeds}
    if rows:
        gaps = [r["psnr_gap"] for r in rows]
        summary.update(
            {
                "n_scenes": len(rows),
                "within_0.5dB": sum(g <= 0.5 for g in gaps),
                "worst_gap_db": max(gaps),
                "found_holds_extent": sum(r["found"]["against_extent"]["holds_extent"] for r in rows),
            }
        )
    if real_rows:
        summary["real"] = {r["capture"]: r["psnr"] for r in real_rows}
    if tabletop_row is not None:
        summary["tabletop"] = {
            "psnr": tabletop_row["psnr"],
            **tabletop_row["cloud"],
            "sphere_chamfer_mm": tabletop_row["sphere_chamfer_mm"],
        }
    if temple_row is not None:
        summary["temple_bar"] = temple_row.get("bar")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    summary.update({"load_avg": round(os.getloadavg()[0], 1), "peak_rss_mb": round(peak, 1)})
    print(json.dumps(summary))
    parts = {}
    if rows:
        goal = f"box found vs true box, random family, {args.seconds:g} s each: within {GAP_BAR_DB:g} dB"
        parts["synthetic"] = (goal, synthetic_figure(rows))
    if args.real:
        asked = [c.strip() for c in args.captures.split(",")]
        bars = ", ".join(f"{c} ≥ {REAL_BARS[c]:g} dB" if c in REAL_BARS else c for c in asked)
        parts["real"] = (f"real captures, {args.seconds:g} s: {bars}", real_figure(real_rows, asked, peak))
    if tabletop_row is not None:
        goal = f"tabletop {args.tabletop}² in Blender format, box found, {args.seconds:g} s"
        parts["tabletop"] = (goal, tabletop_figure(tabletop_row))
    if temple_row is not None:
        goal = f"temple's box: holds the tight box, ≤ {TEMPLE_RATIO_BAR:g}× its size"
        parts["temple"] = (goal, temple_figure(temple_row))
    record_parts(args, parts)


if __name__ == "__main__":
    main()
