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
    assert page.count(CSP) == 1
    checked.write_text(
        page.replace(CSP, f"{CSP}; script-src 'nonce-{NONCE}'").replace("</body>", CHECK + "</body>"), encoding="utf-8"
    )
    run = chromium(["--virtual-time-budget=5000", "--dump-dom", checked.as_uri()], tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    found = re.search(r'<pre id="nerftwin-check">(.*?)</pre>', run.stdout, re.S)
    assert found, "the load handler did not run: " + run.stdout[-500:]
    result = json.loads(found.group(1).replace("&quot;", '"').replace("&amp;", "&"))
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


def test_report_lists_the_dropped_frames(report):
    page = report.read_text(encoding="utf-8")
    frames = page[page.index('id="frames"') : page.index('id="cameras"')]
    for i in BLURRED:
        assert f"frame {i}: blurry" in frames
    assert f"frame {OVEREXPOSED}: overexposed" in frames
    assert frames.count('class="dropped"') == len(BLURRED) + 1  # table rows of the dropped candidates
