"""write_report / `nerftwin report`: sections shown or omitted by what the run folder holds, every
string from a file escaped, only data-URI images and in-page links, atomic output; and the helpers."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser

import numpy as np
import pytest
from report_fixtures import composed_run
from typer.testing import CliRunner

from nerftwin.cameras import Cameras
from nerftwin.cli import app
from nerftwin.errors import InputError
from nerftwin.io.ply import read_ply
from nerftwin.report.page import build_page, write_report
from nerftwin.report.previews import frustum_corners
from nerftwin.report.scene3d import three_script, view_script
from nerftwin.report.tables import figures_of_merit

HOSTILE = '<script>alert("x")</script><img src=x onerror=alert(1)>&'
ALLOWED_TAGS = {
    "html",
    "head",
    "meta",
    "title",
    "style",
    "body",
    "header",
    "h1",
    "h2",
    "h3",
    "div",
    "nav",
    "a",
    "main",
    "section",
    "p",
    "b",
    "code",
    "table",
    "thead",
    "tbody",
    "tr",
    "th",
    "td",
    "figure",
    "figcaption",
    "img",
    "footer",
    "ul",
    "li",
    "script",
}


class _Tags(HTMLParser):
    """Every start tag with its attributes, and the text of <style> blocks."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str]]] = []

    def handle_starttag(self, tag: str, attrs: list) -> None:
        self.tags.append((tag, dict(attrs)))


def _tags(page: str) -> list[tuple[str, dict[str, str]]]:
    parser = _Tags()
    parser.feed(page)
    return parser.tags


def _sections(page) -> dict[str, bool]:
    return {s.key: s.present for s in page.sections}


def test_sections_follow_the_folder(tmp_path):
    out = composed_run(tmp_path)
    page = build_page(out)
    present = _sections(page)
    assert {k for k, v in present.items() if v} == {"scene3d", "cameras", "exports", "isolation", "objects", "merit"}
    assert {k for k, v in present.items() if not v} == {"frames", "training", "views", "metrics", "removal", "demo"}
    html = page.render()
    n_objects = len(set(read_ply(out / "gt" / "points.ply").extra["label"].tolist()) - {0})
    objects = html[html.index('id="objects"') : html.index('id="removal"')]
    assert n_objects >= 4 and objects.count("<img") == n_objects  # one cloud preview each, no meshes
    assert objects.count("no object_") == n_objects  # ... and a note that each has no mesh
    assert "no frames.json" in html and "run `nerftwin eval RUN`" in html


def test_removal_demo_and_eval_sections_appear_with_their_files(tmp_path):
    out = composed_run(tmp_path)
    (out / "cloud.ply").rename(out / "cleaned.ply")
    (out / "removal.json").write_text(json.dumps({"query": ["chair"], "n_removed": 321, "threshold": 0.5}))
    (out / "demo.json").write_text(
        json.dumps({"objects": [{"name": "box", "fscore": 0.93}, {"name": "ball", "fscore": 0.81}]})
    )
    (out / "run").mkdir()
    (out / "run" / "eval.json").write_text(
        json.dumps(
            {
                "split": "test",
                "n_images": 2,
                "psnr": {"mean": 31.25, "std": 0.5},
                "ssim": {"mean": 0.9, "std": 0.01},
                "lpips": None,
                "lpips_reason": "no weights",
            }
        )
    )
    page = build_page(out)
    present = _sections(page)
    assert present["removal"] and present["demo"] and present["metrics"] and not present["exports"]
    html = page.render()
    assert "321" in html and "0.93" in html and "31.25" in html and "no weights" in html
    assert ("test PSNR (dB)", "31.25") in page.headline


