"""``grader truth review`` and ``NAME.truth-fix.yaml``: the page, its flags, and the fix applied."""

from __future__ import annotations

import copy
import json
import re
import shutil
from pathlib import Path

import pytest
from graderun import RECORDINGS, REFERENCE, bags, grader, results, small_rubric

from grader.cli import main
from grader.grade.recordings import load_recording
from grader.recordings import RecordingError
from grader.recordings.scenes import build_scene, poses, render
from grader.recordings.truth import Plane, Truth, load_truth, save_truth
from grader.recordings.truthfix import apply_fix, fix_path_for, load_fix
from grader.recordings.writer import write_rosbag2
from grader.truthreview import colour_doubt

SEED = 20261212
FRAMES = 10


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    """A 10-frame 320x180 copy of the rgbd_bag_2 scene whose sidecar has two planted mistakes.

    Frame 5 lost its first cylinder (the reference missed it in a noisy frame) and frame 2's
    floor is called a wall.
    """
    root = tmp_path_factory.mktemp("review")
    scene = build_scene("rgbd_bag_2", SEED)
    frames = [render(scene, p, i, SEED, step=4) for i, p in enumerate(poses("rgbd_bag_2", FRAMES, SEED))]
    write_rosbag2(root / "ten", (f.message(index=i) for i, f in enumerate(frames)))
    truth = Truth([copy.deepcopy(f.truth) for f in frames])
    truth.frames[5].cylinders.pop(0)
    floor = next(p for p in truth.frames[2].planes if p.kind == "floor")
    truth.frames[2].planes[truth.frames[2].planes.index(floor)] = Plane("wall", floor.coeffs)
    save_truth(truth, root / "ten.truth.json")
    return root / "ten"


def page_of(recording: Path) -> str:
    assert main(["truth", "review", str(recording)]) == 0
    return recording.with_name("ten.truth-review.html").read_text(encoding="utf-8")


def frame_flags(html: str, n: int) -> str:
    part = html.split(f'id="frame-ten-{n}"', 1)[1]
    return part.split('<div class="check">', 1)[0]


def test_review_pictures_every_frame_and_flags_the_mistakes(recording):
    html = page_of(recording)
    assert html.count("<img ") == FRAMES
    assert all(f'id="frame-ten-{i}"' in html for i in range(FRAMES))
    assert "missing here, though the view barely changed" in frame_flags(html, 5)
    assert "appears here" in frame_flags(html, 6)
    assert "wall#" in frame_flags(html, 2) and "level" in frame_flags(html, 2)
    clean = [i for i in (0, 1, 3, 8) if "Nothing flagged" in frame_flags(html, i)]
    assert clean == [0, 1, 3, 8], clean
    for src in re.findall(r'<img src="([^"]+)"', html):
        assert src.startswith("data:image/jpeg;base64,")


def test_review_shows_the_corrected_truth(recording, tmp_path):
    rec = tmp_path / "ten"
    shutil.copytree(recording, rec)
    shutil.copy2(recording.with_name("ten.truth.json"), tmp_path / "ten.truth.json")
    fix = fix_path_for(tmp_path / "ten.truth.json")
    assert fix == tmp_path / "ten.truth-fix.yaml"
    fix.write_text("exclude_frames: [5]\ncylinders:\n  - {frame: all, was: pink, color: red}\n"
                   "note: frame 5 is noisy\n", encoding="utf-8")
    html = page_of(rec)
    assert "Shown corrected by" in html and "frame 5 is noisy" in html
    assert "excluded by the truth fix" in frame_flags(html, 5)
    assert "pink -&gt; red" in html or "pink -> red" in html
    assert " pink r" not in html  # no cylinder is labelled pink on the pictures' captions


def test_fix_changes_truth_as_documented(tmp_path):
    truth = load_truth(RECORDINGS / "rgbd_bag_2.truth.json")
    f = tmp_path / "x.truth-fix.yaml"
    f.write_text("exclude_frames: [1]\ncylinders:\n  - {frame: 0, index: 2, color: green}\n"
                 "  - {frame: [2, 3], was: red, drop: true}\n", encoding="utf-8")
    fixed, done = apply_fix(truth, load_fix(f))
    assert len(fixed.frames) == len(truth.frames) - 1
    assert fixed.frames[0].cylinders[2].color == "green"
    assert truth.frames[0].cylinders[2].color != "green"  # the input is not changed
    assert all(c.color != "red" for fr in fixed.frames[1:] for c in fr.cylinders)
    assert done.excluded_frames == [1] and len(done.dropped) == 2 and len(done.recoloured) == 1


