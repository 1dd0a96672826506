"""Error of the EMD approximations against the exact EMD; prints JSON.

Two kinds of ground truth:

- random 10 k vs 10 k clouds, where POT's exact network simplex is still affordable (~40 s and
  ~4 GB each): volumetric Gaussians, furnished vs emptied room surfaces (unit-normalised, as 001),
  a part vs the same part turned 20° with noise, a cube's volume vs a sphere's surface;
- 1 M-point room clouds moved by a known transform, where the EMD is known in closed form: a
  translation t has EMD |t| exactly (Jensen: no plan moves the mean for less), and a dilation by s
  about the centroid c has EMD |s − 1| · mean|x − c| (the Kantorovich potential |x − c| attains it).

Usage: python benchmarks/emd_accuracy.py [--points 10000] [--big 1000000] [--methods grid,sinkhorn,sliced] [--record]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from nerftwin.evaluate.clouds import normalization
from nerftwin.evaluate.emd import EmdResult, earth_movers_distance, emd_exact
from nerftwin.synthetic import build_scene
from table import add_record_option, recorded, row_id, signed, span

ROWS = {"emd_accuracy": {"points": 10_000, "big": 1_000_000, "cases": ()}}
"""Row id → the configuration it measured (``cases``: the subset of the small cases; () all; the methods are part of
its figure)."""


def _percent(value: float) -> str:
    """A relative error in per cent, signed: ``+3.7``, ``−47``."""
    return signed(100 * value, 1 if abs(value) < 0.1 else 0)


def figure_text(result: dict) -> str:
    """The table's figure: each method's relative error over the small cases (range) and on each big transform, then
    the exact EMD's time."""
    methods = [a["method"] for a in (result["small"] or result["big"] or [{"approx": []}])[0]["approx"]]
    parts = []
    for method in methods:
        small = [a["rel_error"] for e in result["small"] for a in e["approx"] if a["method"] == method]
        texts = [f"{span(small, _percent)} % ({result['small'][0]['n'] / 1000:g} k)"] if small else []
        big = [
            f"{_percent(a['rel_error'])} % {e['case'].split('_')[2]}"
            for e in result["big"]
            for a in e["approx"]
            if a["method"] == method
        ]
        if big:
            texts.append(f"{' / '.join(big)} ({result['big'][0]['n'] / 1e6:g} M)")
        parts.append(f"{method} {', '.join(texts)}")
    if result["small"]:
        seconds = [e["exact_seconds"] for e in result["small"]]
        parts.append(f"exact {result['small'][0]['n'] / 1000:g} k: {span(seconds, '{:.0f}'.format, '–')} s")
    return "; ".join(parts)


def surface(name: str, n: int, rng: np.random.Generator, objects: list[int] | None = None) -> np.ndarray:
    """``n`` area-uniform points of a synthetic scene's surfaces."""
    scene = build_scene(name)
    area = sum(p.area for k, o in enumerate(scene.objects) if objects is None or k in objects for p in o.primitives)
    xyz = scene.sample_surfaces(1.5 * n / area, rng, objects=objects)["xyz"]
    while len(xyz) < n:
        xyz = np.concatenate([xyz, scene.sample_surfaces(1.5 * n / area, rng, objects=objects)["xyz"]])
    return xyz[rng.choice(len(xyz), n, replace=False)]


def rotation_z(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def small_cases(n: int, rng: np.random.Generator) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    unit = lambda x: normalization(x, "unit").apply(x)  # noqa: E731
    part = surface("object", n, rng)
    cube = rng.uniform(-1, 1, size=(n, 3))
    sphere = rng.normal(size=(n, 3))
    return {
        "gaussian_vs_shifted_anisotropic": (
            rng.normal(size=(n, 3)),
            rng.normal(size=(n, 3)) * [1.2, 1.0, 0.8] + [0.3, 0.0, 0.0],
        ),
        "room_vs_room_empty_unit": (unit(surface("room", n, rng)), unit(surface("room_empty", n, rng))),
        "part_vs_part_turned_20deg_noisy": (
            part,
            surface("object", n, rng) @ rotation_z(20).T + rng.normal(scale=0.002, size=(n, 3)),
        ),
        "cube_volume_vs_sphere_surface": (cube, sphere / np.linalg.norm(sphere, axis=1, keepdims=True)),
    }


def row(result: EmdResult, truth: float, seconds: float) -> dict:
    return {
        "method": result.method,
        "emd": result.emd,
        "rel_error": (result.emd - truth) / truth,
        "error_bound": result.error_bound,
        "seconds": round(seconds, 2),
        **{k: v for k, v in result.details.items() if k in ("cells_a", "cells_b")},
    }


def timed(fn, *args, **kwargs):
    start = time.perf_counter()
    value = fn(*args, **kwargs)
    return value, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, default=10_000)
    parser.add_argument("--big", type=int, default=1_000_000)
    parser.add_argument("--methods", default="grid,sinkhorn,sliced")
    parser.add_argument("--cases", default="", help="comma-separated subset of the small cases")
    add_record_option(parser)
    args = parser.parse_args()
    methods = args.methods.split(",")
    rng = np.random.default_rng(0)
    out: dict = {"benchmark": "emd_accuracy", "small": [], "big": []}

    cases = small_cases(args.points, rng)
    for name, (a, b) in cases.items():
        if args.cases and name not in args.cases.split(","):
            continue
        exact, seconds = timed(emd_exact, a, b, max_points=args.points)
        entry = {"case": name, "n": args.points, "exact": exact.emd, "exact_seconds": round(seconds, 1), "approx": []}
        for method in methods:
            result, seconds = timed(earth_movers_distance, a, b, method)
            entry["approx"].append(row(result, exact.emd, seconds))
        out["small"].append(entry)
        print(json.dumps(entry), flush=True)

    if args.big:
        xyz = surface("room", args.big, rng)
        xyz = normalization(xyz, "unit").apply(xyz)
        t = np.array([0.05, 0.02, 0.0])
        centre = xyz.mean(axis=0)
        s = 1.05
        transforms = {
            "translation_0.054": (xyz + t, float(np.linalg.norm(t))),
            "dilation_1.05": (
                centre + s * (xyz - centre),
                float((s - 1) * np.mean(np.linalg.norm(xyz - centre, axis=1))),
            ),
        }
        for name, (moved, truth) in transforms.items():
            entry = {"case": f"room_unit_{name}", "n": args.big, "truth": truth, "approx": []}
            for method in methods:
                result, seconds = timed(earth_movers_distance, xyz, moved, method)
                entry["approx"].append(row(result, truth, seconds))
            out["big"].append(entry)
            print(json.dumps(entry), flush=True)
    print(json.dumps(out, indent=2))
    cases = tuple(sorted(c for c in args.cases.split(",") if c))
    rid = row_id("emd_accuracy", {"points": args.points, "big": args.big, "cases": cases}, ROWS)
    goal = f"EMD approximations vs exact ({args.points / 1000:g} k pairs)"
    goal += f" and closed forms ({args.big / 1e6:g} M-point rooms)" if args.big else ""
    recorded(args, rid, "`emd_accuracy.py`", goal, figure_text(out))


if __name__ == "__main__":
    main()
