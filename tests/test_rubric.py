"""The rubric file loads, adds up, and rejects malformed variants."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from grader.rubric import RubricError, load_rubric, rubric_fingerprint


def test_bundled_rubric_matches_the_assignment():
    r = load_rubric()
    cats = {c.id: c.max_score for c in r.categories}
    assert cats == {
        "preprocessing": 3,
        "plane_segmentation": 3,
        "cylinder_detection": 5,
        "semantic_labeling": 3,
        "ros_integration": 1,
        "pink_bonus": 1,
    }
    assert r.max_score == 15 and r.bonus_score == 1
    banned = r.deduction("banned_libraries")
    assert banned is not None and banned.points == -5
    oral = r.deduction("oral_checkoff")
    assert oral is not None and oral.points is None
    assert r.scan_rules.is_file()
    assert r.limits["submission_seconds"] == 600


def test_public_only_drops_hidden_checks():
    r = load_rubric()
    all_ids = {c.id for c in r.checks()}
    public = {c.id for c in r.checks(public_only=True)}
    assert "pink" in all_ids and "pink" not in public


def _write(tmp_path: Path, doc: dict) -> Path:
    (tmp_path / "x").mkdir(exist_ok=True)
    (tmp_path / "x" / "scan.yaml").write_text("rules: []\n")
    p = tmp_path / "r.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def test_points_must_add_up(tmp_path):
    doc = yaml.safe_load(load_rubric().path.read_text())
    doc["scan_rules"] = "x/scan.yaml"
    doc["categories"]["preprocessing"]["checks"][0]["points"] = 2
    with pytest.raises(RubricError, match="add up"):
        load_rubric(_write(tmp_path, doc))


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(RubricError, match="no such rubric"):
        load_rubric(tmp_path / "nope.yaml")


def test_a_ta_threshold_change_reaches_the_check_params(tmp_path):
    doc = yaml.safe_load(load_rubric().path.read_text())
    doc["scan_rules"] = "x/scan.yaml"
    for chk in doc["categories"]["cylinder_detection"]["checks"]:
        chk["params"]["full_center"] = 0.05
    r = load_rubric(_write(tmp_path, doc))
    spec = next(c for c in r.checks() if c.id == "cylinder_f1")
    assert spec.params["full_center"] == 0.05
    assert rubric_fingerprint(r) != rubric_fingerprint(load_rubric())
