"""Pose quality that a fold cannot hide from (issue 24): SfM + verification + repair against known cameras; prints JSON.

Synthetic captures (``--synthetic N``, seeds ``--first-seed`` …): each seed draws a scene of
``nerftwin.synthetic`` (tabletop on a green, white, grey or black backdrop; object; room; empty
room), a video (an orbit or walk-through in filming order, with ``frames.json``) or a photo set
(views at random places on the same path's range, shuffled names, no filming order), an image
size, a number of views, a camera distance and an elevation (pitch) range, low elevations and
flat backdrops included: the layouts that invite folds, and a horizontal field of view (40–90°;
``--path-fov``: the scene path's own, as rows 2 and 3 were measured). The views are rendered (textured, no
supersampling) with their exact cameras. Real captures (``--real``, from ``--shared-data``) are
posed from their images and compared with the cameras they ship: fern (LLFF
``poses_bounds.npy``), fox (instant-ngp ``transforms.json``), temple (``templeSR_par.txt``, read
by the Middlebury importer); sceaux ships no cameras (registration and verdict only).

Each capture is posed with ``pose_with_sfm`` (``--accept-suspect``, so a model that does not
verify is still measured); the cameras it wrote are matched to the true ones by file name and
aligned with a similarity (``pose_errors``: Umeyama on the centres). One JSON line per capture:
registered fraction, median / max rotation error (degrees), median centre error (share of the
true cameras' radius), the verdict, the repair attempt kept, the attempts made, and seconds.
``silent_fold`` marks a verdict ``ok`` / ``repaired`` whose errors are over the bar (median
rotation < 0.5°, centre < 1 % of the radius); a last line summarises (issue 24's quality bar: no
silent fold, ≥ 95 % of the synthetic captures ``ok`` or ``repaired`` within the bar).

Usage: python benchmarks/poses_quality.py [--synthetic 24] [--first-seed 0] [--real fern,fox,sceaux,temple|none]
       [--size PX] [--views N] [--mapper auto] [--max-features 4096] [--output FILE.json] [--record]

With ``--record`` the table's row of the configuration run is replaced: real captures only (``--synthetic 0``),
synthetic captures of drawn sizes (``--real none``), or of one ``--size`` and ``--views``; which and how many
captures are part of the figure, not of the configuration.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from table import add_record_option, recorded, row_id, span, tick

ROTATION_BAR_DEG = 0.5
CENTRE_BAR = 0.01
FOV_RANGE_DEG = (40.0, 90.0)
"""Horizontal fields of view drawn for the synthetic captures: a short telephoto to a wide phone lens."""
REAL_BAR_DEG = 1.0
"""The real captures' bar: median rotation error against the cameras they ship."""
SHARE_BAR = 0.95
"""Share of the synthetic captures that must be ok or repaired within the bars (issue 24)."""
REAL = ("fern", "fox", "sceaux", "temple")
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
_SFM = {"mapper": "auto", "max_features": 4096}
ROWS = {
    "poses_quality-1": {"captures": "real", "size": None, "views": None, **_SFM},
    "poses_quality-2": {"captures": "synthetic", "size": None, "views": None, **_SFM},
    "poses_quality-3": {"captures": "synthetic", "size": 128, "views": 32, **_SFM},
    "poses_quality-4": {"captures": "synthetic", "size": None, "views": None, "fov": "drawn", **_SFM},
}
"""Row id → the configuration it measured (``captures``: real, synthetic or synthetic+real)."""


@dataclass
class Capture:
    """One capture to pose: its images (absolute paths, in filming order for a video) and true cameras."""

    name: str
    images: list[Path]
    c2w: np.ndarray | None
    """(N, 4, 4) true camera-to-world poses (OpenGL axes) of ``images``, or None (no reference)."""
    video: bool
    preset: str
    sfm: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------- synthetic
def _path_poses(
    kind: str, centre: np.ndarray, radius: float, elevation: np.ndarray, azimuth: np.ndarray, wobble: np.ndarray
) -> np.ndarray:
    """(N, 4, 4) poses as ``nerftwin.synthetic.camera_path`` makes them, at the given (N,) angles (radians)."""
    from nerftwin.cameras import look_at

    poses = []
    for e, a, w in zip(elevation, azimuth, wobble):
        if kind == "orbit":
            eye = centre + radius * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
            poses.append(look_at(eye, centre))
        else:  # walk-through: on a circle, looking outwards
            eye = centre + radius * np.array([np.cos(a), np.sin(a), 0.0])
            heading = a + w
            forward = np.array([np.cos(e) * np.cos(heading), np.cos(e) * np.sin(heading), np.sin(e)])
            poses.append(look_at(eye, eye + forward))
    return np.stack(poses)


