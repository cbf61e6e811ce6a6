"""The report as a person reads it: rendered by headless Chromium.

A report written like the demo's (header, summary, sections with a table, FRF and fit figures
with magnitude and phase) is opened by Chromium at 1280 x 900; a copy of the page with a
small script reports whether the summary starts within that first screen and whether every
image has loaded. Needs Debian's ``chromium`` (``apt-get install chromium``); skipped with
the reason when it is absent. The structure of the page (numbered figures, links, no copied
files) is checked without a browser.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile

import numpy as np
import pytest

from workbench.plots.fit import fit_overlay
from workbench.plots.frf import bode_grid
from workbench.report import Report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

_CHECK = """<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  var s = document.getElementById("summary");
  var r = {images: imgs.length,
           loaded: imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length,
           summary_top: s ? s.getBoundingClientRect().top : -1,
           viewport: window.innerHeight};
  var pre = document.createElement("pre");
  pre.id = "check-result";
  pre.textContent = JSON.stringify(r);
  document.body.appendChild(pre);
});
</script>"""


def _report(out):
    """A report shaped like the demo's: header, summary, a few sections with tables and figures."""
    f = np.geomspace(1.0, 4000.0, 400)
    s = 2j * np.pi * f
    G = np.empty((f.size, 2, 2), complex)
    for i in range(2):
        for j in range(2):
            G[:, i, j] = (1.0 + 0.3 * (i != j)) / (s**2 * (1 + s / 8000)) + 0.5 / (s**2 + 2 * 0.01 * 6000 * s + 6000**2)
    noisy = G * (1 + 0.02 * np.exp(1j * np.linspace(0, 40, f.size)))[:, None, None]
    rep = Report("Workbench demo: test stage", header={"date": "2026-01-01 00:00 UTC", "workbench": "0",
                                                         "seed": "0", "command": "`workbench demo`",
                                                         "stage effects": "none"})
    rep.add_section("Nonparametric FRF", "Measured lines.", table={"quantity [unit]": ["lines [1]"], "value": [400]},
                    figures=[bode_grid((f, noisy), model=G, phase=True, shade=[(1.0, 3.0)])],
                    captions=["Bode magnitude and phase"])
    rep.add_section("Structured modal fit", figures=[fit_overlay(f, noisy, {"fit": G}, pairs="all")],
                    captions=["Fit overlay, every element"])
    png = out / "already_here.png"
    from workbench.plots import save_figure

    save_figure(bode_grid((f, G)), png)
    rep.add_section("Modal analysis", figures=[png], captions=["a figure already in the output directory"])
    rep.set_summary("- **Identified**: order 4.\n- **Fitted modes**: m1 955 +/- 0.01 Hz.",
                    table={"controller": ["pole placement"], "targets met": ["4 of 4"], "not met": ["-"]})
    return rep.write(out)


def test_report_structure(tmp_path):
    index = _report(tmp_path)
    html = index.read_text()
    md = (tmp_path / "index.md").read_text()
    # title, header, summary, then the sections; links to every section
    assert html.index("<h1>") < html.index('class="meta"') < html.index('id="summary"') < html.index(
        'id="nonparametric-frf"')
    for slug in ("nonparametric-frf", "structured-modal-fit", "modal-analysis"):
        assert f'href="#{slug}"' in html and f"(#{slug})" in md
    assert "<b>seed</b>: 0" in html and "**command**: `workbench demo`" in md
    # numbered figures; relative image sources; a PNG already in the directory is not copied
    assert [int(n) for n in re.findall(r"<figcaption>Figure (\d+):", html)] == [1, 2, 3]
    srcs = re.findall(r'<img src="([^"]+)"', html)
    assert srcs[-1] == "already_here.png" and not any(s.startswith("/") for s in srcs)
    assert sorted(p.name for p in tmp_path.glob("*.png")) == sorted(srcs)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian: apt-get install chromium)")
def test_report_in_a_browser(tmp_path):
    index = _report(tmp_path)
    page = tmp_path / "index_check.html"
    page.write_text(index.read_text().replace("</body>", _CHECK + "</body>"))
    profile = tempfile.mkdtemp()
    common = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
              "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
              f"--user-data-dir={profile}", "--window-size=1280,900"]
    try:
        shot = tmp_path / "first_screen.png"
        subprocess.run(common + [f"--screenshot={shot}", index.as_uri()], check=True, capture_output=True,
                       timeout=120)
        assert shot.is_file() and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        dom = subprocess.run(common + ["--virtual-time-budget=5000", "--dump-dom", page.as_uri()], check=True,
                             capture_output=True, text=True, timeout=120).stdout
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    found = re.search(r'<pre id="check-result">(.*?)</pre>', dom)
    assert found, "the check script did not run"
    r = json.loads(found.group(1).replace("&quot;", '"'))
    assert r["images"] == 3 and r["loaded"] == r["images"], r
    assert 0 <= r["summary_top"] < 0.5 * r["viewport"], r   # the summary starts in the first half-screen


def test_section_text_is_markdown_with_raw_html_escaped(tmp_path):
    rep = Report("Escapes")
    rep.add_section("Text", "Two lines of\none paragraph with `a<b` and **bold**.\n\n"
                            "- item *one*\n- <script>x</script>")
    html = rep.write(tmp_path).read_text()
    assert "<p>Two lines of\none paragraph with <code>a&lt;b</code> and <strong>bold</strong>.</p>" in html
    assert "<ul>\n<li>item <em>one</em></li>\n<li>&lt;script&gt;x&lt;/script&gt;</li>\n</ul>" in html
    assert "<script>x" not in html
