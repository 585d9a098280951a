"""The report page in headless Chromium, at a wide and a narrow window: it renders, its
figures are inline SVG with a panel per agent, and nothing makes the page scroll sideways."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest
from PIL import Image

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
HEIGHT = 2000

#: Added to a copy of the page only (the report itself holds no script): what the browser
#: laid out, written into the DOM for --dump-dom.
PROBE = """<script>addEventListener("load", () => {
  const box = e => e.getBoundingClientRect();
  const r = {viewport: document.documentElement.clientWidth,
             scrollWidth: document.documentElement.scrollWidth,
             main: box(document.querySelector("main")).width,
             svgs: [...document.querySelectorAll("figure > svg")].map(s => [s.id, box(s).width]),
             panels: [...document.querySelectorAll("svg g[id*='-agent-']")].map(
               g => [g.id, box(g).width, box(g).height]),
             scrolls: [...document.querySelectorAll("div.scroll")].map(d => box(d).width),
             img: document.querySelectorAll("img").length};
  const pre = document.createElement("pre");
  pre.id = "probe"; pre.textContent = JSON.stringify(r); document.body.append(pre);
});</script>"""

needs_chromium = pytest.mark.skipif(
    not CHROMIUM.exists(), reason="needs headless Chromium: apt-get install -y chromium")


def _chromium(tmp: Path, width: int, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(CHROMIUM), *FLAGS, f"--user-data-dir={tmp / f'profile-{width}'}",
         f"--window-size={width},{HEIGHT}", *args],
        capture_output=True, text=True, timeout=90, check=False)


def _layout(page: Path, tmp: Path, width: int) -> dict:
    probe = tmp / f"probe-{width}.html"
    probe.write_text(page.read_text().replace("</body>", PROBE + "</body>"))
    dom = _chromium(tmp, width, "--dump-dom", probe.as_uri()).stdout
    found = re.search(r'<pre id="probe">(.*?)</pre>', dom, re.S)
    assert found, f"Chromium laid out nothing at {width} px"
    return json.loads(found.group(1))


def _screenshot(page: Path, tmp: Path, width: int) -> Image.Image:
    shot = tmp / f"page-{width}.png"
    _chromium(tmp, width, f"--screenshot={shot}", page.as_uri())
    assert shot.exists(), "Chromium wrote no screenshot"
    return Image.open(shot).convert("RGB")


@needs_chromium
@pytest.mark.parametrize("width", [1400, 800])
def test_page_at_a_wide_and_a_narrow_window(synthetic_report: Path, tmp_path: Path,
                                            width: int) -> None:
    page = (synthetic_report / "report.html").resolve()
    figures = json.loads((synthetic_report / "report.json").read_text())["figures"]
    r = _layout(page, tmp_path, width)
    assert r["scrollWidth"] <= r["viewport"], r  # no sideways scrolling of the page
    assert r["img"] == 0
    assert sorted(s for s, _w in r["svgs"]) == sorted(f"svg-{f}" for f in figures)
    assert all(0 < w <= r["main"] for _s, w in r["svgs"]), r["svgs"]
    assert all(w <= r["main"] + 0.5 for w in r["scrolls"]), r["scrolls"]  # tables fit or scroll
    panels = {p: (w, h) for p, w, h in r["panels"]}
    for fig in ("passivity", "attack_estimate"):
        for i in (1, 2):  # each agent's panel is drawn, and large enough to read
            w, h = panels[f"{fig}-agent-{i}"]
            assert w > 0.3 * r["main"] / 2 and h > 40, (fig, i, w, h)

    img = _screenshot(page, tmp_path, width)
    assert img.size == (width, HEIGHT)
    colors = img.getcolors(maxcolors=1 << 16)
    assert colors is None or len(colors) > 50, "the screenshot is (nearly) one colour"
    lo, hi = img.convert("L").getextrema()
    assert hi - lo > 100
    # the page's right margin (left of the scroll bar) stays empty: nothing runs off the
    # window's edge
    margin = img.crop((r["viewport"] - 12, 0, r["viewport"] - 2, HEIGHT))
    assert margin.convert("L").getextrema()[0] >= 250
