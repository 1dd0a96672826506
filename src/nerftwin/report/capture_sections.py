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
        return Section("frames", "Frames", note("no frames.json: the frames stage did not run (posed data or photos given directly)"), False)
    records = [r for r in doc["frames"] if isinstance(r, dict)]
    kept = [r for r in records if r.get("kept")]
    dropped = [r for r in records if not r.get("kept")]
    reasons: dict[str, int] = {}
    for r in dropped:
        reasons[str(r.get("reason"))] = reasons.get(str(r.get("reason")), 0) + 1
    parts = [f"<p>{len(kept)} of {len(records)} candidate frames kept from <code>{esc(doc.get('source', '?'))}</code>"
             + (f"; dropped: {esc(', '.join(f'{n} {reason}' for reason, n in reasons.items()))}" if reasons else "") + ".</p>"]
    picks = np.unique(np.linspace(0, len(kept) - 1, min(len(kept), MAX_THUMBS)).round().astype(int)) if kept else []
    thumbs = []
    for i in picks:
        record = kept[i]
        try:
            uri = image_file_uri(run.path(str(record.get("file"))), THUMB_SIDE, "jpeg")
        except NerftwinError:
            continue
        thumbs.append(_thumb(uri, Path(str(record.get("file"))).name, False))
    parts.append("<h3>Kept frames</h3>" + (f'<div class="strip">{"".join(thumbs)}</div>' if thumbs else note("no kept frame image found")))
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
        parts.append("<h3>Dropped frames</h3>" + (f'<div class="strip">{"".join(thumbs)}</div>' if thumbs else note("the dropped frames' source is not at hand, so no thumbnails")))
    header = ["#", "file", "source", "video frame", "time (s)", "sharpness", "misalignment (px)", "exposure", "kept", "reason"]
    rows = [[i, r.get("file") or "", r.get("source", ""), r.get("video_frame"), r.get("time_s"), r.get("sharpness"), r.get("misalignment"),
             r.get("exposure"), bool(r.get("kept")), r.get("reason") or ""] for i, r in enumerate(records)]
    parts.append("<h3>Every candidate</h3>" + table(header, rows, ["" if r.get("kept") else "dropped" for r in records], scroll=True))
    if run.exists("frames.png"):
        parts.append(figure(image_file_uri(run.path("frames.png"), 1100), "sharpness and misalignment over time (frames.png)"))
    return Section("frames", "Frames", "".join(parts))


def _where(record: dict) -> str:
    if record.get("video_frame") is not None:
        return f"frame {record['video_frame']}"
    return Path(str(record.get("source") or record.get("file") or "?")).name


def cameras_section(run: RunFolder) -> Section:
    """Camera frustums and the sparse points as a 3D plot and a top view, with the intrinsics."""
    from nerftwin.io.ply import read_ply
    from nerftwin.io.transforms import read_transforms
    from nerftwin.scene.dataset import holdout_splits

    if not run.exists("transforms.json"):
        return Section("cameras", "Camera poses", note("no transforms.json: the poses stage did not run"), False)
    data = read_transforms(run.path("transforms.json"))
    cameras = data.cameras
    test = (data.splits or holdout_splits(len(cameras))).get("test")
    points = colours = None
    if run.exists("sparse_pc.ply"):
        sparse = read_ply(run.path("sparse_pc.ply"))
        points, colours = sparse.xyz.astype(np.float64), sparse.rgb
    plot = figure(figure_uri(plot_cameras(cameras, test, points, colours), dpi=90),
                  f"{len(cameras)} cameras" + (f" and {len(points):,} sparse points (sparse_pc.ply)" if points is not None else " (no sparse_pc.ply)"))
    rows: list[list[Any]] = [["cameras", len(cameras)], ["camera model", cameras.camera_model],
                             ["image size (px)", f"{int(cameras.width[0])} × {int(cameras.height[0])}"],
                             ["focal length (px)", f"{cameras.fx[0]:.1f}, {cameras.fy[0]:.1f}"],
                             ["metric", "unknown" if data.metric is None else str(data.metric).lower()]]
    centres = cameras.c2w[:, :3, 3]
    if len(cameras) > 1:
        rows.append(["camera path length", float(np.linalg.norm(np.diff(centres, axis=0), axis=1).sum())])
    poses = data.metadata.get("nerftwin_poses")
    if isinstance(poses, dict):
        rows.extend([f"poses: {k}", v] for k, v in poses.items() if not isinstance(v, (dict, list)))
    parts = [f'<div class="grid">{plot}<div>{table(["property", "value"], rows)}</div></div>']
    parts.append(caption("Frustums at the camera centres, looking down their −z axis (OpenGL); blue: training, orange: held out."))
    return Section("cameras", "Camera poses", "".join(parts))
