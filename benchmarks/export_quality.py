"""Export quality on the synthetic tabletop after the default fast training (issue 7's bars); prints JSON.

Synthetic tabletop → ``nerftwin train`` defaults (fast model, ``--background``) for a budget → the cloud export with
its default options (``export.fromrun.export_cloud``) and one mesh per object cropped by the
object's box (``export.fromrun.export_mesh``), scored against the exact surfaces in ``gt/``:

- cloud: F-score at τ (default 5 mm) against the true surfaces the training cameras see (points
  of ``gt/points.ply`` whose depth matches ``gt/depth.npz`` in at least one training view,
  ``evaluate.visibility.visible_mask``) and,
  for reference, against all true surfaces; the fraction of exported points within 2 cm of a true
  surface (few floaters);
- mesh: the object's box, widened by ``--pad`` sideways and on top and lifted ``--lift`` above its
  base (so the floor it stands on stays out), is meshed with the default settings; the faces of
  the caps that close the mesh at the box (they lie outside the box) are dropped; Chamfer
  distance (mean both ways, 001's definition) between the mesh's surface samples and the
  object's true surface inside the same box.

Usage:
    python benchmarks/export_quality.py --steps 1500            # a step budget (contention-proof)
    python benchmarks/export_quality.py --seconds 120           # a wall-clock budget
    python benchmarks/export_quality.py --keep DIR --reuse      # score the run an earlier call left in DIR

With ``--record`` the table's row of the configuration scored (the field's size, views, step and time budget and
model options, as its checkpoint has them; the export and scoring options) is replaced.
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

from table import add_record_option, gigabytes, recorded, row_id, tick

BARS = {"f": 0.85, "within": 0.99, "mesh_mm": 3.0}
"""Issue 7's bars: the cloud's F-score at τ against the surfaces seen, its share within the floater distance, and
each object's mesh Chamfer distance."""
EXPORT_DEFAULTS = {
    "std_ratio": 2.0,
    "std_in_metres": False,
    "spread_ratio": None,
    "min_accumulation": None,
    "supersample": 1,
    "num_points": None,
    "resolution": 256,
    "pad": 0.01,
    "lift": 0.01,
}
"""The export and cropping options at their defaults (what "default export" means in a goal)."""
_SCORED = {**EXPORT_DEFAULTS, "seen_only": True, "largest_component": True, "tau": 0.005, "floater_distance": 0.02}
_TRAINED = {"views": 69, "max_steps": 5000, "max_seconds": 0.0, "background": "auto", "box_margin": 0.0}
_SH0 = {"sh_degree": "0"}
ROWS = {
    "export_quality-1": {"size": 200, **_TRAINED, "model_options": _SH0, **_SCORED},
    "export_quality-2": {"size": 200, **_TRAINED, "model_options": {**_SH0, "resolution": "256"}, **_SCORED},
    "export_quality-3": {"size": 128, **_TRAINED, "model_options": _SH0, **_SCORED},
    "export_quality-4": {
        "size": 128,
        **_TRAINED,
        "model_options": _SH0,
        **_SCORED,
        "supersample": 2,
        "num_points": 4_000_000,
        "spread_ratio": 4.0,
    },
    "export_quality-5": {"size": 100, **_TRAINED, "model_options": _SH0, **_SCORED},
}
"""Row id → the configuration it scored."""


def mesh_samples(mesh: object, lo: np.ndarray, hi: np.ndarray, count: int) -> np.ndarray:
    """(count, 3) area-uniform samples of the faces lying inside [lo, hi] (drops the crop's caps)."""
    import trimesh

    vertices, faces = mesh.vertices, mesh.faces  # type: ignore[attr-defined]
    eps = 1e-9
    inside = ((vertices >= lo - eps) & (vertices <= hi + eps)).all(axis=1)
    faces = faces[inside[faces].all(axis=1)]
    if len(faces) == 0:
        return np.zeros((0, 3))
    points, _ = trimesh.sample.sample_surface(trimesh.Trimesh(vertices, faces, process=False), count, seed=0)
    return np.asarray(points)


def trained_options(ckpt: object) -> dict[str, str]:
    """The fast model's options the checkpoint's field was trained with that are not the model's defaults (its grid
    resolution only when the user set it: training otherwise picks one from the pixel footprint)."""
    import dataclasses

    from nerftwin.field.registry import model_config

    config, default = ckpt.model_config, model_config("fast")  # type: ignore[attr-defined]
    automatic = ckpt.frame.choice.get("resolution_reason") != "set by the user"  # type: ignore[attr-defined]
    return {
        f.name: str(getattr(config, f.name))
        for f in dataclasses.fields(config)
        if getattr(config, f.name) != getattr(default, f.name)
        and not (automatic and f.name in ("resolution", "resolution_start"))
    }


