"""Remove by words on the synthetic room with the test encoder, through the real pipeline; prints JSON.

synth room (textured) → nerftwin train --language --encoder test → nerftwin export cloud →
nerftwin remove (--mode field and --mode project), each a CLI call. The removal is scored against
the scene's exact ground truth (``nerftwin.semantic.scoring``): furniture precision and recall,
share of wall/floor/door/window points kept, and 001's Chamfer / EMD to the emptied room (unit
normalisation, trimmed to equal size) for the filled and the cleaned cloud (Tables 2–3), against
two empty rooms: its exact surfaces (``gt/points_empty.ply``) and, as 001 did (its ground truth is
the LERF model of the physically emptied room), a reconstruction of the emptied room: ``synth
room_empty`` (the same cameras) → ``train`` with the same settings → ``export cloud``.

Usage: python benchmarks/removal_quality.py [--size 64] [--views 48] [--steps 500] [--language-steps 800]
       [--work DIR [--reuse]] [--references surfaces,reconstruction] [--margins 0,-0.005,-0.01] [--record]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from table import add_record_option, recorded, row_id, span, tick

_SETTINGS = {"views": 48, "batch_size": 2048, "language_steps": 800, "modes": ("field", "project"), "model_options": ()}
_MARGINS = (-0.02, -0.01, -0.005, 0.0)
_BOTH = ("reconstruction", "surfaces")
ROWS = {
    "removal_quality-1": {"size": 64, "steps": 500, **_SETTINGS, "margins": _MARGINS, "references": _BOTH},
    "removal_quality-2": {"size": 128, "steps": 500, **_SETTINGS, "margins": _MARGINS, "references": _BOTH},
    "removal_quality-3": {"size": 192, "steps": 500, **_SETTINGS, "margins": (0.0,), "references": ("surfaces",)},
    "removal_quality-4": {"size": 64, "steps": 5000, **_SETTINGS, "margins": (0.0,), "references": ("surfaces",)},
}
"""Row id → the configuration it measured (modes, margins, references and model options sorted)."""
BARS = "P ≥ 0.95, R ≥ 0.90, kept ≥ 0.97, EMD −30 %"
"""The bars each mode's ``bar`` entry checks, as the goal names them."""


def _margin(value: float) -> str:
    return f"{value:g}".replace("-", "−")


def _emd_text(scores: list[dict]) -> str:
    """``0.257 → 0.281…0.285 (oracle 0.284)``: the filled cloud's EMD, the cleaned ones', the oracle's."""
    cleaned = [s["emd_cleaned"] for s in scores]
    return f"{scores[0]['emd_filled']:.3f} → {span(cleaned, '{:.3f}'.format)} (oracle {scores[0]['emd_oracle']:.3f})"


def configuration(args: argparse.Namespace) -> dict:
    """The configuration run, as ``ROWS`` has them."""
    return {
        "size": args.size,
        "steps": args.steps,
        **{key: getattr(args, key) for key in ("views", "batch_size", "language_steps")},
        "modes": tuple(sorted(args.modes.split(","))),
        "model_options": tuple(sorted(args.model_option)),
        "margins": tuple(sorted(float(m) for m in args.margins.split(",") if m.strip())),
        "references": tuple(sorted(r.strip() for r in args.references.split(",") if r.strip())),
    }


def figure_text(result: dict) -> str:
    """The table's figure: precision and recall of each mode at each margin (bold where both bars are met), the
    architecture kept, the EMD against each empty room; any mode and margin meeting every bar?"""
    modes = result["modes"]
    groups: dict[float, list[str]] = {}
    for key, scores in modes.items():
        text = f"P {scores['precision']:.3f}, R {scores['recall']:.3f}"
        if scores["precision"] >= 0.95 and scores["recall"] >= 0.90:
            text = f"**{text}**"
        groups.setdefault(scores["margin"], []).append(f"{key.split('@')[0]} {text}")
    parts = [f"margin {_margin(margin)}: {'; '.join(texts)}" for margin, texts in groups.items()]
    kept = int(1000 * min(s["architecture_kept"] for s in modes.values())) / 1000
    parts.append(f"kept ≥ {kept:.3f}")
    if all("emd_cleaned" in s for s in modes.values()):
        parts.append(f"EMD {_emd_text(list(modes.values()))}")
    if all("reconstruction" in s for s in modes.values()):
        parts.append(f"against the reconstruction {_emd_text([s['reconstruction'] for s in modes.values()])}")
    return "; ".join(parts) + tick(any(all(s["bar"].values()) for s in modes.values()))


