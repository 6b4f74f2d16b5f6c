"""Cylinder F1 check: markers matched to truth, weights, bias message, crashes, probes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_checks_planes import context, cylinder_marker, delete_all, frame_run, scene

from grader.checks.cylinders import (
    DEFAULTS,
    PROBE_CENTER,
    CylinderMeasurement,
    RecordingMatches,
    Tally,
    cylinder_f1,
    cylinder_probe_input,
    cylinder_probes,
    cylinder_verdict,
    measure_bias,
    measure_cylinders,
)
from grader.checks.matching import assign, cylinder_detections
from grader.checks.steps import ProbeSummary
from grader.evidence import MarkerData, ProbeResult, StudentError

PARAMS = {
    "min_visible_points": 200,
    "match_distance": 0.10,
    "full_center": 0.03,
    "full_radius": 0.01,
    "half_center": 0.06,
    "half_radius": 0.02,
    "f1_for_full": 0.9,
}
CYLS = [("red", -0.3, 1.0), ("green", 0.3, 1.4)]


def _frames(n: int = 3):
    return [scene(CYLS, seed=i, index=i) for i in range(n)]


def _exact(ft, dx: float = 0.0, dz: float = 0.0, dr: float = 0.0):
    ms = [delete_all()]
    for i, c in enumerate(ft.truth.cylinders):
        ms.append(cylinder_marker(c.center[0] + dx, c.center[2] + dz, c.radius + dr, mid=2000 + i))
    return ms


def test_exact_detections_score_full() -> None:
    frames = _frames()
    res = cylinder_f1(context(frames, [frame_run(ft, markers=_exact(ft)) for ft in frames]), PARAMS)
    assert res.score == pytest.approx(5.0)
    assert res.details["f1"] == pytest.approx(1.0)
    assert "viz/detections" in res.output


def test_no_markers_scores_zero_and_says_so() -> None:
    frames = _frames(2)
    res = cylinder_f1(context(frames, [frame_run(ft) for ft in frames]), PARAMS)
    assert res.score == 0.0
    assert "published no CYLINDER markers" in res.output


def test_half_weight_matches_and_false_positives() -> None:
    frames = _frames(2)
    # 4.5 cm off in x: half credit each (F1 = 0.5 -> 5 * 0.5 / 0.9).
    res = cylinder_f1(
        context(frames, [frame_run(ft, markers=_exact(ft, dx=0.045)) for ft in frames]), PARAMS
    )
    assert res.details["f1"] == pytest.approx(0.5)
    assert res.score == pytest.approx(5 * 0.5 / 0.9, abs=1e-3)
    # Radius 1.5 cm too big: half credit too.
    res = cylinder_f1(
        context(frames, [frame_run(ft, markers=_exact(ft, dr=0.015)) for ft in frames]), PARAMS
    )
    assert res.details["f1"] == pytest.approx(0.5)
    # One extra marker far away per frame: precision 2/3.
    runs = [frame_run(ft, markers=_exact(ft) + [cylinder_marker(0.8, 0.5, mid=9)]) for ft in frames]
    res = cylinder_f1(context(frames, runs), PARAMS)
    assert res.details["precision"] == pytest.approx(2 / 3, abs=1e-3)
    assert res.details["f1"] == pytest.approx(0.8)
    assert "2 false positives" in res.output


def test_markers_before_deleteall_and_deleted_do_not_count() -> None:
    ft = scene(CYLS)
    stale = [cylinder_marker(0.9, 0.4, mid=1), cylinder_marker(-0.9, 0.4, mid=2)]
    removed = MarkerData(
        "viz/detections",
        "cylinders",
        2000,
        3,
        2,
        "",
        (0, 0, 0),
        (0, 0, 0, 1),
        (0, 0, 0),
        (0, 0, 0, 0),
    )
    ms = stale + _exact(ft) + [removed]
    dets, _ = cylinder_detections(ms)
    assert len(dets) == 1
    res = cylinder_f1(context([ft], [frame_run(ft, markers=stale + _exact(ft))]), PARAMS)
    assert res.score == pytest.approx(5.0)


def test_ineligible_truth_is_neither_hit_nor_false_positive() -> None:
    ft = scene(CYLS + [("blue", 0.0, 2.4)])  # centre beyond the box (z > 2.0)
    ms = _exact(ft)
    assert len(ms) == 4
    res = cylinder_f1(context([ft], [frame_run(ft, markers=ms)]), PARAMS)
    assert res.score == pytest.approx(5.0)
    assert res.details["detections"] == 2 and res.details["truth"] == 2


def _toward(frames, off: float):
    """Markers ``off`` toward the camera from every truth centre."""
    runs = []
    for ft in frames:
        ms = [delete_all()]
        for i, c in enumerate(ft.truth.cylinders):
            x, z = c.center[0], c.center[2]
            d = math.hypot(x, z)
            ms.append(cylinder_marker(x - off * x / d, z - off * z / d, c.radius, mid=i))
        runs.append(frame_run(ft, markers=ms))
    return runs


def test_bias_one_radius_toward_the_camera_is_named() -> None:
    frames = _frames(3)
    res = cylinder_f1(context(frames, _toward(frames, 0.055)), PARAMS)  # one radius
    assert "toward the camera" in res.output and "about one radius" in res.output
    assert "5.5 cm" in res.output
    assert res.details["bias"]["bias"] == "one_radius"
    assert res.score == pytest.approx(5 * 0.5 / 0.9, abs=1e-3)


def test_bias_visible_mean_is_named() -> None:
    frames = _frames(3)
    res = cylinder_f1(context(frames, _toward(frames, 2 * 0.055 / math.pi)), PARAMS)
    assert "2r/π" in res.output
    assert res.details["bias"]["bias"] == "visible_mean"


def test_crash_on_some_frames_counts_misses_with_the_error() -> None:
    frames = _frames(4)
    err = StudentError(
        "exception",
        "AttributeError: 'CylinderPipeline' object has no attribute 'prev'",
        "node.py",
        120,
    )
    runs = [frame_run(ft, markers=_exact(ft)) for ft in frames[:2]]
    runs.append(frame_run(frames[2], error=err))
    # frame 3 never ran
    ctx = context(frames, runs)
    res = cylinder_f1(ctx, PARAMS)
    assert res.details["recall"] == pytest.approx(0.5)
    assert res.details["precision"] == pytest.approx(1.0)
    assert "node.py:120" in res.output
    assert "frame 3" in res.output


def test_best_marker_topic_is_read() -> None:
    ft = scene(CYLS)
    good = _exact(ft)
    junk = [
        cylinder_marker(0.5, 0.5, mid=1, topic="debug/all"),
        cylinder_marker(-0.5, 0.6, mid=2, topic="debug/all"),
    ]
    res = cylinder_f1(context([ft], [frame_run(ft, markers=good + junk)]), PARAMS)
    assert res.score == pytest.approx(5.0)
    assert res.details["recordings"]["rec"]["topic"] == "viz/detections"


def test_nan_marker_is_ignored_and_said() -> None:
    ft = scene(CYLS)
    ms = _exact(ft) + [cylinder_marker(float("nan"), 1.0, mid=77)]
    res = cylinder_f1(context([ft], [frame_run(ft, markers=ms)]), PARAMS)
    assert res.score == pytest.approx(5.0)
    assert "NaN" in res.output


def test_no_markers_but_probe_finds_one() -> None:
    ft = scene(CYLS)
    pts, _ = cylinder_probe_input(0)
    c = np.array(PROBE_CENTER)
    probe = ProbeResult(
        "find_single_cylinder",
        "find_single_cylinder",
        True,
        (c, np.array([0.0, 1.0, 0.0]), 0.055, np.ones(len(pts), bool)),
    )
    res = cylinder_f1(
        context([ft], [frame_run(ft)], probes={"find_single_cylinder": probe}), PARAMS
    )
    assert res.score == 0.0
    assert "yet your cylinder method finds a cylinder" in res.output
    assert res.details["probe"]["center_error_xz"] == pytest.approx(0.0, abs=1e-9)


def test_never_constructed() -> None:
    ft = scene(CYLS)
    ctx = context([ft], [])
    ctx.run.constructed = False
    ctx.run.construct_error = StudentError(
        "exception", "TypeError: __init__() missing 1 required positional argument", "node.py", 10
    )
    res = cylinder_f1(ctx, PARAMS)
    assert res.score == 0.0 and "never ran" in res.output and "node.py:10" in res.output


def test_assignment_is_optimal_not_greedy() -> None:
    truth = np.array([[0.0, 1.0], [0.08, 1.0]])
    det = np.array([[0.05, 1.0], [-0.04, 1.0]])
    pairs = assign(truth, det, 0.10)
    assert {(t, d) for t, d, _ in pairs} == {(0, 1), (1, 0)}


def test_cylinder_probes_deterministic() -> None:
    a, b = cylinder_probes(3), cylinder_probes(3)
    assert a[0].name == "find_single_cylinder"
    assert np.array_equal(a[0].args[0], b[0].args[0]) and a[0].args[1].shape == a[0].args[0].shape


def test_details_are_json_and_marker_frames_are_reviewed() -> None:
    import json

    ft = scene(CYLS)
    ms = [delete_all()] + [
        MarkerData(
            "viz/detections",
            "c",
            i,
            3,
            0,
            "base_link",
            (c.center[0], 0.0, c.center[2]),
            (0, 0, 0, 1),
            (0.11, 0.11, 0.4),
            (1, 0, 0, 1),
        )
        for i, c in enumerate(ft.truth.cylinders)
    ]
    res = cylinder_f1(context([ft], [frame_run(ft, markers=ms)]), PARAMS)
    json.dumps(res.details)
    json.dumps(res.interpretations)
    assert res.score == pytest.approx(5.0)
    assert any("base_link" in r["item"] for r in res.review)


def test_recording_without_truth_is_skipped() -> None:
    ft = scene(CYLS)
    ft.truth = None
    res = cylinder_f1(context([ft], [frame_run(ft)]), PARAMS)
    assert res.score == 0.0 and "no truth frames" in res.output and res.review


# ----------------------------------------------------------------------------- measure, verdict


def test_measure_counts_half_weight_matches_and_false_positives() -> None:
    frames = _frames(2)
    runs = [
        frame_run(ft, markers=_exact(ft, dx=0.045) + [cylinder_marker(0.8, 0.5, mid=9)])
        for ft in frames
    ]
    m = measure_cylinders(context(frames, runs), {**DEFAULTS, **PARAMS})
    assert not m.problem and m.published
    (c,) = m.counts
    assert (c.full, c.half, c.zero, c.misses, c.false_positives) == (0, 4, 0, 0, 2)
    assert (m.total.tp, m.total.detections, m.total.truth) == (2.0, 6, 4)
    assert m.total.f1 == pytest.approx(0.4)
    assert m.median_errors == pytest.approx((0.045, 0.0), abs=1e-3)
    v = cylinder_verdict(m, {**DEFAULTS, **PARAMS})
    assert v.judged and v.score == pytest.approx(round(5 * 0.4 / 0.9, 4))


def _tallied(tp: float, detections: int, truth: int) -> CylinderMeasurement:
    return CylinderMeasurement(
        ProbeSummary("", {}, [], []),
        recordings=[RecordingMatches("rec", "viz/detections")],
        total=Tally(tp, detections, truth),
    )


def test_verdict_scales_f1_against_f1_for_full() -> None:
    p = {**DEFAULTS, "points": 5.0}
    assert cylinder_verdict(_tallied(9, 10, 10), p).score == 5.0  # F1 0.9: full
    assert cylinder_verdict(_tallied(4.5, 10, 10), p).score == pytest.approx(2.5)
    assert cylinder_verdict(_tallied(4.5, 10, 10), {**p, "f1_for_full": 0.45}).score == 5.0
    assert cylinder_verdict(_tallied(0, 0, 0), {**p, "f1_for_full": 0.0}).score == 5.0
    assert cylinder_verdict(_tallied(3, 4, 4), {**p, "points": 2}).max_score == 2.0


def test_verdict_is_zero_and_unjudged_without_a_run_or_recordings() -> None:
    ran_not = CylinderMeasurement(ProbeSummary("", {}, [], []), "The node never ran.")
    none = CylinderMeasurement(ProbeSummary("", {}, [], []))
    for m in (ran_not, none):
        v = cylinder_verdict(m, DEFAULTS)
        assert (v.score, v.max_score, v.judged, v.bias_named) == (0.0, 5.0, False, False)


def test_bias_is_measured_and_named_above_its_fraction() -> None:
    frames = _frames(3)
    ctx = context(frames, _toward(frames, 0.055))
    m = measure_cylinders(ctx, {**DEFAULTS, **PARAMS})
    b = m.bias
    assert b.matches == 6 and b.fraction == 1.0 and b.kind == "one_radius"
    assert b.median_toward == pytest.approx(0.055, abs=2e-3)
    assert cylinder_verdict(m, {**DEFAULTS, **PARAMS}).bias_named
    assert not cylinder_verdict(m, {**DEFAULTS, "bias_fraction": 1.01}).bias_named
    assert b.info(False) == {
        "matches": 6,
        "mean_toward_camera": round(b.mean_toward, 4),
        "fraction_toward_camera": 1.0,
    }
    off = 2 * 0.055 / math.pi
    assert measure_bias(
        measure_cylinders(context(frames, _toward(frames, off)), DEFAULTS).recordings[0].frames,
        0.015,
    ).kind == "visible_mean"
    # 1 cm toward the camera is under the 1.5 cm offset: not one match counts.
    near = measure_cylinders(context(frames, _toward(frames, 0.01)), DEFAULTS)
    assert near.bias.fraction == 0.0
    assert not cylinder_verdict(near, DEFAULTS).bias_named
    assert measure_bias([], 0.015).info(True) == {"matches": 0}
