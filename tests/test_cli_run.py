"""``grader run`` through the real CLI: the skeleton, the reference, arguments, repeatability."""

from __future__ import annotations

import zipfile

import pytest
from graderun import REFERENCE, SKELETON, bags, grader, results, scores, small_rubric, strip_timing


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    return tmp, small_rubric(tmp), bags(tmp, ["rgbd_bag_0", "rgbd_bag_2", "stress_wall"])


def test_unmodified_skeleton_scores_zero(setup):
    tmp, rubric, bagdir = setup
    out = tmp / "skel"
    p = grader("run", str(SKELETON), "--out", str(out), "--rubric", str(rubric), "--bags", str(bagdir))
    assert p.returncode == 0, p.stderr
    doc = results(out)
    assert doc["score"] == 0.0
    assert all(s == 0.0 for s in scores(doc).values())
    assert doc["extra_data"]["grader_fault"] is False
    assert doc["extra_data"]["graded_file"] == "cylinder_node.py"
    assert len(doc["extra_data"]["submission_sha256"]) == 64
    assert "processed" in doc["output"]
    # No work, no lag point however slow the machine: the reference is not timed for it.
    assert doc["extra_data"]["reference"] == {"timed": False, "why_not": "no processing to time"}


def test_reference_scores_full_marks_plus_bonus(setup):
    tmp, rubric, bagdir = setup
    out = tmp / "ref"
    p = grader("run", str(REFERENCE), "--out", str(out), "--rubric", str(rubric), "--bags", str(bagdir))
    assert p.returncode == 0, p.stderr
    doc = results(out)
    failed = {t["name"]: t["output"] for t in doc["tests"] if t["status"] != "passed"}
    assert not failed, failed
    assert doc["score"] == 16.0
    assert doc["extra_data"]["deductions"] == []
    # A node that does the work is judged against the reference, timed alike on the same frames.
    ref, lag = doc["extra_data"]["reference"], next(t for t in doc["tests"] if "lag" in t["tags"])
    assert ref == {"timed": True, "why_not": None}
    assert lag["extra_data"]["details"]["reference_durations"]
    assert "Scaled: the reference, timed the same way" in lag["output"]


# Two whole grades of one submission (about 80 s): slow, run in CI with -m slow.
@pytest.mark.slow
def test_same_submission_twice_same_result(setup):
    tmp, rubric, bagdir = setup
    docs = []
    for i in range(2):
        out = tmp / f"again{i}"
        zpath = tmp / "sub.zip"
        with zipfile.ZipFile(zpath, "w") as z:
            z.write(REFERENCE, "ws/src/pkg/pkg/cylinder_node.py")
        p = grader("run", str(zpath), "--out", str(out), "--rubric", str(rubric), "--bags", str(bagdir))
        assert p.returncode == 0, p.stderr
        docs.append(strip_timing(results(out)))
    assert docs[0] == docs[1]


def test_bad_arguments_exit_2(tmp_path):
    assert grader("run", str(tmp_path / "missing.zip")).returncode == 2
    assert grader("run", str(SKELETON), "--rubric", str(tmp_path / "nope.yaml")).returncode == 2
    assert grader("run", str(SKELETON), "--bags", str(tmp_path / "nobags")).returncode == 2
    assert grader("run", str(SKELETON), "--commit", "HEAD").returncode == 2
    assert grader("bogus").returncode == 2


def test_nothing_gradable_is_a_clear_result(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "notes.py").write_text("x = 1\n")
    out = tmp_path / "out"
    p = grader("run", str(tmp_path / "sub"), "--out", str(out))
    assert p.returncode == 0, p.stderr
    doc = results(out)
    assert doc["score"] == 0.0
    assert "Nothing to grade" in doc["output"] and "PointCloud2" in doc["output"]


def test_broken_zip_is_a_student_result_not_a_fault(tmp_path):
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    out = tmp_path / "out"
    p = grader("run", str(bad), "--out", str(out))
    assert p.returncode == 0, p.stderr
    doc = results(out)
    assert doc["extra_data"]["grader_fault"] is False
    assert "could not be opened" in doc["output"]