def synthetic_capture(
    seed: int, root: Path, size: int | None = None, views: int | None = None, path_fov: bool = False
) -> Capture:
    """Draw and render one synthetic capture into ``root`` (see the module docstring); ``path_fov``: the scene
    path's own field of view instead of one drawn from ``FOV_RANGE_DEG`` (drawn last: the rest is the same)."""
    from nerftwin.cameras import Cameras, focal_from_fov
    from nerftwin.io.images import write_image
    from nerftwin.synthetic import build_scene
    from nerftwin.synthetic.scenes import BACKDROPS, CAMERA_PATHS

    rng = np.random.default_rng(seed)
    name = str(rng.choice(["tabletop", "tabletop", "tabletop", "object", "room", "room_empty"]))
    backdrop = str(rng.choice(list(BACKDROPS))) if name == "tabletop" else "green"
    video = bool(rng.random() < 0.6)
    size = int(size or rng.choice([160, 192, 256, 320]))
    n = int(views or (rng.integers(40, 81) if video else rng.integers(24, 41)))
    path = CAMERA_PATHS[name]
    lo, hi = path.elevation_deg
    if path.kind == "orbit":
        bottom = lo if lo < 3.0 else max(lo - 17.0, 3.0)  # 3° above the floor; objects: from below
        low = float(rng.uniform(bottom, lo + 10.0))
        elevation_deg = (low, float(min(low + rng.uniform(5.0, hi - lo + 10.0), 80.0)))
    else:
        elevation_deg = (float(rng.uniform(lo - 5.0, lo + 10.0)), float(rng.uniform(hi - 5.0, hi + 5.0)))
    radius = path.radius * float(rng.uniform(0.8, 1.3))
    start, turn = float(rng.uniform(0.0, 2.0 * np.pi)), float(rng.choice([-1.0, 1.0]))
    e_lo, e_hi = np.deg2rad(elevation_deg)
    if video:
        phase = np.arange(n) / n
        elevation = e_lo + (e_hi - e_lo) * 0.5 * (1.0 - np.cos(4.0 * np.pi * phase))
        azimuth = start + turn * 2.0 * np.pi * phase
        wobble = 0.35 * np.sin(6.0 * np.pi * phase)
    else:
        elevation = rng.uniform(e_lo, e_hi, n)
        azimuth = rng.uniform(0.0, 2.0 * np.pi, n)
        wobble = rng.uniform(-0.35, 0.35, n)
    c2w = _path_poses(path.kind, np.asarray(path.center), radius, elevation, azimuth, wobble)
    order = np.arange(n) if video else rng.permutation(n)  # a photo set's names say nothing of where it was taken
    fov_deg = path.fov_deg if path_fov else float(rng.uniform(*FOV_RANGE_DEG))
    focal = focal_from_fov(np.deg2rad(fov_deg), size)
    cameras = Cameras(c2w, focal, focal, size / 2.0, size / 2.0, size, size)
    scene = build_scene(name, texture=True, backdrop=backdrop)
    images = []
    for k in range(n):
        image = root / "images" / f"{'frame' if video else 'photo'}_{order[k]:05d}.png"
        write_image(image, scene.render(cameras, k, supersample=1)["rgb"])
        images.append(image)
    if not video:
        sort = np.argsort(order)
        images, c2w = [images[k] for k in sort], c2w[sort]
    info = {
        "scene": name,
        "backdrop": backdrop,
        "seed": seed,
        "video": video,
        "size": size,
        "views": n,
        "elevation_deg": [round(v, 1) for v in elevation_deg],
        "radius": round(radius, 3),
        "fov_deg": round(fov_deg, 1),
        "focal_px": round(float(focal), 2),
    }
    preset = "room" if name.startswith("room") else ("object" if name == "object" else "tabletop")
    return Capture(f"synthetic_{seed:03d}", images, c2w, video, preset, info=info)


