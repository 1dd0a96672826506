"""The report of a real small run, loaded in headless Chromium: every image decodes, nothing is
fetched or refused, no script error, and a full-page screenshot is written (its path is printed)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from report_fixtures import BLURRED, OVEREXPOSED, pipeline_run

from nerftwin.report.html import CSP
from nerftwin.report.page import write_report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (apt-get install chromium)")

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-default-apps",
    "--mute-audio",
    "--hide-scrollbars",
]
NONCE = "nerftwin-test"
CHECK = (
    """<script nonce="%s">
window.addEventListener('load', () => {
  const images = Array.from(document.images);
  const bad = images.filter(i => !(i.complete && i.naturalWidth > 0 && i.naturalHeight > 0)).map(i => i.alt);
  const out = document.createElement('pre');
  out.id = 'nerftwin-check';
  out.textContent = JSON.stringify({n: images.length, bad: bad, height: document.documentElement.scrollHeight,
                                    sections: Array.from(document.querySelectorAll('section'))\
.map(s => [s.id, s.dataset.present])});
  document.body.appendChild(out);
});
</script>"""
    % NONCE
)


VIEW_CHECK = (
    """<script nonce="%s">
window.addEventListener('load', () => {
  const view = window.nerftwinScene3d;
  const out = document.createElement('pre');
  out.id = 'nerftwin-check';
  if (view) {
    const layers = view.layers();
    const canvas = document.querySelector('#scene3d canvas');
    const shown = view.coveredPixels();
    const without = {};
    for (const [name, visible] of layers) {
      if (!visible) continue;
      view.setVisible(name, false);
      without[name] = view.coveredPixels();
      view.setVisible(name, true);
    }
    layers.forEach(([name]) => view.setVisible(name, false));
    const none = view.coveredPixels();
    layers.forEach(([name]) => view.setVisible(name, true));
    const all = view.coveredPixels();
    layers.forEach(([name, visible]) => view.setVisible(name, visible));
    const boxes = document.querySelectorAll('#scene3d input[type=checkbox]').length;
    canvas.dispatchEvent(new WheelEvent('wheel', {deltaY: -400, clientX: 300, clientY: 300, bubbles: true,
                                                  cancelable: true}));
    const zoomed = view.coveredPixels();
    document.querySelector('#scene3d button').click();
    const reset = view.coveredPixels();
    out.textContent = JSON.stringify({layers, shown, without, none, all, boxes, zoomed, reset,
                                      size: [canvas.width, canvas.height]});
  } else {
    out.textContent = JSON.stringify({missing: document.querySelector('.scene3d-status').textContent});
  }
  document.body.appendChild(out);
});
</script>"""
    % NONCE
)
OFFLINE = [
    "--proxy-server=http://127.0.0.1:9",
    "--proxy-bypass-list=<-loopback>",
    "--host-resolver-rules=MAP * ~NOTFOUND",
]
"""Chromium with every network request sent nowhere."""


def with_check(page: str, script: str) -> str:
    """The page with a checking script appended, allowed by nonce beside the page's own scripts."""
    policy = re.search(r'<meta http-equiv="Content-Security-Policy" content="([^"]*)">', page)
    assert policy and policy.group(1).startswith(CSP) and page.count("Content-Security-Policy") == 1
    checked = policy.group(0).replace("script-src ", f"script-src 'nonce-{NONCE}' ")
    return page.replace(policy.group(0), checked).replace("</body>", script + "</body>")


def _check_result(stdout: str) -> dict:
    found = re.search(r'<pre id="nerftwin-check">(.*?)</pre>', stdout, re.S)
    assert found, "the load handler did not run: " + stdout[-500:]
    return json.loads(found.group(1).replace("&quot;", '"').replace("&amp;", "&"))


def chromium(args: list[str], tmp: Path, timeout: float = 90) -> subprocess.CompletedProcess:
    """Run headless Chromium with a throw-away profile; console messages go to stderr."""
    profile = tmp / f"profile-{len(list(tmp.glob('profile-*')))}"
    command = [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout)


def console_problems(stderr: str) -> list[str]:
    """Lines of Chromium's log that tell of a page problem (script error, refused or failed load)."""
    return [
        line
        for line in stderr.splitlines()
        if re.search(r"Uncaught|Refused to|net::ERR_|Content.Security.Policy|Failed to load", line)
    ]


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    out = pipeline_run(tmp_path_factory.mktemp("report_run"))
    return write_report(out)