def test_a_correction_that_picks_nothing_is_listed(tmp_path):
    truth = load_truth(RECORDINGS / "rgbd_bag_2.truth.json")
    f = tmp_path / "x.truth-fix.yaml"
    f.write_text("exclude_frames: [99]\ncylinders:\n  - {frame: 0, index: 9, color: red}\n"
                 "  - {frame: all, was: green, drop: true}\n  - {frame: 0, index: 0, drop: true}\n",
                 encoding="utf-8")
    fixed, done = apply_fix(truth, load_fix(f))
    assert done.unmatched == [f"exclude_frames: frame 99 (the recording has {len(truth.frames)})",
                              "cylinders entry 1 picks no cylinder",
                              "cylinders entry 2 picks no cylinder"]  # rgbd_bag_2 has no green
    assert done.dropped == [f"frame 0 cylinder 0 ({truth.frames[0].cylinders[0].color})"]
    assert done.to_dict()["unmatched"] == done.unmatched


@pytest.mark.parametrize("text, why", [
    ("cylinders: [{frame: 1, color: red}]", "index or was"),
    ("cylinders: [{frame: 1, index: 0}]", "color or drop"),
    ("cylinders: [{frame: 1, index: 0, color: purple}]", "colour must be one of"),
    ("exclude_frames: [-1]", "frame number"),
    ("exclude: [1]", "unknown key"),
])
def test_bad_fix_is_refused(tmp_path, text, why):
    f = tmp_path / "x.truth-fix.yaml"
    f.write_text(text, encoding="utf-8")
    with pytest.raises(RecordingError, match=why):
        load_fix(f)


def test_colour_doubts():
    assert colour_doubt("red", [190, 150, 160]) is None  # H ~338, S 0.21: the real red
    assert "reads as pink" in colour_doubt("red", [210, 120, 180])  # S 0.43
    assert colour_doubt("green", [120, 150, 120]) is None
    assert "said blue" in colour_doubt("blue", [120, 150, 120])


def test_a_changed_fix_is_not_served_stale_from_the_parsed_cache(tmp_path):
    b = bags(tmp_path, ["rgbd_bag_0"])
    root = tmp_path / "frames"
    first = load_recording("rgbd_bag_0", b / "rgbd_bag_0", b / "rgbd_bag_0.truth.json",
                           "/oakd/points", root)
    assert first.fix is None and first.truth.frames[0].truth.cylinders[0].color == "green"
    fix = b / "rgbd_bag_0.truth-fix.yaml"
    fix.write_text("cylinders: [{frame: all, was: green, color: blue}]\n", encoding="utf-8")
    second = load_recording("rgbd_bag_0", b / "rgbd_bag_0", b / "rgbd_bag_0.truth.json",
                            "/oakd/points", root)
    assert all(c.color == "blue" for f in second.truth.frames for c in f.truth.cylinders)
    fix.write_text("cylinders: [{frame: all, was: green, drop: true}]\n", encoding="utf-8")
    third = load_recording("rgbd_bag_0", b / "rgbd_bag_0", b / "rgbd_bag_0.truth.json",
                           "/oakd/points", root)
    assert all(not f.truth.cylinders for f in third.truth.frames)
    assert all(int((f.cylinder_index >= 0).sum()) == 0 for f in third.truth.frames)


# Two whole grades, with and without the fix (about 30 s): slow, run in CI.
@pytest.mark.slow
def test_grading_applies_the_fix_and_says_so(tmp_path):
    """The reference labels rgbd_bag_0's cylinder green; a fix saying it is blue costs it."""
    rubric = small_rubric(tmp_path)
    b = bags(tmp_path, ["rgbd_bag_0"])
    (b / "rgbd_bag_0.truth-fix.yaml").write_text(
        "cylinders: [{frame: all, was: green, color: blue}]\nnote: it is blue\n", encoding="utf-8")
    out = tmp_path / "out"
    p = grader("run", str(REFERENCE), "--out", str(out), "--rubric", str(rubric), "--bags", str(b),
               "--no-reference")
    assert p.returncode == 0, p.stderr[-2000:]
    doc = results(out)
    fix = doc["extra_data"]["recordings"]["rgbd_bag_0"]["truth_fix"]
    assert fix["note"] == "it is blue" and fix["recoloured"]
    labels = next(t for t in doc["tests"] if t["extra_data"].get("check") == "color_labels")
    assert float(labels["score"]) == 0.0, json.dumps(labels)[:600]