# ------------------------------------------------------------------------------------------- real
def real_capture(name: str, shared: Path) -> Capture | None:
    """A capture of ``../shared/data`` with the cameras it ships, or None when it is absent."""
    from nerftwin.capture.pose_math import convert_convention, read_middlebury_par
    from nerftwin.scene.dataset import load_dataset

    folder = shared / name
    if not folder.is_dir():
        return None
    if name in ("fern", "fox"):
        dataset = load_dataset(folder, missing_images="drop")  # fox's transforms.json lists 67 frames, ships 50
        images = [Path(p) for p in dataset.image_paths]
        sfm = {"max_image_size": 1000, "max_features": 4096}
        return Capture(name, images, dataset.cameras.c2w, False, "room" if name == "fern" else "object", sfm)
    if name == "temple":
        table = read_middlebury_par(folder / "templeSR_par.txt")
        images = [folder / f for f in table.files]
        return Capture(
            name, images, convert_convention(table.c2w, "opencv", "opengl"), False, "object", {"max_features": 4096}
        )
    if name == "sceaux":
        images = sorted(folder.glob("*.JPG"))
        return Capture(name, images, None, False, "room", {"max_image_size": 800, "max_features": 4096})
    raise ValueError(f"unknown real capture {name!r}; choose from {', '.join(REAL)}")


# ------------------------------------------------------------------------------------------ posing
def orientation_aligned_errors(estimated_c2w: np.ndarray, reference_c2w: np.ndarray) -> np.ndarray:
    """(N,) rotation errors in degrees after the rotation that best takes the estimated orientations onto the
    reference ones (the chordal mean of R_ref · R_estᵀ), not the centres' similarity: a diagnostic only (the bar
    uses ``pose_errors``). Centres on a flat ring fix the similarity's tilt poorly and its error shows as the same
    rotation error in every camera; this figure is then small, while a wrong or folded model keeps its errors."""
    from nerftwin.capture.pose_math import rotation_angle_deg

    est, ref = np.asarray(estimated_c2w)[:, :3, :3], np.asarray(reference_c2w)[:, :3, :3]
    u, _, vt = np.linalg.svd((ref @ np.transpose(est, (0, 2, 1))).sum(axis=0))
    turn = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    return rotation_angle_deg(turn @ est, ref)


def _split_half(verification: Any) -> list[float] | None:
    """The chosen model's split-half figures (rotation degrees, centre share), or None without them."""
    checks = {c.name: c for c in verification.checks} if verification is not None else {}
    check = checks.get("precision")
    if check is None or check.skipped:
        return None
    return [check.details["rotation_deg"], check.details["centre_rel"]]


def measure(capture: Capture, work: Path, args: argparse.Namespace) -> dict[str, Any]:
    """Pose one capture in ``work`` and measure it against its true cameras."""
    from nerftwin.capture.pose_folder import pose_with_sfm
    from nerftwin.capture.pose_math import pose_errors
    from nerftwin.capture.sfm import SfmConfig
    from nerftwin.capture.verify import BOUNDED_PRESETS, VerifyConfig
    from nerftwin.errors import NerftwinError
    from nerftwin.io.atomic import write_json_atomic
    from nerftwin.io.transforms import read_transforms

    (work / "images").mkdir(parents=True)
    for image in capture.images:
        (work / "images" / image.name).symlink_to(image.resolve())
    if capture.video:
        frames = [
            {
                "file": f"images/{p.name}",
                "source": "video.mp4",
                "video_frame": k,
                "time_s": k / 24.0,
                "sharpness": None,
                "misalignment": None,
                "exposure": None,
                "kept": True,
            }
            for k, p in enumerate(capture.images)
        ]
        write_json_atomic(work / "frames.json", {"source": "video.mp4", "kind": "video", "frames": frames})
    options = {"max_features": args.max_features, "mapper": args.mapper, **capture.sfm}
    record: dict[str, Any] = {
        "capture": capture.name,
        **capture.info,
        "preset": capture.preset,
        "n_images": len(capture.images),
    }
    start = time.perf_counter()
    try:
        verify = VerifyConfig(bounded=capture.preset in BOUNDED_PRESETS)
        report = pose_with_sfm(work, SfmConfig(**options), verify=verify, accept_suspect=True)
    except NerftwinError as error:
        return {
            **record,
            "verdict": "error",
            "error": str(error),
            "registered_fraction": 0.0,
            "seconds": round(time.perf_counter() - start, 2),
        }
    seconds = time.perf_counter() - start
    poses = report.details
    repair = poses.get("repair", {})
    record.update(
        {
            "registered_fraction": round(report.registered_fraction, 4),
            "verdict": poses["verdict"],
            "failed_checks": [c.name for c in report.verification.failed_checks] if report.verification else [],
            "split_half": _split_half(report.verification),
            "repair_attempt": repair.get("attempt"),
            "attempts": [[a["name"], a["verdict"]] for a in repair.get("attempts", [])],
            "mapper": poses.get("mapper"),
            "seconds": round(seconds, 2),
            "timings_s": poses.get("timings_s"),
        }
    )
    if capture.c2w is not None:
        estimated = read_transforms(work / "transforms.json")
        index = {p.name: k for k, p in enumerate(capture.images)}
        reference = capture.c2w[[index[p.name] for p in estimated.image_paths]]
        errors = pose_errors(estimated.cameras.c2w, reference).summary()
        turned = orientation_aligned_errors(estimated.cameras.c2w, reference)
        within = errors["median_rotation_deg"] < ROTATION_BAR_DEG and errors["median_centre_error_rel"] < CENTRE_BAR
        record.update(
            {
                "median_rotation_deg": round(errors["median_rotation_deg"], 4),
                "max_rotation_deg": round(errors["max_rotation_deg"], 4),
                "median_centre_error_rel": round(errors["median_centre_error_rel"], 5),
                "median_rotation_deg_orientations_aligned": round(float(np.median(turned)), 4),
                "within_bar": bool(within),
                "silent_fold": bool(poses["verdict"] in ("ok", "repaired") and not within),
            }
        )
    return record


def summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The quality bar over the records: silent folds, and the synthetic share ok / repaired within the bar."""
    synthetic = [r for r in records if r["capture"].startswith("synthetic_")]
    good = [r for r in synthetic if r["verdict"] in ("ok", "repaired") and r.get("within_bar")]
    verdicts: dict[str, int] = {}
    for r in records:
        verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
    share = len(good) / len(synthetic) if synthetic else None
    silent = [r["capture"] for r in records if r.get("silent_fold")]
    return {
        "summary": True,
        "n_captures": len(records),
        "verdicts": verdicts,
        "silent_folds": silent,
        "synthetic_ok_within_bar": share,
        "repaired": [r["capture"] for r in records if r["verdict"] == "repaired"],
        "bar": {
            "median_rotation_deg": ROTATION_BAR_DEG,
            "median_centre_error_rel": CENTRE_BAR,
            "synthetic_share": SHARE_BAR,
        },
        "passed": bool(not silent and share is not None and share >= SHARE_BAR),
    }


def _real_text(record: dict[str, Any]) -> str:
    """``fern 20/20, 0.38° (max 0.54°), ok, 16 s``: one real capture's registration, errors, verdict, time."""
    if record["verdict"] == "error":
        return f"{record['capture']} SfM error, {record['seconds']:.0f} s"
    text = f"{record['capture']} {round(record['registered_fraction'] * record['n_images'])}/{record['n_images']}"
    if "median_rotation_deg" in record:
        text += f", {record['median_rotation_deg']:.2f}° (max {record['max_rotation_deg']:.2f}°)"
    text += f", {record['verdict']}"
    if record["verdict"] == "repaired" and record.get("repair_attempt"):
        text += f" by `{record['repair_attempt']}`"
    return text + f", {record['seconds']:.0f} s" + ("" if "median_rotation_deg" in record else " (no reference)")


def figure_text(result: dict[str, Any]) -> str:
    """The table's figure from ``{"captures": records, "summary": summary}`` (what ``--output`` writes)."""
    records, summary_ = result["captures"], result["summary"]
    synthetic = [r for r in records if r["capture"].startswith("synthetic_")]
    real = [r for r in records if not r["capture"].startswith("synthetic_")]
    parts = []
    if synthetic:
        verdicts: dict[str, int] = {}
        for r in synthetic:
            verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
        counts = ", ".join(f"{n} {('SfM error' + 's' * (n > 1)) if v == 'error' else v}" for v, n in verdicts.items())
        within = sum(bool(r.get("within_bar")) for r in synthetic)
        folds = [r["median_rotation_deg"] for r in synthetic if r.get("silent_fold")]
        fold_text = f"{len(folds)} silent folds (ok or repaired at {span(folds)}°)" if folds else "no silent fold"
        parts.append(f"{counts}; {within}/{len(synthetic)} within the bar; {fold_text}{tick(summary_['passed'])}")
    if real:
        measured = [r for r in real if r["verdict"] == "error" or "median_rotation_deg" in r]
        passed = all(r.get("median_rotation_deg", np.inf) < REAL_BAR_DEG for r in measured)
        parts.append("; ".join(_real_text(r) for r in real) + tick(passed))
    return "; ".join(parts) or "no capture posed"