def test_report_renders_in_chromium(report, tmp_path):
    page = report.read_text(encoding="utf-8")
    n_img = len(re.findall(r"<img\b", page))
    assert (
        n_img >= 20
    )  # 13 kept + 3 dropped thumbnails, cameras, curves, 2 views, cloud, mesh, hsv, clusters, objects ...
    # A copy with a checking script (allowed by nonce; the report itself runs none) reports what the browser decoded.
    checked = tmp_path / "checked.html"
    checked.write_text(with_check(page, CHECK), encoding="utf-8")
    run = chromium(["--virtual-time-budget=5000", "--dump-dom", checked.as_uri()], tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    result = _check_result(run.stdout)
    assert result["n"] == n_img and result["bad"] == []
    assert console_problems(run.stderr) == []
    present = dict(result["sections"])
    for key in (
        "frames",
        "cameras",
        "training",
        "views",
        "metrics",
        "exports",
        "isolation",
        "objects",
        "demo",
        "merit",
    ):
        assert present[key] == "true", key
    assert present["removal"] == "false"
    # The real page, as a user sees it: a full-height screenshot.
    shot = tmp_path / "report.png"
    height = int(min(max(result["height"], 800), 16000))
    run = chromium([f"--window-size=1280,{height}", f"--screenshot={shot}", report.as_uri()], tmp_path)
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    assert console_problems(run.stderr) == []
    from PIL import Image

    with Image.open(shot) as im:
        pixels = np.asarray(im.convert("RGB"), dtype=np.float64)
    assert pixels.shape[:2] == (height, 1280)
    assert pixels.std() > 20  # pictures and text, not a blank page
    print(f"\nreport screenshot: {shot}")


def test_the_3d_view_draws_and_toggles_with_the_network_off(report, tmp_path):
    checked = tmp_path / "view.html"
    checked.write_text(with_check(report.read_text(encoding="utf-8"), VIEW_CHECK), encoding="utf-8")
    args = ["--window-size=1280,1000", "--virtual-time-budget=5000", *OFFLINE, "--dump-dom", checked.as_uri()]
    run = chromium(args, tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    assert console_problems(run.stderr) == []  # no script error, nothing refused or fetched
    result = _check_result(run.stdout)
    assert "missing" not in result, result
    names = [name for name, _ in result["layers"]]
    assert names[:4] == ["cameras", "scene cloud", "scene mesh", "object_000 cloud"] and result["boxes"] == len(names)
    width, height = result["size"]
    assert width >= 640 and height >= 500
    assert result["shown"] > 0.02 * width * height  # the opening view draws the scene
    assert result["none"] == 0  # every layer hidden: only the background
    assert result["all"] > result["shown"]  # the hidden meshes add pixels
    for name, covered in result["without"].items():
        assert covered < result["shown"], name  # every shown layer draws something of its own
    assert result["zoomed"] > 1.2 * result["shown"]  # the wheel zooms in: the scene covers more of the canvas
    assert result["reset"] == result["shown"]  # and "reset view" goes back to the opening view
    # The page as a user opens it, offline: a screenshot whose 3D canvas is not blank.
    shot = tmp_path / "view.png"
    run = chromium(["--window-size=1280,900", *OFFLINE, f"--screenshot={shot}", report.as_uri()], tmp_path)
    assert run.returncode == 0 and shot.is_file() and console_problems(run.stderr) == []
    from PIL import Image

    with Image.open(shot) as im:
        canvas = np.asarray(im.convert("RGB"), dtype=np.float64)[300:800, 40:900]
    assert (np.abs(canvas - canvas[5, 5]).sum(axis=-1) > 30).mean() > 0.01
    print(f"\n3D view screenshot: {shot}")


def test_report_lists_the_dropped_frames(report):
    page = report.read_text(encoding="utf-8")
    frames = page[page.index('id="frames"') : page.index('id="cameras"')]
    for i in BLURRED:
        assert f"frame {i}: blurry" in frames
    assert f"frame {OVEREXPOSED}: overexposed" in frames
    assert frames.count('class="dropped"') == len(BLURRED) + 1  # table rows of the dropped candidates
