"""The report as a browser draws it: Debian's headless Chromium (skipped where it is not installed; .ci/run installs
it) renders a 1 kHz demo's report.html at 1280 and 800 px. The page must not scroll sideways, and every figure
must be drawn: inside each matplotlib panel's box, found from the DOM, the screenshot has data pixels spread
over a good part of its height and width. A panel whose curve is squashed flat against an axis (the fit's
acceleration on the scale of the demonstration's noise) fails that; a blank or missing figure fails it too.

The page itself has no script; the layout is read from a copy with one script added that writes the boxes
into the DOM, which ``--dump-dom`` then prints.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from emgpost.jobs import pipeline
from emgpost.jobs.plugins import Host
from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import experiment1_demo, write_csv

CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs it with apt-get)")

# an input name with markup and no space to break at: the heading and the certificates' files column must wrap
LONG_HOSTILE = "a<b>&$x$'\"_svg><script>alert(1)<_script>" + "_no_space_or_hyphen_to_break_at" * 5
FIGURES = ("path", "position", "kinematics", "stiffness", "deviation", "margins")
PANELS = {"path": 4, "position": 3, "kinematics": 4, "stiffness": 2, "deviation": 1, "margins": 1}  # path: + colorbar
WIDTHS = (1280, 800)

# writes {scroll_width, client_width, height, wide, split, figs: [{id, box, axes, legends}]} into <pre id="probe">
# (wide: elements past the right edge; split: table numbers over two lines);
# a box is [left, top (page), width, height] in CSS px, an axes box is its background patch's
PROBE = """<script>addEventListener("load", () => {
  const d = document.documentElement;
  const box = (e) => { const b = e.getBoundingClientRect(); return [b.left, b.top + scrollY, b.width, b.height]; };
  const figs = [...document.querySelectorAll("svg.fig")].map((s) => {
    const name = s.id.slice(4);
    return {
      id: s.id, box: box(s),
      axes: [...s.querySelectorAll(`g[id^="${name}-axes_"]`)].map((g) => box(g.querySelector("path"))),
      legends: [...s.querySelectorAll(`g[id^="${name}-legend_"]`)].map(box),
    };
  });
  const wide = [...document.body.querySelectorAll("*")]
    .filter((e) => e.getBoundingClientRect().right > d.clientWidth + 0.5).map((e) => e.tagName + "#" + e.id);
  const lines = (e) => { const r = document.createRange(); r.selectNodeContents(e); return r.getClientRects().length; };
  const split = [...document.querySelectorAll("td")]
    .filter((td) => /^[-+0-9.e %]+$/.test(td.textContent.trim()) && lines(td) > 1).map((td) => td.textContent);
  const p = document.createElement("pre");
  p.id = "probe";
  p.textContent = JSON.stringify({scroll_width: d.scrollWidth, client_width: d.clientWidth, height: d.scrollHeight,
                                  wide: wide.slice(0, 10), split: split.slice(0, 10), figs});
  document.body.appendChild(p);
});</script>"""


@pytest.fixture(scope="module")
def page(host: Host, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """report.html of a 6 s demo at 1 kHz, with a program's certificate and Table III's extra columns."""
    d = tmp_path_factory.mktemp("report-chromium")
    src = d / (LONG_HOSTILE + ".csv")
    write_csv(experiment1_demo(duration=6.0, rate=1000.0, seed=5), src)
    opts = pipeline.JobOptions(exporters=("report", "krl"), export_options={"report": {"sensitivity": True}})
    pipeline.run(pipeline.Job(input=src, out=d / "out", options=opts), host, progress=lambda _m: None)
    plain = d / "report.html"  # a plain name for the URL; the content is the same
    shutil.copy(d / "out" / "report.html", plain)
    return plain


@pytest.fixture(scope="module")
def oriented_page(host: Host, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """report.html of a 4 s bag with an orientation: the orientation figure and its margins panel too."""
    d = tmp_path_factory.mktemp("report-orientation")
    src = d / "quat.bag"  # the bag fixtures carry an orientation
    write_demo(experiment1_demo(duration=4.0, rate=250.0, seed=5), src, "ros1")
    opts = pipeline.JobOptions(exporters=("report",))
    res = pipeline.run(pipeline.Job(input=src, out=d / "out", options=opts), host, progress=lambda _m: None)
    assert res.manifest["orientation"]["fitted"]
    return d / "out" / "report.html"


def chromium(tmp: Path, *args: str) -> subprocess.CompletedProcess[str]:
    profile = tmp / "profile"
    profile.mkdir(exist_ok=True)
    cmd = [
        str(CHROMIUM),
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",  # the layout width is the window's, at every height
        "--force-device-scale-factor=1",  # one screenshot pixel a CSS px, so the DOM's boxes index the image
        f"--user-data-dir={profile}",
        "--enable-logging=stderr",
        "--v=0",
        *args,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=False)


CONSOLE = re.compile(r"CONSOLE[^\]]*\]\s*(.*)")


def console_messages(stderr: str) -> list[str]:
    """What the page logged to the console (Chromium prints each as ``…:CONSOLE(line)] "text", source: …``)."""
    return [m.group(1) for m in CONSOLE.finditer(stderr)]


def layout(tmp: Path, page: Path, width: int) -> tuple[dict[str, Any], str, list[str]]:
    """(the probe's boxes, the rendered DOM, the console messages) of ``page`` in a window ``width`` px wide."""
    probed = tmp / f"probe-{width}.html"
    probed.write_text(page.read_text(encoding="utf-8").replace("</body>", PROBE + "</body>"), encoding="utf-8")
    done = chromium(tmp, f"--window-size={width},900", "--dump-dom", probed.as_uri())
    assert done.returncode == 0, done.stderr[-2000:]
    found = re.search(r'<pre id="probe">(.*?)</pre>', done.stdout, re.DOTALL)
    assert found, "the probe ran: " + done.stderr[-2000:]
    return json.loads(html.unescape(found.group(1))), done.stdout, console_messages(done.stderr)


def screenshot(tmp: Path, page: Path, width: int, height: int) -> np.ndarray:
    """The whole page at ``width`` px, as RGB in [0, 1], one row a CSS px."""
    import matplotlib.image

    shot = tmp / f"shot-{width}.png"
    done = chromium(tmp, f"--window-size={width},{height}", f"--screenshot={shot}", page.as_uri())
    assert done.returncode == 0 and shot.stat().st_size > 0, done.stderr[-2000:]
    img = np.asarray(matplotlib.image.imread(shot))[..., :3]
    assert img.shape[:2] == (height, width)
    return img


def curve_pixels(img: np.ndarray) -> np.ndarray:
    """Curves and filled data: dark or coloured. Not the white background, the light grey grid or the pale tube."""
    return (img.min(axis=2) < 0.7) | (img.max(axis=2) - img.min(axis=2) > 0.2)


def tube_pixels(img: np.ndarray) -> np.ndarray:
    """The tolerance tube's and the ± ρ band's pale blue (emgpost_report.draw.TUBE, #cfe3f5)."""
    return (np.abs(img - np.array([0xCF, 0xE3, 0xF5]) / 255.0) < 0.06).all(axis=2)


def crop(mask: np.ndarray, b: list[float], inset: int = 0) -> np.ndarray:
    left, top, w, h = (round(v) for v in b)
    return mask[top + inset : top + h - inset, left + inset : left + w - inset]


def check_drawn(img: np.ndarray, figs: list[dict[str, Any]], width: int) -> None:
    """Every figure has ink; in every panel the data (curves, and the tube or band they lie in) cover more than a
    fifth of its height and half its width, and the curves a tenth of its width."""
    curves, tube = curve_pixels(img), tube_pixels(img)
    for fig in figs:
        name = fig["id"].removeprefix("fig-")
        whole = crop(curves, fig["box"])
        assert whole.size and whole.mean() > 0.01, f"{name} at {width} px: the figure's box has ink"
        for legend in fig["legends"]:  # a legend's keys are not the panel's data
            crop(curves, legend)[...] = False
            crop(tube, legend)[...] = False
        assert len(fig["axes"]) >= PANELS.get(name, 1), name
        for k, axes in enumerate(fig["axes"]):
            c, t = crop(curves, axes, inset=3), crop(tube, axes, inset=3)  # inside the spines
            rows, cols = (c | t).any(axis=1).mean(), (c | t).any(axis=0).mean()
            drawn = c.any(axis=0).mean()
            assert rows > 0.2 and cols > 0.5 and drawn > 0.1, (
                f"{name} panel {k} at {width} px: data over {rows:.0%} of its height and {cols:.0%} of its width, "
                f"curves over {drawn:.0%} of its width"
            )


def test_console_check_works(tmp_path: Path) -> None:
    """A page that logs an error is caught, so the report's empty console below means something."""
    bad = tmp_path / "bad.html"
    bad.write_text('<!DOCTYPE html><html><body><script>console.error("emgpost-probe")</script></body></html>')
    probe = chromium(tmp_path, "--dump-dom", bad.as_uri())
    assert probe.returncode == 0, probe.stderr[-2000:]
    assert any("emgpost-probe" in m for m in console_messages(probe.stderr)), probe.stderr[-2000:]


@pytest.mark.parametrize("width", WIDTHS)
def test_report_fits_and_every_figure_is_drawn(page: Path, tmp_path: Path, width: int) -> None:
    boxes, dom, console = layout(tmp_path, page, width)
    assert console == [], "the report logs nothing to the console"
    # the page fits the window: nothing reaches past its right edge, so there is no sideways scroll
    assert boxes["scroll_width"] <= boxes["client_width"] == width, boxes
    assert boxes["wide"] == [], boxes["wide"]
    assert boxes["split"] == [], "no number in the tables is broken over two lines"
    assert [f["id"] for f in boxes["figs"]] == [f"fig-{n}" for n in FIGURES]
    for fig in boxes["figs"]:
        left, _top, w, h = fig["box"]
        assert left >= 0 and left + w <= width and w > 0.6 * width and h > 100, fig
    # the DOM as rendered: the tables with their rows, the hostile name still text
    ii = re.search(r'<table id="table-ii">.*?</table>', dom, re.DOTALL)
    assert ii and len(re.findall(r"<tr>", ii.group(0))) == 1 + 8  # header and the eight metrics
    iii = re.search(r'<table id="table-iii">.*?</table>', dom, re.DOTALL)
    assert iii and "fit at ρ*/2" in iii.group(0) and len(re.findall(r"<tr>", iii.group(0))) == 1 + 5
    assert '<table id="certificates">' in dom
    assert "<script>alert(1)" not in dom
    check_drawn(screenshot(tmp_path, page, width, round(boxes["height"])), boxes["figs"], width)


def test_the_orientation_figures_are_drawn(oriented_page: Path, tmp_path: Path) -> None:
    boxes, _dom, console = layout(tmp_path, oriented_page, 1280)
    assert console == [] and boxes["scroll_width"] <= 1280
    figs = {f["id"]: f for f in boxes["figs"]}
    assert list(figs) == [f"fig-{n}" for n in (*FIGURES, "orientation")]
    assert len(figs["fig-margins"]["axes"]) == 2 and len(figs["fig-orientation"]["axes"]) == 3
    check_drawn(screenshot(tmp_path, oriented_page, 1280, round(boxes["height"])), boxes["figs"], 1280)


def test_a_flattened_panel_is_caught(page: Path, tmp_path: Path) -> None:
    """The pixel check fails a figure whose curves are squashed against an axis, as a shared scale did to the
    fit's acceleration on a 1 kHz demo: the same page with the kinematics panels' data drawn flat."""
    boxes, _dom, _console = layout(tmp_path, page, 1280)
    img = screenshot(tmp_path, page, 1280, round(boxes["height"]))
    kin = next(f for f in boxes["figs"] if f["id"] == "fig-kinematics")
    flat = img.copy()
    left, top, w, h = (round(v) for v in kin["axes"][3])  # acceleration after
    flat[top + 3 : top + h - 3, left + 3 : left + w - 3] = 1.0
    flat[top + h - 6 : top + h - 4, left + 3 : left + w - 3] = (0.12, 0.47, 0.71)  # a line along the bottom
    check_drawn(img, [kin], 1280)
    with pytest.raises(AssertionError, match="kinematics panel 3"):
        check_drawn(flat, [kin], 1280)
