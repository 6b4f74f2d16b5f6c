"""The HTML report: rendered for graded runs of every kind, checked for what must be on it."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest
from report_cases import REFERENCE, SCENARIOS, build, line_of

from grader.pages import write_pages
from grader.report.render import rerender, why_sentence
from grader.results import fault_results
from grader.rubric import load_rubric


class _Page(HTMLParser):
    """Collects text, tags and attributes; fails on anything that would fetch."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.text: list[str] = []
        self.tags: list[tuple[str, dict]] = []
        self.ids: set[str] = set()
        self.hits: list[str] = []
        self._in_hit = 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        if "id" in a:
            self.ids.add(a["id"])
        if "hit" in (a.get("class") or "").split():
            self._in_hit = 1
            self.hits.append("")

    def handle_endtag(self, tag):
        if tag == "div" and self._in_hit:
            self._in_hit = 0

    def handle_data(self, data):
        self.text.append(data)
        if self._in_hit:
            self.hits[-1] += data


def parse(path: Path) -> _Page:
    p = _Page()
    p.feed(path.read_text(encoding="utf-8"))
    p.all = " ".join(" ".join(p.text).split())
    return p


_RENDERED: dict[tuple, tuple[dict, _Page, Path]] = {}


def render_case(tmp_path: Path, scenario: str, **kw) -> tuple[dict, _Page, Path]:
    """Render a case once per test session (the tests using it only read the output)."""
    key = (scenario, tuple(sorted(kw.items())))
    if key not in _RENDERED:
        results, context = build(scenario, **kw)
        out = tmp_path / scenario
        path = write_pages(results, context, out)
        assert path == out / "report.html"
        _RENDERED[key] = (results, parse(path), out)
    return _RENDERED[key]


def assert_self_contained(page: _Page, html: str) -> None:
    for tag, a in page.tags:
        assert tag not in ("script", "link", "iframe", "object", "embed"), tag
        if tag == "img":  # pictures are embedded: a data URI, never a file or a URL
            assert a.get("src", "").startswith("data:image/jpeg;base64,"), a.get("src", "")[:40]
            continue
        for key in ("src", "href"):
            v = a.get(key)
            if v is not None:
                assert v.startswith("#") or v == "checkoff.html" or v == "report.html", v
    assert "url(" not in html and "@import" not in html
    css = html.split("<style>", 1)[1].split("</style>", 1)[0]
    assert "&#" not in css and "&quot;" not in css and '"DejaVu Sans Mono"' in css  # not escaped
    assert "Content-Security-Policy" in html and "default-src 'none'" in html


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_every_kind_of_run_renders_the_header_and_rubric_table(tmp_path, scenario):
    results, page, out = render_case(tmp_path, scenario)
    html = (out / "report.html").read_text(encoding="utf-8")
    assert_self_contained(page, html)
    extra = results["extra_data"]
    assert f"{scenario}.zip" in page.all
    assert extra["submission_sha256"] in page.all
    assert extra["graded_file"] in page.all
    assert f"rubric assignment1 v{extra['rubric_version']}" in page.all
    assert f"grader {extra['grader_version']}" in page.all
    assert f"{results['score']:g} / {extra['max_score']:g}" in page.all
    for cat in extra["categories"].values():
        assert f"cat-{next(k for k, v in extra['categories'].items() if v is cat)}" in page.ids
        assert cat["title"] in page.all
    # One sentence per category says why; a category that lost points names the check.
    for t in results["tests"]:
        assert f"check-{t['extra_data']['check']}" in page.ids
    assert "@media print" in html and "break-before: page" in html
    assert 'name="viewport"' in html and "@media (max-width: 600px)" in html


def test_reference_run_shows_all_the_evidence(tmp_path):
    results, page, out = render_case(tmp_path, "reference")
    html = (out / "report.html").read_text(encoding="utf-8")
    assert results["score"] == 15.0
    # Preprocessing: counts at each stage per frame, the timing chart with the period and
    # the reference's bars.
    assert "Points at each stage, per frame" in page.all
    assert "pipeline/stage0_box" in page.all and "inside the box" in page.all
    assert html.count('class="bar"') == 8 and html.count('class="ref"') == 8
    assert "period at 0.5x: 1000 ms" in html
    # Planes: per-frame fractions and the truth plane.
    assert "floor/ceiling/table removed" in page.all and "floor [0, -1, 0, 0.3]" in page.all
    # Cylinders: one top-down plot per frame with the truth circle and the detection.
    assert html.count('class="topdown"') == 3
    assert html.count('class="truth"') == 3 and html.count('class="det"') == 3
    assert "Centre and radius errors" in page.all
    # Labels: a swatch with its HSV, the label and the truth, and the hue strip with the
    # code's thresholds.
    assert re.search(r'class="swatch" style="background:rgb\(\d+,\d+,\d+\)"', html)
    assert "green from ns green" in page.all
    hue_line = line_of(REFERENCE, "if 60 <= h < 170")
    assert f"line {hue_line}: if 60 <= h < 170:" in page.all
    assert "threshold 170° (line" in html
    # ROS: topics, types, rates, a message summary.
    assert "visualization_msgs/msg/MarkerArray" in page.all and "markers: 1, ns: green" in page.all
    assert "Deductions None." in page.all
    assert "failed when called directly" not in page.all  # the array variant is the grader's guess
    assert (out / "checkoff.html").is_file() and 'href="checkoff.html"' in html