def configuration(args: argparse.Namespace, real: list[str]) -> dict[str, Any]:
    """The configuration run (``real``: the real captures posed), as ``ROWS`` has them."""
    kinds = [kind for kind, n in (("synthetic", args.synthetic), ("real", len(real))) if n]
    sizes = {"size": args.size, "views": args.views} if args.synthetic else {"size": None, "views": None}
    fov = {} if not args.synthetic or args.path_fov else {"fov": "drawn"}
    return {"captures": "+".join(kinds), **sizes, **fov, "mapper": args.mapper, "max_features": args.max_features}


def goal_text(args: argparse.Namespace, real: list[str]) -> str:
    """The table's goal: the captures posed and their bars."""
    parts = []
    if args.synthetic:
        fixed = f" at {args.size or 'drawn'} px × {args.views or 'drawn'} views" if args.size or args.views else ""
        parts.append(
            f"{args.synthetic} random synthetic captures{fixed}: no silent fold; median rotation "
            f"< {ROTATION_BAR_DEG:g}° and centre < {100 * CENTRE_BAR:g} %, or a verdict other than ok; "
            f"≥ {100 * SHARE_BAR:g} % ok or repaired within it"
        )
    if real:
        parts.append(f"real captures against their cameras: < {REAL_BAR_DEG:g}°")
    return "; ".join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--synthetic", type=int, default=24, help="Number of synthetic captures (seeds from --first-seed)."
    )
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--real", default=",".join(REAL), help="Real captures to pose, comma-separated, or none.")
    parser.add_argument("--shared-data", type=Path, default=SHARED, help="Folder of the real captures.")
    parser.add_argument(
        "--size", type=int, default=None, help="Image size of every synthetic capture (default: drawn)."
    )
    parser.add_argument("--views", type=int, default=None, help="Views of every synthetic capture (default: drawn).")
    parser.add_argument(
        "--path-fov",
        action="store_true",
        help="Each scene path's own field of view (tabletop 50°, object 40°, room 75°; the captures of rows 2 and 3) "
        f"instead of one drawn from {FOV_RANGE_DEG[0]:g}–{FOV_RANGE_DEG[1]:g}°.",
    )
    parser.add_argument("--mapper", default="auto")
    parser.add_argument("--max-features", type=int, default=4096)
    parser.add_argument("--output", type=Path, default=None, help="Also write every record (and the summary) here.")
    add_record_option(parser)
    args = parser.parse_args()

    from nerftwin.io.atomic import write_json_atomic

    real = [] if args.real.strip().lower() == "none" else [n.strip() for n in args.real.split(",") if n.strip()]
    unknown = sorted(set(real) - set(REAL))
    if unknown:
        parser.error(f"unknown real capture(s) {', '.join(unknown)}; choose from {', '.join(REAL)} or none")
    records = []
    root = Path(tempfile.mkdtemp(prefix="nerftwin_bench_poses_quality_"))
    try:
        jobs: list[tuple[str, Any]] = [("synthetic", args.first_seed + k) for k in range(args.synthetic)]
        jobs += [("real", name) for name in real]
        for kind, key in jobs:
            folder = root / f"{kind}_{key}"
            start = time.perf_counter()
            if kind == "synthetic":
                capture = synthetic_capture(int(key), folder / "capture", args.size, args.views, args.path_fov)
            else:
                capture = real_capture(str(key), args.shared_data)
                if capture is None:
                    print(json.dumps({"capture": key, "skipped": f"not in {args.shared_data}"}), flush=True)
                    continue
            render_s = time.perf_counter() - start
            record = {**measure(capture, folder / "posed", args), "render_s": round(render_s, 2)}
            records.append(record)
            print(json.dumps(record), flush=True)
            shutil.rmtree(folder, ignore_errors=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    result = summary(records)
    print(json.dumps(result), flush=True)
    if args.output is not None:
        write_json_atomic(args.output, {"captures": records, "summary": result})
    figure = figure_text({"captures": records, "summary": result})
    recorded(
        args,
        row_id("poses_quality", configuration(args, real), ROWS),
        "`poses_quality.py`",
        goal_text(args, real),
        figure,
    )


if __name__ == "__main__":
    main()
