"""The per-frame ledger: each check's lost points shared by what each frame lost under its scoring."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest
from graderun import REPO, bags, grader, results, small_rubric

from grader.ledger import frame_costs, match_frame_units

sys.path.insert(0, str(REPO / "fixtures" / "submissions" / "variants"))
import make_variants  # noqa: E402


def _test(check: str, score: float, max_score: float, details: dict, category: str = "c") -> dict:
    return {"name": f"the {check} check", "score": score, "max_score": max_score,
            "tags": [category, check], "extra_data": {"check": check, "details": details}}


def _det(weight, matched_to=0, x=0.0, z=1.0, **kw) -> dict:
    return {"x": x, "z": z, "matched_to": matched_to, "weight": weight, "center_err": 0.05,
            "radius_err": 0.004, "toward_camera": 0.05, **kw}


TRUTH = [{"color": "red", "x": 0.0, "z": 1.0}, {"color": "blue", "x": 0.3, "z": 1.2}]


def test_a_half_credit_match_costs_its_missing_half_of_both_sides() -> None:
    # F1 = 2 tp / (detections + truth): a match of weight w leaves 2 (1 - w) of the
    # denominator unearned; a miss or a false positive 1; a full match 0.
    full = {"detections": [_det(1.0)], "misses": [], "false_positives": []}
    half = {"detections": [_det(0.5)], "misses": [], "false_positives": []}
    miss = {"detections": [], "misses": [1], "false_positives": []}
    fp = {"detections": [{"x": 0.5, "z": 1.5, "matched_to": None, "weight": 0.0,
                          "false_positive": True}], "misses": [], "false_positives": [0]}
    assert match_frame_units(full, TRUTH)[0] == 0.0
    units, words = match_frame_units(half, TRUTH)
    assert units == 1.0
    assert words == ["the red cylinder matched for half credit: centre 5.0 cm off (5.0 cm toward "
                     "the camera), radius +0.4 cm"]
    assert match_frame_units(miss, TRUTH) == (1.0, ["missed the blue cylinder at x 0.30, z 1.20"])
    assert match_frame_units(fp, TRUTH) == (1.0, ["a marker at x 0.50, z 1.50 matches no cylinder"])


def _cylinder_results() -> dict:
    # 6 frames: 4 with one half match each, 1 with a miss and a half match, 1 full.
    frames = [{"frame": i, "detections": [_det(0.5)], "misses": [], "false_positives": [],
               "truth": TRUTH[:1]} for i in range(4)]
    frames.append({"frame": 4, "detections": [_det(0.5)], "misses": [1], "false_positives": [],
                   "truth": TRUTH})
    frames.append({"frame": 5, "detections": [_det(1.0)], "misses": [], "false_positives": [],
                   "truth": TRUTH[:1]})
    # tp 5 x 0.5 + 1 = 3.5 of 7 truth, 6 detections: F1 = 7 / 13; score 5 x F1 / 0.9.
    f1 = 2 * 3.5 / 13
    score = round(5 * f1 / 0.9, 4)
    planes = {"recordings": {"bag": {"frames": [
        {"frame": 0, "passed": True}, {"frame": 3, "passed": False, "why": "the floor is left in"},
        {"frame": 5, "passed": False, "why": "a wall was removed"}]}}}
    labels = {"labels": [{"recording": "bag", "frame": 4, "truth": "red", "label": "pink",
                          "correct": False},
                         {"recording": "bag", "frame": 1, "truth": "red", "label": "red",
                          "correct": True}]}
    markers = {"marker_frames": [{"recording": "bag", "frame": 2, "markers": 2, "bad": 2},
                                 {"recording": "bag", "frame": 3, "markers": 1, "bad": 0}]}
    pink = {"labels": [{"recording": "bag", "frame": 0, "label": None}]}
    return {"tests": [
        _test("cylinder_f1", score, 5.0, {"recordings": {"bag": {"frames": frames}}}),
        _test("plane_removal", 1.0, 3.0, planes),
        _test("color_labels", 1.5, 2.0, labels),
        _test("markers", 0.0, 0.5, markers),
        _test("pink", 0.0, 1.0, pink, "pink_bonus"),
        _test("box_filter", 0.0, 1.0, {"box": {}}),
        _test("voxel_grid", 1.0, 1.0, {}),
    ]}


def test_every_frame_that_lost_anything_is_charged_and_the_costs_add_up() -> None:
    res = _cylinder_results()
    ledger = frame_costs(res)
    lost = {t["extra_data"]["check"]: t["max_score"] - t["score"] for t in res["tests"]}
    per_check: dict[str, float] = {}
    for f in ledger.frames:
        assert f.lost > 0
        for c in f.costs:
            assert c.points > 0
            per_check[c.check] = per_check.get(c.check, 0.0) + c.points
    for check in ("cylinder_f1", "plane_removal", "color_labels", "markers"):
        assert per_check[check] == pytest.approx(lost[check], abs=1e-9), check
    # The bonus is never lost; a check with no per-frame verdict is named, in no frame.
    assert "pink" not in per_check and "box_filter" not in per_check
    by = {c.check: c for c in ledger.checks}
    assert by["box_filter"].frames == 0 and by["box_filter"].lost == 1.0
    assert by["cylinder_f1"].frames == 5  # frame 5 was fully matched: it cost nothing
    # Frame 4 (a miss and a half match: 2 units of the F1's 6) costs twice a half-match frame.
    cyl = {f.frame: next(c for c in f.costs if c.check == "cylinder_f1").points
           for f in ledger.frames if any(c.check == "cylinder_f1" for c in f.costs)}
    assert cyl[4] == pytest.approx(2 * cyl[0]) and cyl[0] == pytest.approx(lost["cylinder_f1"] / 6)
    assert 5 not in cyl
    # Costliest first, and every frame is there with its costs.
    assert [f.lost for f in ledger.frames] == sorted((f.lost for f in ledger.frames), reverse=True)
    assert {f.frame for f in ledger.frames} == {0, 1, 2, 3, 4, 5}
    assert ledger.get("bag", 2).costs[0].check == "markers"
    assert "2 of 2 markers not upright" in ledger.get("bag", 2).costs[0].why
    assert json.loads(json.dumps(ledger.to_dict()))["frames"][0]["lost"] > 0


def test_a_check_with_full_marks_or_no_frames_costs_no_frame() -> None:
    res = _cylinder_results()
    for t in res["tests"]:
        t["score"] = t["max_score"]
    ledger = frame_costs(res)
    assert not ledger.frames and not ledger.checks


@pytest.fixture(scope="module")
def surface_axis(tmp_path_factory) -> Path:
    """The axis-on-the-surface variant graded on the bundled rgbd_bag_2 (4 frames)."""
    tmp = tmp_path_factory.mktemp("surface-axis")
    sub = make_variants.build("bug_surface_axis", tmp / "subs")
    out = tmp / "out"
    p = grader("run", str(sub), "--out", str(out), "--rubric", str(small_rubric(tmp)),
               "--bags", str(bags(tmp, ["rgbd_bag_2"])))
    assert p.returncode == 0, p.stderr[-3000:]
    return out


def test_the_surface_axis_report_lists_every_frame_that_lost_points(surface_axis: Path) -> None:
    doc = results(surface_axis)
    view = json.loads((surface_axis / "report-data.json").read_text("utf-8"))
    html = (surface_axis / "report.html").read_text("utf-8")
    cyl = next(t for t in doc["tests"] if t["extra_data"]["check"] == "cylinder_f1")
    lost = cyl["max_score"] - cyl["score"]
    assert lost > 1.0  # half matches everywhere: about 2.2 of 5 lost
    frames = [f for rec in cyl["extra_data"]["details"]["recordings"].values()
              for f in rec["frames"]]
    halves = {f["frame"] for f in frames
              if any(d.get("weight") == 0.5 for d in f["detections"])}
    assert halves  # the variant half-matches its cylinders
    # Every frame with a half match (or a miss) is in the ledger, the Frames section pictures it
    # with its cost, and the cylinder check's costs add up to its lost points.
    section = html.split('<section id="frames">', 1)[1].split("</section>", 1)[0]
    wide = section.split("<h3>The other frames</h3>", 1)[0]
    costs = [(m.group(1), float(m.group(2))) for m in
             re.finditer(r'class="cost-line" data-check="([^"]+)" data-points="([^"]+)"', wide)]
    cyl_costs = [p for c, p in costs if c == "cylinder_f1"]
    assert all(p >= 0 for _, p in costs)
    assert sum(cyl_costs) == pytest.approx(lost, abs=1e-3)
    pictured = {int(m.group(1)) for m in re.finditer(r'id="frame-rgbd_bag_2-(\d+)"', wide)}
    lost_frames = {f["frame"] for f in frames
                   if f["misses"] or f["false_positives"] or
                   any((d.get("weight") or 0) < 1 for d in f["detections"]
                       if d.get("matched_to") is not None)}
    assert halves <= lost_frames == pictured
    ledger = view["ledger"]
    for check in ledger["checks"]:
        t = next(t for t in doc["tests"] if t["extra_data"]["check"] == check["check"])
        if check["frames"]:
            assert check["in_frames"] == pytest.approx(t["max_score"] - t["score"], abs=1e-3)
    # The first screen pictures the ledger's costliest frame.
    first = html.split('id="summary"', 1)[0]
    top = ledger["frames"][0]
    assert f'id="frame-{top["recording"]}-{top["frame"]}"' in first
    # The half-credit markers are marked on their pictures, with how far off they are.
    pics = view["pictures"]["lost"]
    assert all(p["half"] for p in pics if p["frame"] in halves)
    assert any("half credit: centre" in h and "toward the camera" in h
               for p in pics for h in p["half"])
    # The systematic offset toward the camera is said once, in the Cylinder section.
    cat = html.split('id="cat-cylinder_detection"', 1)[1].split('<section', 1)[0]
    assert cat.count("Systematic offset:") == 1 and "toward the camera" in cat
    assert html.count("Systematic offset:") == 1