def config_of(args: argparse.Namespace, report: dict) -> dict:
    """The configuration scored: the field as its checkpoint has it, the export and scoring options."""
    export = {key: getattr(args, key) for key in EXPORT_DEFAULTS}
    return {
        "size": report["size"],
        "views": report["views"],
        "max_steps": report["max_steps"],
        "max_seconds": report["max_seconds"],
        "background": args.background,
        "box_margin": args.box_margin,
        "model_options": report["model_options"],
        **export,
        "seen_only": args.seen_only,
        "largest_component": args.largest_component,
        "tau": args.tau,
        "floater_distance": args.floater_distance,
    }


def goal_text(args: argparse.Namespace, report: dict) -> str:
    """The table's goal: the capture, the training, the export options that are not the defaults, issue 7's bars."""
    budget = f"{report['max_steps']} steps" + (f" or {report['max_seconds']:g} s" if report["max_seconds"] else "")
    options = ", ".join(f"{k}={v}" for k, v in report["model_options"].items())
    changed = [f"{k}={getattr(args, k)}" for k, v in EXPORT_DEFAULTS.items() if getattr(args, k) != v]
    return (
        f"tabletop {report['size']}² × {report['train_views']} views, GT poses, {budget}"
        + (f", field {options}" if options else "")
        + (f", export {', '.join(changed)}" if changed else ", default export")
        + f": F@{1000 * args.tau:g} mm ≥ {BARS['f']:g}, ≥ {100 * BARS['within']:g} % within "
        f"{100 * args.floater_distance:g} cm, mesh < {BARS['mesh_mm']:g} mm"
    )


