"""The oral-checkoff sheet and record: facts from real code, questions, the TA's deduction."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml
from report_cases import REFERENCE, SKELETON, build, line_of

from grader.checkoff import CheckoffError
from grader.checkoff.facts import extract_facts
from grader.checkoff.questions import build_questions, load_bank, run_facts
from grader.checkoff.record import apply_checkoff, apply_recorded, validate
from grader.cli import main
from grader.pages import write_pages
from grader.resources import rubrics_dir

BANK = load_bank(rubrics_dir() / "assignment1" / "questions.yaml")

# A student-style node: module-level functions, Python loops over points, OpenCV hue, other
# iteration counts and thresholds than the skeleton's.
STUDENT = '''\
import cv2
import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

VOXEL = 0.03
BOX_LO = [-1.5, -0.8, 0.3]
PLANE_ITERS = 250
PLANE_EPS = 0.015


class Params:
    def __init__(self):
        self.box_min = np.array([-1.5, -0.8, 0.3])
        self.box_max = np.array([1.5, 0.8, 2.5])
        self.plane_iters = 250
        self.floor_dist = 0.015
        self.normal_thresh = 0.9
        self.cyl_iters = 500
        self.cyl_dist = 0.008


def box_filter(pts, colors, cfg):
    keep = []
    for i in range(len(pts)):
        p = pts[i]
        if cfg.box_min[0] <= p[0] <= cfg.box_max[0]:
            keep.append(i)
    return pts[keep], colors[keep]


def downsample(pts, colors, size):
    keys = np.floor(pts / size).astype(int)
    _, first = np.unique(keys, axis=0, return_index=True)
    return pts[first], colors[first]


def find_plane_ransac(pts, cfg):
    best = None
    for _ in range(cfg.plane_iters):
        idx = np.random.choice(len(pts), 3, replace=False)
        n = np.cross(pts[idx[1]] - pts[idx[0]], pts[idx[2]] - pts[idx[0]])
        d = np.abs(pts @ n) < cfg.floor_dist
        best = d
    return best


def find_single_cylinder(pts, normals, cfg):
    for _ in range(cfg.cyl_iters):
        i, j = np.random.choice(len(pts), 2)
        axis = np.cross(normals[i], normals[j])
        center = pts[i] - 0.055 * normals[i]
        dist = np.linalg.norm(np.cross(pts - center, axis), axis=1)
        inl = np.abs(dist - 0.055) < cfg.cyl_dist
    return center, axis, inl


def classify(rgb):
    hsv = cv2.cvtColor(np.uint8([[rgb]]), cv2.COLOR_RGB2HSV)[0, 0]
    h = hsv[0]
    if h < 10 or h > 160:
        return "red"
    if 35 <= h < 85:
        return "green"
    if 90 <= h < 130:
        return "blue"
    return None


def estimate_normals(pts):
    pass


class CylNode(Node):
    def __init__(self):
        super().__init__("cyl")
        self.cfg = Params()
        self.create_subscription(PointCloud2, "/oakd/points", self.callback, 10)

    def callback(self, msg):
        pts = np.array([p for p in msg.points])
        pts, cols = box_filter(pts, pts, self.cfg)
        pts, cols = downsample(pts, cols, VOXEL)
        find_plane_ransac(pts, self.cfg)
        classify(cols[0])
'''

SOURCES = {"reference": {"cylinder_node.py": REFERENCE},
           "skeleton": {"cylinder_node.py": SKELETON},
           "student": {"student_node.py": STUDENT}}
RUN = {"plane_inlier_ratio": 0.45, "cyl_inlier_ratio": 0.12,
       "cylinder_colors": [{"color": "red", "h": 338.0, "s": 0.2, "v": 0.7}],
       "failures": [{"check": "cylinder_f1", "where": "rgbd_bag_2 frame 3",
                     "what": "the red cylinder at x +0.20, z 1.40 m was missed"}]}


def questions(name: str):
    src = SOURCES[name]
    facts = extract_facts(src, next(iter(src)))
    return facts, build_questions(facts, RUN, BANK, src)


def test_facts_read_the_code():
    facts, _ = questions("student")
    fn = {f.name: f for f in facts.functions}
    lines = STUDENT.splitlines()
    for f in facts.functions:
        assert lines[f.line - 1].lstrip().startswith(f"def {f.name}("), f
        assert f.end >= f.line and f.length == f.end - f.line + 1
    assert fn["estimate_normals"].stub and not fn["box_filter"].stub
    assert fn["box_filter"].role == "box" and fn["classify"].role == "classify"
    loop = [lp for lp in facts.loops if lp["function"] == "box_filter"]
    assert loop and loop[0]["ref"].line == line_of(STUDENT, "for i in range(len(pts)):")
    comp = [lp for lp in facts.loops if lp["function"] == "CylNode.callback"]
    assert comp and comp[0]["over"] == "msg.points" and comp[0]["kind"] == "comprehension"
    assert comp[0]["ref"].line == line_of(STUDENT, "[p for p in msg.points]")
    assert facts.ransac["plane"]["iterations"]["value"] == 250
    assert facts.ransac["cylinder"]["iterations"]["value"] == 500
    assert facts.ransac["plane"]["thresholds"][0]["value"] == 0.015
    assert facts.axis_lines[0].text == "axis = np.cross(normals[i], normals[j])"
    assert [t["numbers"] for t in facts.hue_tests][:2] == [[10.0, 160.0], [35.0, 85.0]]
    assert "first point" in facts.voxel["how"]
    assert facts.box["min"] == [-1.5, -0.8, 0.3] and facts.box["max"] == [1.5, 0.8, 2.5]
    assert facts.cv2_hsv is not None and "cvtColor" in facts.cv2_hsv.text


def test_reference_facts():
    facts, _ = questions("reference")
    assert facts.loops == []
    assert "averages the colours" in facts.voxel["how"]
    assert facts.axis_lines and "cross(" in facts.axis_lines[0].text
    assert not any(f.stub for f in facts.functions if f.role)


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_questions_point_at_lines_that_hold_what_they_quote(name):
    _, qs = questions(name)
    src = SOURCES[name]
    assert 8 <= len(qs) <= 12, [q.id for q in qs]
    assert len({q.text for q in qs}) == len(qs)
    for q in qs:
        assert q.refs, q.id
        for r in q.refs:
            lines = src[r.file].splitlines()
            assert 0 < r.line <= r.end <= len(lines), (q.id, r)
            assert lines[r.line - 1].strip() == r.text, (q.id, r)
        # Every code span a question quotes is on one of the lines it points at.
        span_text = " ".join(" ".join(src[r.file].splitlines()[r.line - 1:r.end]) for r in q.refs)
        span_text = " ".join(span_text.split())
        for quoted in re.findall(r"`([^`]+)`", q.text):
            if quoted == "pass":
                continue
            assert quoted.rstrip("…") in span_text, (q.id, quoted)
        # A line number the question names is one of its references.
        for n in re.findall(r"\bline (\d+)\b", q.text):
            assert any(r.line <= int(n) <= r.end for r in q.refs), (q.id, n)


def test_two_submissions_get_different_questions():
    _, ref = questions("reference")
    _, skel = questions("skeleton")
    _, stud = questions("student")
    assert {q.text for q in ref}.isdisjoint({q.text for q in skel})
    assert {q.text for q in ref}.isdisjoint({q.text for q in stud})
    ids = {n: {q.id.split("-")[0] for q in qs} for n, qs in
           (("ref", ref), ("skel", skel), ("stud", stud))}
    assert "python_loop" in ids["stud"] and "python_loop" not in ids["ref"]
    assert "stub" in ids["skel"] and "axis" in ids["ref"]
    assert "cv2_hue_range" in ids["stud"]
    stud_text = " ".join(q.text for q in stud)
    assert "250 samples of 3 points" in stud_text and "500 times" in stud_text
    prob = next(q for q in stud if q.id == "plane_ransac_probability")
    # 1 - (1 - 0.45^3)^250, the probability of one all-floor sample.
    assert f"{1 - (1 - 0.45 ** 3) ** 250:.4f}" in prob.listen
    fail = next(q for q in stud if q.id == "failed_frame")
    assert "rgbd_bag_2 frame 3" in fail.text and "find_single_cylinder" in fail.text


def test_bank_is_validated(tmp_path):
    bad = tmp_path / "q.yaml"
    bad.write_text("questions: [{ask: no id}]\n")
    with pytest.raises(CheckoffError):
        load_bank(bad)


def graded_dir(tmp_path: Path, scenario: str = "reference") -> tuple[Path, Path, dict]:
    results, context = build(scenario)
    out = tmp_path / "out"
    write_pages(results, context, out)
    (out / "results.json").write_text(json.dumps(results), encoding="utf-8")
    sub = tmp_path / "cylinder_node.py"
    sub.write_text(context["sources"]["cylinder_node.py"], encoding="utf-8")
    return out, sub, results


def test_run_facts_from_a_graded_run():
    results, context = build("fail_cylinders")
    rf = run_facts(results, context)
    assert 0.0 < rf["plane_inlier_ratio"] < 1.0
    assert rf["cylinder_colors"][0]["color"] == "green"
    assert 60 <= rf["cylinder_colors"][0]["h"] <= 170
    assert any("missed" in f["what"] for f in rf["failures"])
    # A failed variant of a probe that worked another way is not the student's crash.
    assert run_facts(*build("reference"))["crash"] is None
    crash = run_facts(*build("crash"))["crash"]
    assert crash["line"] == line_of(REFERENCE, "found.append(((center, axis, radius)")


def test_cli_checkoff_writes_the_sheet_and_the_report_links_it(tmp_path, capsys):
    out, sub, _ = graded_dir(tmp_path)
    (out / "checkoff.html").unlink()
    assert main(["checkoff", str(sub), "--results", str(out)]) == 0
    sheet = (out / "checkoff.html").read_text(encoding="utf-8")
    assert "Map of the code" in sheet and "find_single_cylinder" in sheet
    assert sheet.count('class="question check"') >= 8
    assert "explained" in sheet and "partly" in sheet and "Oral-checkoff deduction" in sheet
    assert 'content: "";' in sheet  # the stylesheet is inlined as it is, not HTML-escaped
    assert 'href="checkoff.html"' in (out / "report.html").read_text(encoding="utf-8")
    tpl = yaml.safe_load((out / "checkoff-template.yaml").read_text(encoding="utf-8"))
    assert len(tpl["questions"]) >= 8
    assert "checkoff sheet:" in capsys.readouterr().out


def test_cli_checkoff_without_results_is_a_usage_error(tmp_path, capsys):
    sub = tmp_path / "n.py"
    sub.write_text(SKELETON)
    assert main(["checkoff", str(sub), "--results", str(tmp_path / "none")]) == 2
    assert "no results here" in capsys.readouterr().err


def test_cli_checkoff_warns_on_another_submission(tmp_path, capsys):
    out, sub, _ = graded_dir(tmp_path)
    assert main(["checkoff", str(sub), "--results", str(out)]) == 0
    assert "is not the one graded" in capsys.readouterr().err  # the case's sha is made up


def test_record_applies_replaces_and_rerenders(tmp_path, capsys):
    out, sub, results = graded_dir(tmp_path)
    base = results["score"]
    assert main(["checkoff", "record", str(sub), "--results", str(out), "--deduct", "2",
                 "--note", "could not explain the axis"]) == 0
    doc = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert doc["score"] == base - 2
    oral = [d for d in doc["extra_data"]["deductions"] if d["id"] == "oral_checkoff"]
    assert oral and oral[0]["points"] == -2.0 and "could not explain the axis" in oral[0]["reason"]
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "deduction: oral_checkoff" in html and "could not explain the axis" in html
    assert f"{base - 2:g} / 15" in html
    rec = yaml.safe_load((out / "checkoff.yaml").read_text(encoding="utf-8"))
    assert rec["points"] == -2.0
    # Recording again replaces the deduction; it is never applied twice.
    assert main(["checkoff", "record", str(sub), "--results", str(out), "--deduct", "1"]) == 0
    doc = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert doc["score"] == base - 1
    assert sum(d["id"] == "oral_checkoff" for d in doc["extra_data"]["deductions"]) == 1


def test_record_from_a_filled_template(tmp_path):
    out, sub, results = graded_dir(tmp_path)
    tpl = yaml.safe_load((out / "checkoff-template.yaml").read_text(encoding="utf-8"))
    tpl["deduct"] = 3
    tpl["by"] = "TA Kim"
    tpl["note"] = "RANSAC copied"
    tpl["questions"][0]["mark"] = "not"
    filled = tmp_path / "filled.yaml"
    filled.write_text(yaml.safe_dump(tpl), encoding="utf-8")
    assert main(["checkoff", "record", str(sub), "--results", str(out), "--file", str(filled)]) == 0
    doc = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert doc["score"] == results["score"] - 3
    oral = next(d for d in doc["extra_data"]["deductions"] if d["id"] == "oral_checkoff")
    assert oral["evidence"][0]["message"].endswith(": not")
    assert doc["extra_data"]["oral_checkoff"]["by"] == "TA Kim"


def test_record_needs_a_deduction_and_rejects_nonsense(tmp_path, capsys):
    out, sub, _ = graded_dir(tmp_path)
    assert main(["checkoff", "record", str(sub), "--results", str(out)]) == 2
    assert main(["checkoff", "record", str(sub), "--results", str(out), "--deduct", "99"]) == 2
    bad = tmp_path / "bad.yaml"
    bad.write_text("deduct: lots\n")
    assert main(["checkoff", "record", str(sub), "--results", str(out), "--file", str(bad)]) == 2
    assert not (out / "checkoff.yaml").exists()


def test_regrade_keeps_the_recorded_checkoff(tmp_path):
    out, sub, results = graded_dir(tmp_path)
    assert main(["checkoff", "record", str(sub), "--results", str(out), "--deduct", "2"]) == 0
    fresh, _ = build("reference")  # what a regrade builds before writing results.json
    again = apply_recorded(fresh, out)
    assert again["score"] == fresh["score"] - 2
    assert any(d["id"] == "oral_checkoff" for d in again["extra_data"]["deductions"])


def test_a_checkoff_for_another_version_is_not_applied():
    results, _ = build("reference")
    rec = validate({"deduct": 2, "submission_sha256": "f" * 64})
    out = apply_checkoff(results, rec)
    assert out["score"] == results["score"]
    assert any("another version" in r["why"] for r in out["extra_data"]["review"])


def test_score_never_goes_below_zero():
    results, _ = build("skeleton")
    out = apply_checkoff(results, validate({"deduct": 4}))
    assert out["score"] == 0.0