def test_hostile_strings_are_escaped(tmp_path):
    out = composed_run(tmp_path)
    summary = json.loads((out / "objects" / "summary.json").read_text())
    (out / "objects" / "summary.json").write_text(json.dumps(summary | {"input": HOSTILE}))
    (out / "demo.json").write_text(json.dumps({HOSTILE: HOSTILE, "objects": [{"label": HOSTILE, "f": 1.0}]}))
    (out / "frames.json").write_text(
        json.dumps(
            {
                "source": HOSTILE,
                "kind": "video",
                "frames": [
                    {
                        "file": "images/frame_00000.png",
                        "source": HOSTILE,
                        "video_frame": 0,
                        "kept": True,
                        "reason": None,
                    },
                    {"file": None, "source": HOSTILE, "video_frame": 1, "kept": False, "reason": HOSTILE},
                ],
            }
        )
    )
    (out / "removal.json").write_text("{not json")
    html = write_report(out).read_text(encoding="utf-8")
    # The only scripts are the 3D view's (three.js and its own, allowed by hash) and its JSON data block.
    scripts = re.findall(r"<script([^>]*)>(.*?)</script>", html, re.S)
    assert [attrs for attrs, _ in scripts] == [' type="application/json" id="scene3d-data"', "", ""]
    assert [text for _, text in scripts[1:]] == [three_script(), view_script()]
    assert "<" not in scripts[0][1] and json.loads(scripts[0][1])["layers"]
    html = html.replace(scripts[0][1], "").replace(three_script(), "").replace(view_script(), "")
    assert "<script>alert" not in html and "onerror=alert" not in html.replace("onerror=alert(1)&gt;", "")
    assert html.count("&lt;script&gt;") >= 5  # frames table, summary, demo keys, values and records
    tags = _tags(html)
    assert {t for t, _ in tags} <= ALLOWED_TAGS
    for tag, attrs in tags:
        assert not any(name.startswith("on") for name in attrs), (tag, attrs)
        if tag == "img":
            assert attrs["src"].startswith("data:image/")
        if tag == "a":
            assert attrs["href"].startswith("#")
    assert "removal.json: not valid JSON" in html  # the unreadable file is named, the page still built


def test_section_errors_stay_in_their_section(tmp_path):
    out = composed_run(tmp_path)
    (out / "transforms.json").write_text(
        json.dumps({"frames": [{"file_path": "../../etc/passwd", "transform_matrix": np.eye(4).tolist()}]})
    )
    page = build_page(out)
    cameras = next(s for s in page.sections if s.key == "cameras")
    assert not cameras.present and "could not build this section" in cameras.body and "UnsafePathError" in cameras.body
    assert _sections(page)["objects"]


def test_write_report_cli_and_errors(tmp_path):
    out = composed_run(tmp_path)
    result = CliRunner().invoke(app, ["report", str(out)])
    assert result.exit_code == 0, result.output
    assert (out / "report.html").is_file() and not list(out.glob(".report*"))  # atomic: no temporary left
    custom = tmp_path / "elsewhere" / "r.html"
    result = CliRunner().invoke(app, ["report", str(out), "-o", str(custom)])
    assert result.exit_code == 0 and custom.read_text().startswith("<!DOCTYPE html>")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="nothing to report"):
        write_report(tmp_path / "empty")
    with pytest.raises(InputError, match="not found"):
        write_report(tmp_path / "missing")


def test_figures_of_merit_by_hand():
    doc = {
        "a": 1,
        "b": {"c": 2.5, "d": "text", "e": True},
        "v": [1, 2, 3],
        "objects": [{"n": 1}, {"n": 3}],
        "long": [{"x": i} for i in range(20)],
        "m": [[0.0, 1.0]] * 9,
    }
    rows = figures_of_merit(doc)
    assert rows == [
        ("a", 1),
        ("b.c", 2.5),
        ("v", [1, 2, 3]),
        ("objects[0].n", 1),
        ("objects[1].n", 3),
        ("long[*].x", "mean 9.5, min 0, max 19 (20 values)"),
        ("m", "mean 0.5, min 0, max 1 (18 values)"),
    ]


def test_frustum_corners_by_hand():
    c2w = np.eye(4)
    c2w[:3, 3] = [1.0, 2.0, 3.0]
    cams = Cameras(c2w[None], fx=1.0, fy=1.0, cx=1.0, cy=1.0, width=2, height=2)
    # pixels (0,0) (2,0) (2,2) (0,2) at depth 1: x = u - 1, y = -(v - 1), z = -1; then shifted by the centre.
    expected = np.array([[-1, 1, -1], [1, 1, -1], [1, -1, -1], [-1, -1, -1]]) + [1.0, 2.0, 3.0]
    np.testing.assert_allclose(frustum_corners(cams, 1.0)[0], expected)
    turned = c2w.copy()
    turned[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # 90° about z: camera x → world y
    np.testing.assert_allclose(
        frustum_corners(Cameras(turned[None], 1.0, 1.0, 1.0, 1.0, 2, 2), 2.0)[0][1], [1 - 2, 2 + 2, 3 - 2]
    )