def cli(*args: object) -> float:
    """Run one nerftwin command; returns its wall time."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "nerftwin.cli", *map(str, args)], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"nerftwin {' '.join(map(str, args))} failed:\n{done.stderr}")
    return time.perf_counter() - start


def reconstruct(
    scene: str, data: Path, run: Path, ply: Path, args: argparse.Namespace, *extra: object
) -> tuple[float, float, float]:
    """synth SCENE → train (this benchmark's settings, plus ``extra`` options) → export cloud; the wall time of each."""
    options = [x for kv in args.model_option for x in ("--model-option", kv)]
    return (
        cli("synth", scene, "-o", data, "--size", args.size, "--views", args.views, "--texture"),
        cli(
            "train",
            data,
            "-o",
            run,
            "--overwrite",
            "--max-steps",
            args.steps,
            "--batch-size",
            args.batch_size,
            "--background",
            "black",
            *extra,
            *options,
        ),
        cli("export", "cloud", run, "-o", ply),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--views", type=int, default=48)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--batch-size", type=int, default=2048)
    parser.add_argument("--language-steps", type=int, default=800)
    parser.add_argument("--modes", default="field,project")
    parser.add_argument(
        "--margins",
        default="0",
        help="remove --margin values to score, comma-separated (each mode at each; 0 is 001's rule)",
    )
    parser.add_argument(
        "--work", default=None, help="folder to keep the data, run and clouds in (default: a temporary one)"
    )
    parser.add_argument("--model-option", action="append", default=[], help="passed to nerftwin train")
    parser.add_argument(
        "--reuse", action="store_true", help="keep the data, run and cloud already in --work (made by this script)"
    )
    parser.add_argument(
        "--references",
        default="surfaces,reconstruction",
        help=(
            "empty rooms to measure the EMD against: surfaces (exact), "
            "reconstruction (the emptied room captured and trained alike)"
        ),
    )
    add_record_option(parser)
    args = parser.parse_args()

    from nerftwin.io.ply import read_ply
    from nerftwin.semantic.scoring import distance_scores, removal_scores, truth_labels

    work = Path(args.work or tempfile.mkdtemp(prefix="nerftwin_removal_"))
    data, run = work / "room", work / "run"
    times: dict[str, float] = {}
    if not (args.reuse and (work / "cloud.ply").is_file() and (run / "language.pt").is_file()):
        times["synth"], times["train_and_language"], times["export"] = reconstruct(
            "room",
            data,
            run,
            work / "cloud.ply",
            args,
            "--language",
            "--encoder",
            "test",
            "--language-steps",
            args.language_steps,
        )
    cloud = read_ply(work / "cloud.ply")
    references = [r.strip() for r in args.references.split(",") if r.strip()]
    if set(references) - {"surfaces", "reconstruction"}:
        raise SystemExit(f"--references: surfaces and/or reconstruction, got {args.references!r}")
    empty_cloud = None
    if "reconstruction" in references:
        empty_data, empty_run, empty_ply = work / "room_empty", work / "run_empty", work / "cloud_empty.ply"
        if not (args.reuse and empty_ply.is_file()):
            times["synth_empty"], times["train_empty"], times["export_empty"] = reconstruct(
                "room_empty", empty_data, empty_run, empty_ply, args
            )
        empty_cloud = read_ply(empty_ply).xyz
    labels = truth_labels(cloud.xyz, data)  # the same cloud for every mode: label it once
    results = {}
    margins = [float(m) for m in args.margins.split(",") if m.strip()]
    for mode, margin in ((mode, margin) for mode in args.modes.split(",") for margin in margins):
        key = mode if margin == 0 else f"{mode}@margin={margin:g}"
        out = work / key / "cleaned.ply"
        times[f"remove_{key}"] = cli("remove", run, "-o", out, "--mode", mode, "--encoder", "test", "--margin", margin)
        kept = {tuple(p) for p in read_ply(out).xyz.tolist()}
        removed = np.array([tuple(p) not in kept for p in cloud.xyz.tolist()])
        scores = removal_scores(cloud.xyz, removed, data, emd="surfaces" in references, labels=labels)
        if empty_cloud is not None:
            scores["reconstruction"] = distance_scores(cloud.xyz, removed, labels[1], empty_cloud)
        scores["bar"] = {
            "precision>=0.95": scores["precision"] >= 0.95,
            "recall>=0.90": scores["recall"] >= 0.90,
            "architecture_kept>=0.97": scores["architecture_kept"] >= 0.97,
        }
        for name, part in (("surfaces", scores), ("reconstruction", scores.get("reconstruction"))):
            if part and "emd_drop" in part:
                scores["bar"][f"emd_drop>=0.30 ({name})"] = part["emd_drop"] >= 0.30
        scores["margin"] = margin
        results[key] = scores
    language = json.loads((run / "language.json").read_text())
    train = json.loads((run / "config.json").read_text())
    report = {
        "benchmark": "removal_quality",
        "size": args.size,
        "views": args.views,
        "steps": args.steps,
        "language_steps": args.language_steps,
        "n_points": len(cloud),
        "seconds": times,
        "language_loss": language["info"]["loss"],
        "trained_steps": train["step"],
        "threads": os.environ.get("OMP_NUM_THREADS"),
        "modes": results,
        "work": str(work),
    }
    print(json.dumps(report, indent=2))
    goal = f"synthetic room {args.size} px × {args.views} views, test encoder, {args.steps} steps: {BARS}"
    row = row_id("removal_quality", configuration(args), ROWS)
    recorded(args, row, "`removal_quality.py`", goal, figure_text(report))


if __name__ == "__main__":
    main()
