"""Report sections of the capture: kept and dropped frames (frames.json), camera poses (transforms.json)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from nerftwin.errors import NerftwinError
from nerftwin.report.embed import array_uri, figure_uri, image_file_uri
from nerftwin.report.html import Section, caption, esc, figure, img, note, table
from nerftwin.report.previews import plot_cameras
from nerftwin.report.run_folder import RunFolder

THUMB_SIDE = 160
MAX_THUMBS = 24
"""Most thumbnails per strip (kept frames are picked evenly over the capture)."""


def _thumb(uri: str, label: str, dropped: bool) -> str:
    cls = "thumb dropped" if dropped else "thumb"
    return f'<figure class="{cls}">{img(uri, label)}<figcaption>{esc(label)}</figcaption></figure>'


def _video_frames(video: Path, indices: set[int]) -> dict[int, np.ndarray]:
    """Decoded frames of ``video`` at the given decode indices (upright, as the frames stage saw them)."""
    from nerftwin.capture.video import probe_video, rotate_for_display
    from nerftwin.io.video import iter_video_frames

    if not indices:
        return {}
    rotation = probe_video(video).rotation
    found: dict[int, np.ndarray] = {}
    last = max(indices)
    for k, (_, frame) in enumerate(iter_video_frames(video)):
        if k in indices:
            found[k] = rotate_for_display(frame, rotation)
        if k >= last:
            break
    return found


def _dropped_images(doc: dict, dropped: list[dict], video_thumbnails: bool) -> dict[int, str]:
    """Data URIs of dropped frames, from the photo folder or the video they came from (by list position)."""
    source = Path(str(doc.get("source", "")))
    uris: dict[int, str] = {}
    if doc.get("kind") == "photos":
        for k, record in enumerate(dropped):
            photo = source / Path(str(record.get("source", ""))).name
            if photo.is_file():
                try:
                    uris[k] = image_file_uri(photo, THUMB_SIDE, "jpeg")
                except NerftwinError:
                    continue
    elif video_thumbnails and source.is_file():
        wanted = {int(r["video_frame"]) for r in dropped if isinstance(r.get("video_frame"), int)}
        try:
            frames = _video_frames(source, wanted)
        except NerftwinError:
            return uris
        for k, record in enumerate(dropped):
            if record.get("video_frame") in frames:
                uris[k] = array_uri(frames[record["video_frame"]], THUMB_SIDE, "jpeg")
    return uris


def frames_section(run: RunFolder, video_thumbnails: bool = True) -> Section:
    """Thumbnails of kept and dropped frames and a table of every candidate with its measurements and reason."""
    doc = run.json("frames.json")
    if not isinstance(doc, dict) or not isinstance(doc.get("frames"), list):
        return Section(
            "frames",
            "Frames",
            note("no frames.json: the frames stage did not run (posed data or photos given directly)"),
            False,
        )
    records = [r for r in doc["frames"] if isinstance(r, dict)]
    kept = [r for r in records if r.get("kept")]
    dropped = [r for r in records if not r.get("kept")]
    reasons: dict[str, int] = {}
    for r in dropped:
        reasons[str(r.get("reason"))] = reasons.get(str(r.get("reason")), 0) + 1
    parts = [
        f"<p>{len(kept)} of {len(records)} candidate frames kept from <code>{esc(doc.get('source', '?'))}</code>"
        + (f"; dropped: {esc(', '.join(f'{n} {reason}' for reason, n in reasons.items()))}" if reasons else "")
        + ".</p>"
    ]
    picks = np.unique(np.linspace(0, len(kept) - 1, min(len(kept), MAX_THUMBS)).round().astype(int)) if kept else []
    thumbs = []
    for i in picks:
        record = kept[i]
        try:
            uri = image_file_uri(run.path(str(record.get("file"))), THUMB_SIDE, "jpeg")
        except NerftwinError:
            continue
        thumbs.append(_thumb(uri, Path(str(record.get("file"))).name, False))
    parts.append(
        "<h3>Kept frames</h3>"
        + (f'<div class="strip">{"".join(thumbs)}</div>' if thumbs else note("no kept frame image found"))
    )
    if dropped:
        shown = dropped[:MAX_THUMBS]
        uris = _dropped_images(doc, shown, video_thumbnails)
        for k, record in enumerate(shown):  # frames dropped late (not registered) still have their file
            if k not in uris and record.get("file"):
                try:
                    uris[k] = image_file_uri(run.path(str(record["file"])), THUMB_SIDE, "jpeg")
                except NerftwinError:
                    pass
        thumbs = [_thumb(uris[k], f"{_where(r)}: {r.get('reason')}", True) for k, r in enumerate(shown) if k in uris]
        parts.append(
            "<h3>Dropped frames</h3>"
            + (
                f'<div class="strip">{"".join(thumbs)}</div>'
                if thumbs
                else note("the dropped frames' source is not at hand, so no thumbnails")
            )
        )
    header = [
        "#",
        "file",
        "source",
        "video frame",
        "time (s)",
        "sharpness",
        "misalignment (px)",
        "exposure",
        "kept",
        "reason",
    ]
    rows = [
        [
            i,
            r.get("file") or "",
            r.get("source", ""),
            r.get("video_frame"),
            r.get("time_s"),
            r.get("sharpness"),
            r.get("misalignment"),
            r.get("exposure"),
            bool(r.get("kept")),
            r.get("reason") or "",
        ]
        for i, r in enumerate(records)
    ]
    parts.append(
        "<h3>Every candidate</h3>"
        + table(header, rows, ["" if r.get("kept") else "dropped" for r in records], scroll=True)
    )
    if run.exists("frames.png"):
        parts.append(
            figure(image_file_uri(run.path("frames.png"), 1100), "sharpness and misalignment over time (frames.png)")
        )
    return Section("frames", "Frames", "".join(parts))


def _where(record: dict) -> str:
    if record.get("video_frame") is not None:
        return f"frame {record['video_frame']}"
    return Path(str(record.get("source") or record.get("file") or "?")).name


def _pose_checks(poses: Any) -> list[dict]:
    """The pose verification's checks in transforms.json's ``nerftwin_poses`` (none when it is absent)."""
    return [c for c in poses.get("checks", []) if isinstance(c, dict)] if isinstance(poses, dict) else []


def camera_roles(data: Any) -> tuple[np.ndarray | None, np.ndarray, list[str]]:
    """Which cameras of a read transforms.json are held out and which the pose verification flagged.

    Returns:
        (T,) indices of the held-out cameras (None without a split), (K,) indices of the flagged cameras, and the
        flagged image names as the checks list them.
    """
    from nerftwin.scene.dataset import holdout_splits

    test = (data.splits or holdout_splits(len(data.cameras))).get("test")
    checks = _pose_checks(data.metadata.get("nerftwin_poses"))
    flagged_names = list(dict.fromkeys(str(name) for c in checks for name in c.get("flagged", []) or []))
    by_name = {Path(p).name: k for k, p in enumerate(data.image_paths)}
    flagged = np.array(
        sorted({by_name[Path(n).name] for n in flagged_names if Path(n).name in by_name}), dtype=np.int64
    )
    return (None if test is None else np.asarray(test, dtype=np.int64)), flagged, flagged_names


def cameras_section(run: RunFolder) -> Section:
    """Camera frustums and the sparse points as a 3D plot and a top view, with the intrinsics."""
    from nerftwin.io.ply import read_ply
    from nerftwin.io.transforms import read_transforms

    if not run.exists("transforms.json"):
        return Section("cameras", "Camera poses", note("no transforms.json: the poses stage did not run"), False)
    data = read_transforms(run.path("transforms.json"))
    cameras = data.cameras
    test, flagged, flagged_names = camera_roles(data)
    points = colours = None
    if run.exists("sparse_pc.ply"):
        sparse = read_ply(run.path("sparse_pc.ply"))
        points, colours = sparse.xyz.astype(np.float64), sparse.rgb
    poses = data.metadata.get("nerftwin_poses")
    checks = _pose_checks(poses)
    text = f"{len(cameras)} cameras" + (
        f" and {len(points):,} sparse points (sparse_pc.ply)" if points is not None else " (no sparse_pc.ply)"
    )
    text += f"; {len(flagged)} flagged by the pose verification (red)" if len(flagged) else ""
    plot = figure(figure_uri(plot_cameras(cameras, test, points, colours, flagged), dpi=90), text)
    rows: list[list[Any]] = [
        ["cameras", len(cameras)],
        ["camera model", cameras.camera_model],
        ["image size (px)", f"{int(cameras.width[0])} × {int(cameras.height[0])}"],
        ["focal length (px)", f"{cameras.fx[0]:.1f}, {cameras.fy[0]:.1f}"],
        ["metric", "unknown" if data.metric is None else str(data.metric).lower()],
    ]
    centres = cameras.c2w[:, :3, 3]
    if len(cameras) > 1:
        rows.append(["camera path length", float(np.linalg.norm(np.diff(centres, axis=0), axis=1).sum())])
    if isinstance(poses, dict):
        rows.extend([f"poses: {k}", v] for k, v in poses.items() if not isinstance(v, (dict, list)))
    parts = [verification_html(poses if isinstance(poses, dict) else None, checks, flagged_names)]
    parts.append(f'<div class="grid">{plot}<div>{table(["property", "value"], rows)}</div></div>')
    parts.append(
        caption(
            "Frustums at the camera centres, looking down their −z axis (OpenGL); blue: training, "
            "orange: held out" + (", red: flagged by the pose verification." if len(flagged) else ".")
        )
    )
    if checks:
        header = ["check", "result", "value", "limit", "flagged frames", "message"]
        classes = ["" if c.get("passed", True) or c.get("skipped") else "dropped" for c in checks]
        parts.append("<h3>Pose verification</h3>" + table(header, [_check_row(c) for c in checks], classes))
    return Section("cameras", "Camera poses", "".join(parts))


def _check_row(check: dict) -> list[Any]:
    """A verification record (``nerftwin_poses.checks``) as a table row."""
    result = "skipped" if check.get("skipped") else "passed" if check.get("passed") else "FAILED"
    flagged = [Path(str(n)).name for n in (check.get("flagged") or [])]
    shown = ", ".join(flagged[:MAX_FLAGGED_SHOWN]) + (" …" if len(flagged) > MAX_FLAGGED_SHOWN else "")
    return [check.get("name", "?"), result, check.get("value"), check.get("limit"), shown, check.get("message", "")]


MAX_FLAGGED_SHOWN = 12
"""Most flagged frames named per check in the report's table (all are in transforms.json)."""