def test_skeleton_run_says_what_is_missing(tmp_path):
    results, page, out = render_case(tmp_path, "skeleton")
    assert results["score"] == 0.0
    assert "0 / 15" in page.all
    assert "No CYLINDER markers" in page.all
    assert "no published cloud" in page.all.lower() or "nothing was published" in page.all.lower()
    html = (out / "report.html").read_text(encoding="utf-8")
    assert 'class="topdown"' in html  # the truth is still drawn, with the misses marked
    assert ">missed<" in html


@pytest.mark.parametrize("scenario,category,evidence", [
    ("fail_preprocessing", "preprocessing", "bar over"),
    ("fail_planes", "plane_segmentation", "floor/ceiling/table only"),
    ("fail_cylinders", "cylinder_detection", ">false +<"),
    ("fail_labels", "semantic_labeling", "green</td></tr>"),
    ("fail_ros", "ros_integration", "not upright"),
])
def test_a_failed_category_is_red_in_the_table_with_its_evidence(tmp_path, scenario, category,
                                                                evidence):
    results, page, out = render_case(tmp_path, scenario)
    html = (out / "report.html").read_text(encoding="utf-8")
    cat = results["extra_data"]["categories"][category]
    assert cat["score"] < cat["max_score"]
    row = re.search(rf'<tr class="bad"><td><a href="#cat-{category}">.*?</tr>', html, re.S)
    assert row, f"{category} row not marked"
    assert f"{cat['score']:g} / {cat['max_score']:g}" in row.group(0)
    assert evidence in html
    others = [c for k, c in results["extra_data"]["categories"].items()
              if k not in (category, "pink_bonus") and c["score"] < c["max_score"]]
    # Each failing scenario costs (mostly) its own category.
    assert len(others) <= 1


def test_fail_labels_shows_label_against_truth(tmp_path):
    _, page, out = render_case(tmp_path, "fail_labels")
    assert "red from ns green" in page.all


def test_crash_shows_the_exception_and_the_students_line(tmp_path):
    _, page, out = render_case(tmp_path, "crash")
    line = line_of(REFERENCE, "found.append(((center, axis, radius)")
    assert "AttributeError: 'CylinderPipeline' object has no attribute 'last_found'" in page.all
    assert f"cylinder_node.py:{line}" in page.all
    assert any("found.append(((center, axis, radius)" in h for h in page.hits)
    assert any(h.startswith(str(line)) for h in page.hits)
    # In the checks it cost: the cylinder and plane categories lost points and show it.
    html = (out / "report.html").read_text(encoding="utf-8")
    sec = html.split('id="cat-cylinder_detection"')[1].split("<section")[0]
    assert "Your node failed on frames" in sec and "last_found" in sec


def test_hang_shows_the_timeout_and_where_it_was(tmp_path):
    _, page, out = render_case(tmp_path, "hang")
    line = line_of(REFERENCE, "for _ in range(cfg.max_planes):")
    assert "the callback ran past 20 s and was stopped" in page.all
    assert "timeout" in page.all
    assert any("for _ in range(cfg.max_planes):" in h for h in page.hits)
    assert f"cylinder_node.py:{line}" in page.all


def test_banned_library_deduction_with_source_lines(tmp_path):
    results, page, out = render_case(tmp_path, "banned")
    assert results["score"] == 10.0
    assert "deduction: banned_libraries" in page.all
    assert "banned_node.py:1" in page.all and "open3d is banned" in page.all
    assert any("import open3d as o3d" in h for h in page.hits)
    assert "bonus +0 of 1 · deductions -5" in page.all


def test_review_items_are_boxed_at_the_top(tmp_path):
    results, context = build("reference")
    results["extra_data"]["review"].append({"item": "cylinder_node.py:12", "kind": "scan",
                                            "why": "dynamic import: __import__(name)"})
    path = write_pages(results, context, tmp_path)
    html = path.read_text(encoding="utf-8")
    box = html.split('id="review"')[1].split("</div>")[0]
    assert "dynamic import: __import__(name)" in box and "2 item(s)" in box
    assert html.index('id="review"') < html.index('id="summary"')


def test_grader_fault_page(tmp_path):
    rubric = load_rubric()
    results = fault_results(rubric, "KeyError: 'x'", {"submission": "s.zip",
                                                       "grader_traceback": ["Traceback", "KeyError: 'x'"]})
    path = write_pages(results, {"fault": "Traceback (most recent call last):\nKeyError: 'x'"},
                         tmp_path)
    page = parse(path)
    assert "Not graded: the grader itself failed" in page.all
    assert "KeyError: 'x'" in page.all and "nothing was charged" in page.all
    assert "Rubric" not in page.all


