"""The report and the checkoff sheet in headless Chromium: no errors, nothing fetched, not blank."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from browser import CHROMIUM, Chromium, png_pixels
from report_cases import build

from grader.pages import write_pages

pytestmark = [
    pytest.mark.browser,
    # CI installs chromium: there a missing one fails (an unchecked page is not a pass).
    pytest.mark.skipif(not Path(CHROMIUM).exists() and not os.environ.get("CI"),
                       reason="needs Debian's chromium"),
]


@pytest.fixture(scope="module")
def browser():
    b = Chromium()
    yield b
    b.close()


@pytest.fixture(scope="module")
def pages(tmp_path_factory):
    root = tmp_path_factory.mktemp("pages")
    out = {}
    for scenario in ("reference", "crash", "skeleton", "fail_cylinders"):
        results, context = build(scenario)
        write_pages(results, context, root / scenario)
        out[scenario] = root / scenario
    return out


def png_stats(browser, png: bytes) -> dict:
    """Size, distinct colours (sampled) and ink share of a screenshot."""
    try:
        import PIL  # noqa: F401  (optional: fast decoding when present)
    except ImportError:
        return browser.pixel_stats(png)
    px = png_pixels(png)
    flat = px.reshape(-1, 3)
    sample = flat[:: max(1, len(flat) // 200_000)]
    bg = flat[0].astype(int)
    return {"width": px.shape[1], "height": px.shape[0],
            "colours": len(np.unique((sample[:, 0].astype(np.int64) << 16)
                                     | (sample[:, 1].astype(np.int64) << 8) | sample[:, 2])),
            "ink": float((np.abs(sample.astype(int) - bg).sum(axis=1) > 60).mean())}


def not_blank(browser, png: bytes, where: Path) -> None:
    where.write_bytes(png)
    keep = os.environ.get("GRADER_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy2(where, Path(keep) / where.name)
    st = png_stats(browser, png)
    assert st["width"] > 150 and st["height"] > 150, st
    assert st["colours"] > 20, f"{where}: the screenshot is (nearly) one colour: {st}"
    assert st["ink"] > 0.01, f"{where}: almost nothing drawn: {st}"


def clean(load, url: str) -> None:
    assert load.console_errors == [], load.console_errors
    assert load.exceptions == [], load.exceptions
    assert load.log_errors == [], load.log_errors
    assert load.off_file(url) == [], load.off_file(url)
    assert load.failed == [], load.failed


@pytest.mark.parametrize("scenario", ["reference", "crash", "skeleton"])
def test_report_loads_clean(browser, pages, scenario, tmp_path):
    path = pages[scenario] / "report.html"
    load = browser.load(path, scale=0.75 if scenario == "reference" else 0.5)
    clean(load, path.resolve().as_uri())
    assert load.title.startswith(f"Grade: {scenario}.zip")
    assert "Rubric" in load.text and "Deductions" in load.text
    not_blank(browser, load.png, tmp_path / f"report-{scenario}.png")


@pytest.mark.parametrize("scenario", ["reference", "skeleton"])
def test_checkoff_sheet_loads_clean(browser, pages, scenario, tmp_path):
    path = pages[scenario] / "checkoff.html"
    load = browser.load(path, scale=0.5)
    clean(load, path.resolve().as_uri())
    assert "Map of the code" in load.text and "Questions" in load.text
    not_blank(browser, load.png, tmp_path / f"checkoff-{scenario}.png")


def test_report_of_lost_cylinders_shows_the_frames(browser, pages, tmp_path):
    path = pages["fail_cylinders"] / "report.html"
    assert path.stat().st_size < 6_000_000
    load = browser.load(path, scale=0.5)
    clean(load, path.resolve().as_uri())
    assert "What cost points" in load.text and "missed the green cylinder" in load.text
    ev = browser.call("Runtime.evaluate", returnByValue=True, expression=(
        "JSON.stringify(Array.from(document.images).map(i => "
        "[i.complete, i.naturalWidth, i.getBoundingClientRect().top]))"))
    imgs = json.loads(ev["result"]["value"])
    # The worst frame on the first screen, then one picture per frame that lost points.
    assert len(imgs) == 4 and all(done and w == 640 for done, w, _ in imgs), imgs
    assert imgs[0][2] < 900, "the worst frame is not on the first screen"
    not_blank(browser, load.png, tmp_path / "report-lost-cylinders.png")
    top = png_pixels(load.png)[: 450]  # the first screen, at scale 0.5
    dark = (top.astype(int).sum(axis=2) < 120).mean()
    assert dark > 0.02, "no picture is visible on the first screen"


def test_report_fits_a_phone(browser, pages, tmp_path):
    path = pages["reference"] / "report.html"
    load = browser.load(path, width=390, scale=0.5)
    clean(load, path.resolve().as_uri())
    # Wide tables scroll inside their own box; the page itself does not scroll sideways.
    assert load.scroll_width <= load.viewport_width + 1, (load.scroll_width, load.viewport_width)
    not_blank(browser, load.png, tmp_path / "report-phone.png")


def test_canvas_and_pillow_decoding_agree(browser, pages):
    png = browser.load(pages["reference"] / "report.html", scale=0.5).png
    canvas = browser.pixel_stats(png)
    assert canvas["colours"] > 20 and canvas["ink"] > 0.01
    pytest.importorskip("PIL")
    mine = png_stats(browser, png)
    assert (mine["width"], mine["height"]) == (canvas["width"], canvas["height"])
    assert abs(mine["ink"] - canvas["ink"]) < 0.02


def test_the_harness_sees_errors_requests_and_blank_pages(browser, tmp_path):
    bad = tmp_path / "bad.html"
    bad.write_text('<!DOCTYPE html><html><body><p>x</p><img src="http://127.0.0.1:9/a.png">'
                   "<script>console.error('boom'); undefined_fn();</script></body></html>")
    load = browser.load(bad)
    assert any("boom" in e for e in load.console_errors)
    assert load.exceptions
    assert "http://127.0.0.1:9/a.png" in load.off_file(bad.resolve().as_uri())
    blank = tmp_path / "blank.html"
    blank.write_text("<!DOCTYPE html><html><body style='background:#fff'></body></html>")
    with pytest.raises(AssertionError, match="one colour"):
        not_blank(browser, browser.load(blank).png, tmp_path / "blank.png")