def verification_html(poses: dict | None, checks: list[dict], flagged: list[str]) -> str:
    """The pose verdict as one paragraph: ok, or what failed and which frames (flagged ones listed)."""
    if poses is None or "verdict" not in poses:
        return note("no pose verdict in transforms.json: the poses were given, or written before they were verified")
    verdict = str(poses.get("verdict"))
    ran = [c for c in checks if not c.get("skipped")]
    if verdict == "ok":
        return (
            f"<p>Pose verdict: <b>ok</b> ({sum(bool(c.get('passed')) for c in ran)} of {len(ran)} checks passed, "
            f"{len(checks) - len(ran)} without data).</p>"
        )
    if verdict == "repaired":
        repair = poses.get("repair") or {}
        first = next(iter(repair.get("attempts") or []), {})
        return (
            f"<p>Pose verdict: <b>repaired</b>: the first reconstruction did not verify "
            f"({esc(', '.join(first.get('failed_checks') or []))}); repair attempt "
            f"<b>{esc(str(repair.get('attempt')))}</b> did ({sum(bool(c.get('passed')) for c in ran)} of "
            f"{len(ran)} checks passed, {len(checks) - len(ran)} without data).</p>"
        )
    reasons = [str(r) for r in poses.get("reasons", []) or []]
    accepted = (
        " — kept with <code>--accept-suspect</code>; the twin may be wrong where the flagged frames point"
        if poses.get("accepted")
        else ""
    )
    text = f'<p class="bad">Pose verdict: <b>{esc(verdict)}</b>{accepted}.</p>'
    if reasons:
        text += "<ul>" + "".join(f"<li>{esc(r)}</li>" for r in reasons) + "</ul>"
    if flagged:
        text += f"<p>Flagged frames ({len(flagged)}): {esc(', '.join(Path(n).name for n in flagged))}</p>"
    return text
