"""``grader check``: public checks only, public recordings only, hints, works without the reference."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from batch_cases.cases import ROOT, sources


def data_root(tmp: Path, timing: bool = False, public: str = "rgbd_bag_0") -> Path:
    """A grader data folder like the student edition's: no reference, a hidden recording named."""
    data = tmp / "data"
    (data / "rubrics" / "assignment1").mkdir(parents=True)
    for f in (ROOT / "rubrics" / "assignment1").iterdir():
        shutil.copy2(f, data / "rubrics" / "assignment1" / f.name)
    doc = yaml.safe_load((ROOT / "rubrics" / "assignment1.yaml").read_text("utf-8"))
    doc["recordings"] = [public, "stress_wall"]
    doc["hidden_recordings"] = ["stress_wall"]
    if not timing:
        doc["timing"] = {}
    (data / "rubrics" / "assignment1.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    (data / "fixtures").mkdir()
    (data / "fixtures" / "recordings").symlink_to(ROOT / "fixtures" / "recordings")
    return data


def check(cwd: Path, *args: str, data: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if data is not None:
        env["GRADER_DATA"] = str(data)
    return subprocess.run([sys.executable, "-m", "grader.cli", "check", *args, "--quick"], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def skeleton_check(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("check")
    data = data_root(tmp)
    work = tmp / "my_ws"
    work.mkdir()
    (work / "cylinder_node.py").write_text(sources()["failing"], "utf-8")
    proc = check(work, data=data)  # PATH defaults to the current folder
    return {"proc": proc, "out": work / "grader-check", "data": data, "tmp": tmp}


def test_self_check_of_the_skeleton(skeleton_check: dict) -> None:
    proc, out = skeleton_check["proc"], skeleton_check["out"]
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = proc.stdout
    assert text.startswith("Self-check of cylinder_node.py")
    for title in ("Data Preprocessing", "Plane Segmentation", "Cylinder Detection",
                  "Semantic Labeling", "ROS Integration"):
        assert f"\n{title}: " in text
    assert "[FAIL] Box filter (0/1)" in text
    assert "Hint: keep the points with box_min" in text
    assert "the real grade runs more checks" in text
    assert "on 1 public recording(s) at 320x180" in text
    doc = json.loads((out / "results.json").read_text("utf-8"))
    assert doc["extra_data"]["grader_fault"] is False
    # Hidden: no hidden recording in the output or the results; the pink bonus (self_check)
    # is shown, and on a recording without the pink cylinder it says there is nothing to judge.
    everything = text + json.dumps(doc)
    assert "stress_wall" not in everything
    assert "\nPink cylinder (bonus): 0 / 1\n" in text
    assert "No recording checked here shows the pink cylinder" in text
    assert "(+1 bonus), on 1 public recording(s) at 320x180" in text
    assert not [r for r in doc["extra_data"]["review"] if r.get("item") == "pink"]
    assert list(doc["extra_data"]["recordings"]) == ["rgbd_bag_0"]
    assert all(t["visibility"] == "visible" for t in doc["tests"])
    assert (out / "report.html").is_file() and not (out / "report-error.txt").exists()


def test_self_check_passes_more_on_the_reference(skeleton_check: dict) -> None:
    tmp = skeleton_check["tmp"]
    sub = tmp / "ref.py"
    sub.write_text(sources()["good"], "utf-8")
    proc = check(tmp, str(sub), "--out", str(tmp / "ref-out"), data=skeleton_check["data"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "[pass] Box filter (1/1)" in proc.stdout
    assert "[pass] Cylinders found where they are, with the right radius (5/5)" in proc.stdout
    ref = json.loads((tmp / "ref-out" / "results.json").read_text())["score"]
    skel = json.loads((skeleton_check["out"] / "results.json").read_text())["score"]
    assert ref > skel


def test_self_check_judges_the_pink_bonus_and_pictures_every_frame(tmp_path: Path) -> None:
    """On the public rgbd_bag_2 the reference earns the pink bonus; the report pictures it all."""
    data = data_root(tmp_path, public="rgbd_bag_2")
    sub = tmp_path / "cylinder_node.py"
    sub.write_text(sources()["good"], "utf-8")
    proc = check(tmp_path, str(sub), data=data)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "[pass] Pink cylinder labelled pink (1/1)" in proc.stdout, proc.stdout
    assert "stress_wall" not in proc.stdout
    out = tmp_path / "grader-check"
    doc = json.loads((out / "results.json").read_text("utf-8"))
    (pink,) = [t for t in doc["tests"] if t["tags"][-1] == "pink"]
    assert pink["visibility"] == "visible" and pink["score"] == 1
    frames = doc["extra_data"]["recordings"]["rgbd_bag_2"]["frames"]
    html = (out / "report.html").read_text("utf-8")
    assert html.count('<img src="data:image/jpeg;base64,') >= frames
    assert f"{frames} frame(s) pictured as your camera saw them" in proc.stdout


def test_self_check_lists_the_frames_that_lost_points(skeleton_check: dict) -> None:
    """The skeleton finds no cylinder: every frame showing one lost points, named by the check."""
    text = skeleton_check["proc"].stdout
    assert "frame(s) pictured as your camera saw them" in text
    assert "lost points (worst first):" in text
    assert "rgbd_bag_0 frame " in text and "missed the green cylinder at x " in text


def test_missing_path_is_a_usage_error(tmp_path: Path) -> None:
    proc = check(tmp_path, str(tmp_path / "nope.py"))
    assert proc.returncode == 2 and "no such file" in proc.stderr


@pytest.mark.slow
def test_self_check_on_the_bundled_recordings_with_timing(tmp_path: Path) -> None:
    data = data_root(tmp_path, timing=True)
    sub = tmp_path / "cylinder_node.py"
    sub.write_text(sources()["good"], "utf-8")
    proc = check(tmp_path, str(sub), data=data)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "No significant lag at 0.5x playback" in proc.stdout
    doc = json.loads((tmp_path / "grader-check" / "results.json").read_text())
    # No reference in this data folder: the plain 0.5x budget, said in the review notes.
    assert any("plain 0.5x budget" in str(r.get("why")) for r in doc["extra_data"]["review"])
