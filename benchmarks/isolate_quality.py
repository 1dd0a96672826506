"""Per-object precision and recall of `isolate` on synthetic tabletop clouds, per recovery method; prints JSON.

Clouds: ``nerftwin.synthetic.clouds.tabletop_cloud`` (shading, contact shadows, colour bleeding,
noise, floaters, a blue cylinder with a backdrop-green stripe), HSV ranges found automatically.
Each found object is matched to the ground-truth object holding most of its points.

Usage: python benchmarks/isolate_quality.py [--points 100000] [--seeds 0,1,2] [--methods plane,radius,none]
"""

from __future__ import annotations

import argparse
import json
import statistics

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, default=100_000)
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--methods", default="plane,radius,none")
    parser.add_argument("--backdrop", default=None, help="backdrop albedo r,g,b in [0, 1] (default: the green screen)")
    args = parser.parse_args()

    from nerftwin.isolate.pipeline import IsolateConfig, isolate_objects
    from nerftwin.synthetic.clouds import tabletop_cloud

    backdrop = None if args.backdrop is None else tuple(float(c) for c in args.backdrop.split(","))
    rows: dict[str, list[dict]] = {m: [] for m in args.methods.split(",")}
    for seed in (int(s) for s in args.seeds.split(",")):
        truth = tabletop_cloud(n_points=args.points, seed=seed, backdrop_colour=backdrop)
        expected = {truth.name(k) for k in truth.object_labels}
        for method in rows:
            result = isolate_objects(truth.cloud.xyz, truth.cloud.rgb, IsolateConfig(recover=method))
            found = {}
            for k in range(result.n_objects):
                sel = result.objects == k
                labels, counts = np.unique(truth.label[sel], return_counts=True)
                major = int(labels[np.argmax(counts)])
                tp = int((sel & (truth.label == major)).sum())
                found.setdefault(truth.name(major), []).append((tp / int(sel.sum()), tp / int((truth.label == major).sum())))
            merged_or_split = any(len(v) > 1 for v in found.values())
            rows[method].append({
                "seed": seed,
                "all_found_no_extras": set(found) == expected and not merged_or_split,
                "objects": {name: {"precision": round(v[0][0], 4), "recall": round(v[0][1], 4)} for name, v in sorted(found.items())},
            })
    report = {}
    for method, runs in rows.items():
        precisions = [o["precision"] for r in runs for o in r["objects"].values()]
        recalls = [o["recall"] for r in runs for o in r["objects"].values()]
        report[method] = {
            "runs_all_found_no_extras": sum(r["all_found_no_extras"] for r in runs),
            "runs": len(runs),
            "precision_min": min(precisions), "precision_median": statistics.median(precisions),
            "recall_min": min(recalls), "recall_median": statistics.median(recalls),
            "per_run": runs,
        }
    print(json.dumps({"benchmark": "isolate_quality", "n_points": args.points, "backdrop": backdrop, "methods": report}, indent=2))


if __name__ == "__main__":
    main()
