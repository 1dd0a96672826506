"""Per-object precision and recall of `nerftwin isolate` on randomised layouts; prints JSON.

Clouds: ``nerftwin.synthetic.layouts.layout_cloud`` — 1–6 parts (boxes, cylinders, spheres,
L-brackets, thin rods) 2.5–6 cm apart, 0–3 backdrop-coloured stripes per part (0.5–3 cm wide,
horizontal, vertical or at 45°), floaters, surface noise σ 0–3 mm, densities ×0.25–×4 of 10 points
per cm², light varying by a factor of 2 across the screen, soft shadows under the parts — on each
backdrop asked for. Isolation runs with its defaults (auto HSV, ε = 0.02 m, MinPts 10, plane-aware
recovery with rejoin). Each found object is matched to the true part holding most of its points.

A layout passes when it finds exactly one object per part and every object's precision and recall
are ≥ 0.98. ``ambiguous`` also scores each layout without the points no colour-and-position rule
can place: the points of a part's backdrop-coloured surface that lie (as the cloud has them, noise
included) within 2 σ of the floor (σ = the cloud's noise, at least 1 mm), among the floor's own.

Usage: python benchmarks/isolate_quality.py [--layouts 30] [--backdrops green,white,grey,black] [--first-seed 0]
       [--all-surfaces] [--record]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from table import add_record_option, recorded, row_id, seeds_text

BAR = 0.98
ROWS = {"isolate_quality": {"backdrops": ("black", "green", "grey", "white"), "all_surfaces": False}}
"""Row id → the configuration it measured (the seeds and the number of layouts are part of its figure)."""


def figure_text(result: dict) -> str:
    """The table's figure: layouts with the right count, passing, passing without the ambiguous points; the worst
    precision and recall and where."""
    rows = result["layouts"]
    seeds = [r["seed"] for r in rows]
    n = len(rows)
    worst_p = min(rows, key=lambda r: r["worst_precision"])
    worst_r = min(rows, key=lambda r: r["worst_recall"])
    return (
        f"{seeds_text(seeds)}: right count **{sum(r['count_ok'] for r in rows)}/{n}**; every P, R ≥ "
        f"{result['bar']:g} in **{sum(r['passed'] for r in rows)}/{n}**; "
        f"**{sum(r['passed_unambiguous'] for r in rows)}/{n}** without the points no rule can place; "
        f"worst P {worst_p['worst_precision']:.3f} ({worst_p['backdrop']} {worst_p['seed']}), "
        f"worst R {worst_r['worst_recall']:.3f} ({worst_r['backdrop']} {worst_r['seed']})"
    )


def _ambiguous(layout) -> np.ndarray:
    """(N,) bool: backdrop-coloured part points within 2 σ of the floor (see the module docstring)."""
    from nerftwin.synthetic.clouds import KIND_OBJECT

    truth = layout.truth
    backdrop = np.asarray(truth.scene.objects[0].colour)
    albedo = np.zeros((len(truth.surface), 3))
    for k, obj in enumerate(truth.scene.objects):
        sel = truth.label == k + 1
        albedo[sel] = obj.albedo(truth.surface[sel])
    painted = np.all(np.isclose(albedo, backdrop), axis=1)
    return (truth.kind == KIND_OBJECT) & painted & (truth.cloud.xyz[:, 2] < 2.0 * max(layout.noise, 0.001))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--layouts", type=int, default=30, help="layouts per backdrop (seeds first-seed, first-seed + 1, ...)"
    )
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--backdrops", default="green,white,grey,black")
    parser.add_argument(
        "--all-surfaces",
        action="store_true",
        help="keep surface points no camera of the orbit sees (the floor under a sphere, undersides)",
    )
    add_record_option(parser)
    args = parser.parse_args()

    from nerftwin.isolate.pipeline import IsolateConfig, isolate_objects
    from nerftwin.synthetic.layouts import layout_cloud, score_isolation

    rows = []
    for backdrop in args.backdrops.split(","):
        for seed in range(args.first_seed, args.first_seed + args.layouts):
            layout = layout_cloud(seed, backdrop, seen_only=not args.all_surfaces)
            cloud = layout.truth.cloud
            start = time.perf_counter()
            result = isolate_objects(cloud.xyz, cloud.rgb, IsolateConfig())
            seconds = time.perf_counter() - start
            score = score_isolation(result.objects, layout.truth)
            keep = ~_ambiguous(layout)
            clear = score_isolation(result.objects, layout.truth, keep=keep)
            rows.append(
                {
                    "backdrop": backdrop,
                    "seed": seed,
                    "n_points": len(cloud),
                    "n_parts": layout.n_parts,
                    "n_stripes": layout.n_stripes,
                    "noise_mm": round(1000 * layout.noise, 2),
                    "density": round(layout.density_factor, 3),
                    "n_found": score["n_found"],
                    "count_ok": score["count_ok"],
                    "worst_precision": score["worst_precision"],
                    "worst_recall": score["worst_recall"],
                    "passed": score["count_ok"] and min(score["worst_precision"], score["worst_recall"]) >= BAR,
                    "ambiguous_points": int((~keep).sum()),
                    "passed_unambiguous": clear["count_ok"]
                    and min(clear["worst_precision"], clear["worst_recall"]) >= BAR,
                    "worst_precision_unambiguous": clear["worst_precision"],
                    "worst_recall_unambiguous": clear["worst_recall"],
                    "backdrop_kind": result.backdrop_kind,
                    "n_rejoins": len(result.rejoins),
                    "seconds": round(seconds, 2),
                    "objects": score["objects"],
                }
            )
            print(
                json.dumps({k: v for k, v in rows[-1].items() if k != "objects"}),
                flush=True,
                file=__import__("sys").stderr,
            )
    summary = {}
    for backdrop in args.backdrops.split(","):
        mine = [r for r in rows if r["backdrop"] == backdrop]
        worst = min(mine, key=lambda r: (r["count_ok"], min(r["worst_precision"], r["worst_recall"])))
        summary[backdrop] = {
            "layouts": len(mine),
            "count_ok": sum(r["count_ok"] for r in mine),
            "passed": sum(r["passed"] for r in mine),
            "passed_unambiguous": sum(r["passed_unambiguous"] for r in mine),
            "worst_precision": min(r["worst_precision"] for r in mine),
            "worst_recall": min(r["worst_recall"] for r in mine),
            "worst_precision_unambiguous": min(r["worst_precision_unambiguous"] for r in mine),
            "worst_recall_unambiguous": min(r["worst_recall_unambiguous"] for r in mine),
            "worst_layout": {
                k: worst[k]
                for k in (
                    "seed",
                    "n_parts",
                    "n_stripes",
                    "noise_mm",
                    "density",
                    "n_found",
                    "worst_precision",
                    "worst_recall",
                )
            },
        }
    result = {"benchmark": "isolate_quality", "bar": BAR, "summary": summary, "layouts": rows}
    print(json.dumps(result, indent=1))
    backdrops = args.backdrops.split(",")
    config = {"backdrops": tuple(sorted(backdrops)), "all_surfaces": args.all_surfaces}
    plural = "s" if len(backdrops) > 1 else ""
    goal = f"random layouts, {len(backdrops)} backdrop{plural} ({args.layouts} each): right count, every P, R ≥ {BAR:g}"
    goal += ", every surface point" if args.all_surfaces else ""
    recorded(args, row_id("isolate_quality", config, ROWS), "`isolate_quality.py`", goal, figure_text(result))


if __name__ == "__main__":
    main()
