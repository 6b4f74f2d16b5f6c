"""The stand-in's message classes behave as real rclpy's (Jazzy, with Humble's field checks)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from grader.sandbox import engines

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "tests" / "fidelity_msg_profile.py"
STANDIN = ROOT / "grader" / "sandbox" / "ros"

# Differences that are known and why (docs/engines.md lists them too):
KNOWN = [
    # The stand-in's own class attribute naming the ROS type; real classes have none.
    re.compile(r"/constants/_TYPE_NAME$"),
    # rosidl's per-field default constants (Quaternion.W__DEFAULT): no student reads them.
    re.compile(r"/constants/\w+__DEFAULT$"),
    # Marker.ARROW_STRIP is new in Jazzy; the stand-in is Humble's, which has no such type.
    re.compile(r"/visualization_msgs\.msg/Marker/constants/ARROW_STRIP$"),
]

# Skipped on a developer's machine without the [ros] extra; CI installs it, so there a missing
# rclpy fails instead of leaving the fidelity step green with nothing run.
needs_rclpy = pytest.mark.skipif(engines.rclpy_missing() is not None and not os.environ.get("CI"),
                                 reason=f"real rclpy is not installed ({engines.rclpy_missing()}); "
                                        f"{engines.INSTALL_HINT} enables this test")


def _profile(env: dict[str, str]) -> dict[str, Any]:
    base = {k: v for k, v in os.environ.items() if not k.startswith(("ROS_", "PYTHONPATH"))}
    out = subprocess.run([sys.executable, str(PROFILE)], env={**base, **env}, cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout)


def _diff(a: Any, b: Any, path: str = "") -> list[tuple[str, Any, Any]]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append((f"{path}/{k}", a.get(k, "<missing>"), b.get(k, "<missing>")))
            else:
                out += _diff(a[k], b[k], f"{path}/{k}")
        return out
    return [] if a == b else [(path, a, b)]


@needs_rclpy
def test_message_classes_match_real_rclpy_in_humble_mode():
    real = _profile(engines.worker_env("rclpy", "humble", "fidelity-test"))
    standin = _profile({"PYTHONPATH": str(STANDIN), "_ROS_WHEELS_BOOTSTRAP_COMPLETE": "1"})
    assert set(real) == set(standin) and len(real) == 12
    # The profile really ran real rclpy: only Jazzy has this constant.
    assert real["visualization_msgs.msg/Marker"]["constants"].get("ARROW_STRIP") == 12
    diffs = [d for d in _diff(real, standin) if not any(k.search(d[0]) for k in KNOWN)]
    shown = "\n".join(f"{p}: real {r!r} / stand-in {s!r}" for p, r, s in diffs[:40])
    assert not diffs, f"{len(diffs)} differences from real rclpy:\n{shown}"


@needs_rclpy
def test_jazzy_without_check_fields_accepts_what_humble_refuses():
    # Why the rubric's `ros:` matters: Jazzy skips the setters' checks unless asked.
    real = _profile({k: v for k, v in engines.worker_env("rclpy", "jazzy", "t").items()})
    point_x = real["geometry_msgs.msg/Point"]["setters"]["x"]
    assert point_x["str"][0] == "ok"
    humble = _profile(engines.worker_env("rclpy", "humble", "t"))
    assert humble["geometry_msgs.msg/Point"]["setters"]["x"]["str"] == [
        "AssertionError", "The 'x' field must be of type 'float'"]


def test_engine_choice_without_the_extra_says_how_to_install(monkeypatch):
    monkeypatch.setattr(engines, "_RCLPY_DIST", "no-such-ros-distribution")
    with pytest.raises(engines.EngineError, match=re.escape(engines.INSTALL_HINT)):
        engines.check_engine("rclpy")
    assert engines.check_engine("standin") == "standin"
    with pytest.raises(engines.EngineError, match="unknown engine"):
        engines.check_engine("gazebo")


def test_grader_run_with_rclpy_missing_exits_2(monkeypatch, tmp_path, capsys):
    from grader.cli import main

    monkeypatch.setattr(engines, "_RCLPY_DIST", "no-such-ros-distribution")
    rc = main(["run", str(ROOT / "reference" / "cylinder_node.py"), "--engine", "rclpy",
               "--out", str(tmp_path / "out")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--engine rclpy needs ROS 2 Jazzy's rclpy" in err and engines.INSTALL_HINT in err
    assert not (tmp_path / "out" / "results.json").exists()


@needs_rclpy
def test_reference_grades_on_real_rclpy_inside_the_sandbox(tmp_path):
    """One whole grade on real rclpy in the default suite: the stand-in's modules that real rclpy
    loads beside its own (``sensor_msgs_py``) must import there (the fidelity suite is slow)."""
    from graderun import bags, grader, results, small_rubric

    out = tmp_path / "out"
    p = grader("run", str(ROOT / "reference" / "cylinder_node.py"), "--engine", "rclpy",
               "--rubric", str(small_rubric(tmp_path)),
               "--bags", str(bags(tmp_path, ["rgbd_bag_2"])), "--out", str(out))
    assert p.returncode == 0, p.stderr[-3000:]
    doc = results(out)
    assert doc["extra_data"]["engine"]["name"] == "rclpy", doc["extra_data"]["engine"]
    assert "harness_error" not in doc
    lost = {t["name"]: t["output"][:300] for t in doc["tests"]
            if t["score"] < t["max_score"] and "lag" not in t.get("tags", [])}
    assert not lost, lost