def test_intake_error_and_nothing_gradable_still_render(tmp_path):
    rubric = load_rubric()
    from grader.checks.base import CheckResult
    from grader.results import build_results

    for why in ("The submission could not be opened: not a zip file",
                "Nothing to grade: no .py file defines a Node subclass"):
        checks = [CheckResult(s.id, s.category, s.name, 0.0, s.points, f"Not graded: {why}")
                  for s in rubric.checks()]
        results = build_results(rubric, checks, [], meta={"submission": "x.zip"},
                                review=[{"item": "submission", "why": why}], output=why,
                                execution_time=0.1)
        ctx = {"evidence": None, "truths": {}, "checks": checks, "scan": {}, "sources": {},
               "timing_recording": None, "public_only": False}
        page = parse(write_pages(results, ctx, tmp_path / str(len(why))))
        assert why in page.all
        assert "0 / 15" in page.all
        assert not (tmp_path / str(len(why)) / "checkoff.html").exists()


def test_empty_context_renders(tmp_path):
    results, _ = build("skeleton")
    page = parse(write_pages(results, {}, tmp_path))
    assert "skeleton.zip" in page.all


def test_student_text_is_escaped(tmp_path):
    results, context = build("crash")
    results["extra_data"]["review"].append({"item": "<script>alert(1)</script>", "why": "x"})
    html = write_pages(results, context, tmp_path).read_text(encoding="utf-8")
    assert "<script>alert(1)" not in html and "&lt;script&gt;" in html


def test_public_only_hides_truth_details(tmp_path):
    results, context = build("fail_cylinders", public_only=True)
    html = write_pages(results, context, tmp_path).read_text(encoding="utf-8")
    assert 'class="truth"' not in html and "truth planes" in html  # column header only
    assert "floor [0, -1, 0, 0.3]" not in html
    assert not (tmp_path / "checkoff.html").exists()


def test_rerender_keeps_evidence_and_saved_data_is_json(tmp_path):
    results, context = build("reference")
    write_pages(results, context, tmp_path)
    (tmp_path / "results.json").write_text(json.dumps(results), encoding="utf-8")
    first = (tmp_path / "report.html").read_text(encoding="utf-8")
    json.loads((tmp_path / "report-data.json").read_text(encoding="utf-8"))
    rerender(tmp_path)
    second = (tmp_path / "report.html").read_text(encoding="utf-8")
    strip = re.compile(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC")
    assert strip.sub("", first) == strip.sub("", second)


def test_why_sentence_picks_the_verdict():
    out = "Measured: this and that with a threshold.\nTopic t: 3 frames.\nNo point: nothing matched."
    assert why_sentence(out) == "No point: nothing matched."
    assert why_sentence("") == ""


def test_terminal_summary_is_plain_off_a_terminal(tmp_path):
    import io

    from grader.summary import print_summary

    results, context = build("banned")
    write_pages(results, context, tmp_path)
    (tmp_path / "results.json").write_text(json.dumps(results), encoding="utf-8")
    buf = io.StringIO()
    print_summary(results, tmp_path / "results.json", buf)
    text = buf.getvalue()
    assert "\x1b[" not in text
    assert "Data Preprocessing" in text and "Pink cylinder (bonus)" in text
    assert "(bonus) (bonus)" not in text
    assert "deduction: banned_libraries" in text and "-5" in text
    assert f"{results['score']:g} / 15" in text
    assert f"report:  {tmp_path / 'report.html'}" in text
    assert f"checkoff sheet: {tmp_path / 'checkoff.html'}" in text
    fault = fault_results(load_rubric(), "KeyError: 'x'", {"submission": "s.zip"})
    buf = io.StringIO()
    print_summary(fault, tmp_path / "results.json", buf)
    assert "NOT GRADED" in buf.getvalue() and "KeyError: 'x'" in buf.getvalue()


def test_progress_only_on_a_terminal():
    import io
    import os
    import select

    from grader.progress import Progress

    buf = io.StringIO()
    p = Progress.for_stream(buf)
    p.step("decode", "rgbd_bag_0")
    p.frame("decode rgbd_bag_0", 3, 4)
    assert buf.getvalue() == ""
    master, slave = os.openpty()
    with os.fdopen(slave, "w") as tty:
        p = Progress.for_stream(tty)
        assert p.enabled
        p.step("run", "cylinder_node.py")
        p.frame("rgbd_bag_0", 4, 4)
        p.frame("decode x", 7, 0)  # total unknown: the count alone
        tty.flush()
        out = ""
        while True:  # a pty hands back what is there; read until it stays empty
            ready, _, _ = select.select([master], [], [], 0.5)
            if not ready:
                break
            out += os.read(master, 4096).decode()
    os.close(master)
    assert "run: cylinder_node.py" in out and "rgbd_bag_0: frame 4/4" in out
    assert "decode x: frame 7" in out
