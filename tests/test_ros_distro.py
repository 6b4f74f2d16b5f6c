"""The rubric's ``ros`` distro: the stand-in's setters follow it and time themselves."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from sandbox_helpers import make_job

from grader.checks.timing import ros_time
from grader.rubric import RubricError, load_rubric
from grader.sandbox.runner import run_job

REPO = Path(__file__).resolve().parents[1]


def _rubric(tmp: Path, **top) -> Path:
    doc = yaml.safe_load((REPO / "rubrics" / "assignment1.yaml").read_text())
    doc.update(top)
    doc["scan_rules"] = str(REPO / "rubrics" / doc["scan_rules"])
    doc["questions"] = str(REPO / "rubrics" / doc["questions"])
    path = tmp / "rubric.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_rubric_ros_defaults_to_humble_and_reads_jazzy(tmp_path: Path) -> None:
    assert load_rubric().ros == "humble"
    assert load_rubric(_rubric(tmp_path, ros="jazzy")).ros == "jazzy"
    with pytest.raises(RubricError, match="ros"):
        load_rubric(_rubric(tmp_path, ros="noetic"))


def _run(tmp: Path, ros: str):
    ev = run_job(make_job(tmp, "bytes_publisher_node", frames=2, ros_distro=ros))
    frames = ev.recordings["rec"].frames
    assert len(frames) == 2 and all(f.ok for f in frames), [f.error for f in frames]
    return frames


def test_setters_follow_the_distro_and_count_humbles_checks(tmp_path: Path) -> None:
    humble = _run(tmp_path / "h", "humble")
    jazzy = _run(tmp_path / "j", "jazzy")
    assert all("[INFO] checked" in f.logs for f in humble)
    assert all("[INFO] unchecked" in f.logs for f in jazzy)
    # Humble checks each of the 640,000 bytes (and the 3 PointFields) in Python: counted, to be
    # charged at the rubric's rate; Jazzy stores them without a look.
    assert [f.checked for f in humble] == [640_003, 640_003]
    assert [f.checked for f in jazzy] == [0, 0]
    assert all(0 < f.ros_seconds["setters"] <= f.seconds for f in humble)
    assert all(f.ros_seconds.get("publish", 0) > 0 for f in humble + jazzy)


def test_lag_output_names_the_stand_in_share_and_the_fix() -> None:
    lines, details = ros_time([2.0, 2.2, 2.1], [{"setters": 1.5, "publish": 0.1}] * 3, "humble")
    assert "1600 ms (76%)" in lines[-1] and "ROS 2 Humble" in lines[-1]
    assert "array.array('B')" in lines[0] and "point_cloud2.create_cloud" in lines[0]
    assert details["distro"] == "humble" and details["seconds"]["setters"] == 1.5
    quiet, _ = ros_time([0.2, 0.2], [{"publish": 0.001}] * 2, "jazzy")
    assert len(quiet) == 1 and "Jazzy" in quiet[0]  # no fix line for a small share


def test_lag_output_says_what_was_modelled_on_the_nominal_footing() -> None:
    # 0.3 s measured here at twice the nominal machine's time, plus 0.9 s charged for 15 MB
    # at 60 ns an element: 1.05 s a frame on the nominal machine, 0.9 of it in the setters.
    lines, details = ros_time([0.3, 0.3], [{"setters": 0.02}] * 2, "humble",
                              modelled=[0.9, 0.9], stretch=2.0, checked=15e6, rate=60e-9)
    assert lines[0].startswith("Modelled: 15.0 MB a frame") and "60 ns" in lines[0]
    assert "900 ms" in lines[0]
    assert lines[1].startswith("Fix: assign an array.array('B')")
    assert "910 ms (87%)" in lines[2] and "nominal machine" in lines[2]
    assert details["modelled"] == {"elements": 15_000_000, "rate_ns": 60.0, "median": 0.9}