def figure_text(report: dict) -> str:
    """The table's figure: the cloud's size, F-score and share within the floater distance (bold when the bar is
    met), each object's mesh Chamfer distance, training and export time, peak memory."""
    cloud = report["cloud"]
    score = cloud["fscore_seen"]
    f_ok, within_ok = score["f"] >= BARS["f"], cloud["within_2cm"] >= BARS["within"]
    f_text, within_text = f"F {score['f']:.3f}", f"{100 * cloud['within_2cm']:.2f} %"
    meshes, failed = [], []
    for name, entry in report["meshes"].items():
        short = name.split("_")[-1]
        if "chamfer_mm" not in entry:
            failed.append(short)
            continue
        text = f"{short} {entry['chamfer_mm']:.2f}"
        meshes.append(f"**{text}**" if entry["chamfer_mm"] < BARS["mesh_mm"] else text)
    missing = f" ({', '.join(failed)}: no mesh)" if failed else ""
    return (
        f"{cloud['points']:,} points, {f'**{f_text}**' if f_ok else f_text} (P {score['precision']:.3f}, "
        f"R {score['recall']:.3f}), {f'**{within_text}**' if within_ok else within_text}{tick(f_ok and within_ok)}; "
        f"meshes {', '.join(meshes)} mm{missing}; "
        f"{report['train_s']:.0f} s train, export {cloud['export_s']:.0f} s, "
        f"{gigabytes(report['peak_rss_mb'], 2)}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=100)
    parser.add_argument("--views", type=int, default=69, help="69 views: 60 train, every 8th held out")
    parser.add_argument("--steps", type=int, default=0, help="training steps (0: the fast model's default max_steps)")
    parser.add_argument(
        "--seconds", type=float, default=0.0, help="also stop training after this many seconds (0: none)"
    )
    parser.add_argument("--tau", type=float, default=0.005, help="F-score threshold in metres")
    parser.add_argument("--floater-distance", type=float, default=0.02)
    parser.add_argument("--resolution", type=int, default=256, help="mesh grid resolution (the export default)")
    parser.add_argument("--pad", type=float, default=0.01, help="object box widening (m), sideways and on top")
    parser.add_argument("--lift", type=float, default=0.01, help="object box bottom above the object's base (m)")
    parser.add_argument(
        "--box-margin",
        type=float,
        default=0.0,
        help=(
            "widen the data set's scene box by this many metres on every side "
            "(the tabletop's backdrop lies on its faces)"
        ),
    )
    parser.add_argument(
        "--std-ratio", type=float, default=2.0, help="cloud std filter ratio (export cloud --std-ratio)"
    )
    parser.add_argument(
        "--std-in-metres",
        action="store_true",
        help="cloud std filter in world units (export cloud --std-in-metres; default: in pixel footprints)",
    )
    parser.add_argument(
        "--std-per-footprint",
        dest="std_in_metres",
        action="store_false",
        help="cloud std filter in pixel footprints (the default since session 6)",
    )
    parser.add_argument(
        "--spread-ratio",
        type=float,
        default=None,
        help="cloud depth-spread filter (export cloud --spread-ratio; default: its default)",
    )
    parser.add_argument(
        "--min-accumulation", type=float, default=None, help="cloud opacity threshold (default: export cloud's)"
    )
    parser.add_argument(
        "--supersample",
        type=int,
        default=1,
        help="render the views this many times larger for the cloud (export cloud --supersample)",
    )
    parser.add_argument(
        "--num-points",
        type=int,
        default=None,
        help="cloud size limit (export cloud --num-points; default: its default)",
    )
    parser.add_argument(
        "--seen-only", action="store_true", help="mesh with --seen-only (drop faces no training camera sees)"
    )
    parser.add_argument("--largest-component", action="store_true", help="mesh with --largest-component")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--background", default="auto", help="training background (default: auto, as `nerftwin train`)")
    parser.add_argument(
        "--model-option",
        action="append",
        default=[],
        help="fast model setting KEY=VALUE (repeatable; default: the model's defaults)",
    )
    parser.add_argument("--keep", help="keep the data, run and exports in this folder")
    parser.add_argument(
        "--reuse",
        action="store_true",
        help=(
            "score the data and run already in --keep "
            "(made by this script; an interrupted training counts at its checkpoint)"
        ),
    )
    add_record_option(parser)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    from nerftwin.evaluate.clouds import chamfer, fscore_from_distances, nearest_distances
    from nerftwin.evaluate.visibility import visible_mask
    from nerftwin.export.fromrun import export_cloud, export_mesh
    from nerftwin.export.mesh import MeshConfig
    from nerftwin.export.pointcloud import CloudConfig
    from nerftwin.field.registry import train_defaults
    from nerftwin.io.ply import read_ply, write_ply
    from nerftwin.scene.dataset import load_dataset
    from nerftwin.synthetic import write_synthetic
    from nerftwin.train.checkpoint import load_checkpoint
    from nerftwin.train.trainer import TrainConfig, train

    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.keep or tmp)
        data, run = base / "data", base / "run"
        overrides = dict(item.split("=", 1) for item in args.model_option)
        if args.reuse:
            if not args.keep or not (run / "checkpoint.pt").is_file():
                raise SystemExit("--reuse needs --keep DIR holding data/ and run/ from an earlier call")
            dataset = load_dataset(data)
            ckpt = load_checkpoint(run)
            steps, train_s = ckpt.step, ckpt.elapsed_s
        else:
            write_synthetic("tabletop", data, size=args.size, views=args.views, texture=True)
            if args.box_margin > 0:
                for path in data.glob("transforms*.json"):
                    meta = json.loads(path.read_text())
                    if "scene_box" in meta:
                        meta["scene_box"] = {
                            "min": (np.array(meta["scene_box"]["min"]) - args.box_margin).tolist(),
                            "max": (np.array(meta["scene_box"]["max"]) + args.box_margin).tolist(),
                        }
                        path.write_text(json.dumps(meta, indent=2))
            dataset = load_dataset(data)
            defaults = train_defaults("fast")
            if args.steps:
                defaults["max_steps"] = args.steps
            config = TrainConfig(
                model="fast", background=args.background, max_seconds=args.seconds, checkpoint_every=10**9, **defaults
            )
            result = train(dataset, run, config, overrides, overwrite=True)
            ckpt = load_checkpoint(run)
            steps, train_s = result.step, result.elapsed_s

        start = time.perf_counter()
        cloud_options = {} if args.min_accumulation is None else {"min_accumulation": args.min_accumulation}
        if args.spread_ratio is not None:
            cloud_options["spread_ratio"] = args.spread_ratio
        if args.num_points is not None:
            cloud_options["num_points"] = args.num_points
        cloud_config = CloudConfig(std_ratio=args.std_ratio, std_per_footprint=not args.std_in_metres, **cloud_options)
        cloud, counts = export_cloud(ckpt, cloud_config, supersample=args.supersample)
        cloud_s = time.perf_counter() - start
        write_ply(base / "cloud.ply", cloud)

        truth = read_ply(data / "gt" / "points.ply")
        gt_xyz, gt_label = truth.xyz.astype(np.float64), truth.extra["label"]
        train_views = dataset.split("train")
        depth_maps = np.load(data / "gt" / "depth.npz")["depth"][train_views]
        seen = visible_mask(gt_xyz, dataset.cameras[train_views], depth_maps)
        xyz = cloud.xyz.astype(np.float64)
        d_cloud, _ = nearest_distances(xyz, gt_xyz)
        d_seen, _ = nearest_distances(gt_xyz[seen], xyz)
        d_all, _ = nearest_distances(gt_xyz, xyz)
        f_seen = fscore_from_distances(nearest_distances(xyz, gt_xyz[seen])[0], d_seen, args.tau)
        f_all = fscore_from_distances(d_cloud, d_all, args.tau)

        scene = json.loads((data / "gt" / "scene.json").read_text())
        meshes = {}
        for obj in scene["objects"]:
            if obj["category"] != "object":
                continue
            lo = np.array(obj["bbox_min"]) - [args.pad, args.pad, 0.0]
            lo[2] = obj["bbox_min"][2] + args.lift
            hi = np.array(obj["bbox_max"]) + args.pad
            entry: dict = {"box": [np.round(lo, 4).tolist(), np.round(hi, 4).tolist()]}
            try:
                mesh, level = export_mesh(
                    ckpt,
                    MeshConfig(
                        resolution=args.resolution, seen_only=args.seen_only, largest_component=args.largest_component
                    ),
                    box=(lo, hi),
                )
            except Exception as exc:  # noqa: BLE001 - report, do not stop the benchmark
                entry["error"] = str(exc)
                meshes[obj["name"]] = entry
                continue
            target = gt_xyz[(gt_label == obj["label"]) & ((gt_xyz >= lo) & (gt_xyz <= hi)).all(axis=1)]
            samples = mesh_samples(mesh, lo, hi, max(len(target), 20_000))
            if len(samples) == 0 or len(target) == 0:
                entry["error"] = "no mesh surface or no true surface inside the box"
            else:
                ch = chamfer(samples, target)
                entry.update(
                    {
                        "iso_level": round(level, 3),
                        "faces": int(len(mesh.faces)),
                        "chamfer_mm": round(1000 * ch.chamfer, 3),
                        "mesh_to_truth_mm": round(1000 * ch.a_to_b, 3),
                        "truth_to_mesh_mm": round(1000 * ch.b_to_a, 3),
                    }
                )
            meshes[obj["name"]] = entry

        report = {
            "scene": "tabletop",
            "size": int(dataset.cameras.width[0]),
            "views": len(dataset),
            "train_views": len(train_views),
            "train_steps": steps,
            "max_steps": ckpt.train_config.get("max_steps"),
            "max_seconds": ckpt.train_config.get("max_seconds") or 0.0,
            "train_s": round(train_s, 1),
            "reused": args.reuse,
            "background": ckpt.train_config.get("background"),
            "box_margin": args.box_margin,
            "model_options": trained_options(ckpt),
            "threads": args.threads,
            "cloud": {
                "std_ratio": args.std_ratio,
                "std_per_footprint": cloud_config.std_per_footprint,
                "min_accumulation": cloud_config.min_accumulation,
                "spread_ratio": cloud_config.spread_ratio,
                "supersample": args.supersample,
                "num_points": cloud_config.num_points,
                "points": len(xyz),
                **counts,
                "export_s": round(cloud_s, 1),
                "fscore_seen": {k: round(v, 4) for k, v in f_seen.as_dict().items()},
                "fscore_all": {k: round(v, 4) for k, v in f_all.as_dict().items()},
                "within_2cm": round(float(np.mean(d_cloud <= args.floater_distance)), 5),
                "median_error_mm": round(1000 * float(np.median(d_cloud)), 3),
                "truth_points": int(len(gt_xyz)),
                "truth_seen": int(seen.sum()),
            },
            "meshes": meshes,
            "mesh_options": {"seen_only": args.seen_only, "largest_component": args.largest_component},
            "load_avg": round(os.getloadavg()[0], 1),
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        }
        print(json.dumps(report))
    row = row_id("export_quality", config_of(args, report), ROWS)
    recorded(args, row, "`export_quality.py`", goal_text(args, report), figure_text(report))


if __name__ == "__main__":
    main()
