"""rgb_to_hsv, colour labels and the pink bonus, on real numpy scenes and probe values."""

from __future__ import annotations

import colorsys
import math

import numpy as np
import pytest
from test_checks_planes import context, cylinder_marker, delete_all, frame_run, scene

from grader.checks.cylinders import RecordingMatches
from grader.checks.labeling import (
    HSV_ARRAYS,
    HSV_DEFAULTS,
    HSV_MATRIX,
    HSV_SCALAR,
    LABEL_DEFAULTS,
    PINK_DEFAULTS,
    LabelledMatch,
    LabelMeasurement,
    PinkMeasurement,
    color_labels,
    hsv_probe_colors,
    hsv_probes,
    hsv_verdict,
    label_verdict,
    measure_hsv,
    measure_labels,
    measure_pink,
    pink,
    pink_verdict,
    rgb_to_hsv,
)
from grader.checks.matching import Detection, color_of_rgb, name_color, read_label
from grader.evidence import MarkerData, ProbeResult, StudentError

HSV_PARAMS = {"samples": 1000, "hue_tolerance_deg": 0.5, "sv_tolerance": 0.005}
LABEL_PARAMS = {"match_distance": 0.10, "accuracy_for_full": 0.9}
PINK_PARAMS = {"fraction": 0.70, "match_distance": 0.10}
COLORS = {
    "red": (1.0, 0.0, 0.0, 1.0),
    "green": (0.0, 1.0, 0.0, 1.0),
    "blue": (0.0, 0.0, 1.0, 1.0),
    "pink": (1.0, 0.4, 0.7, 1.0),
}


def skeleton_rgb_to_hsv(r, g, b):
    """The skeleton's own implementation, verbatim in behaviour."""
    mx, mn = max(r, g, b), min(r, g, b)
    df = mx - mn
    if mx == mn:
        h = 0
    elif mx == r:
        h = (60 * ((g - b) / df) + 360) % 360
    elif mx == g:
        h = (60 * ((b - r) / df) + 120) % 360
    else:
        h = (60 * ((r - g) / df) + 240) % 360
    return h, 0 if mx == 0 else df / mx, mx


def _hsv_ctx(value, name: str = HSV_SCALAR, ok: bool = True, error=None, used: bool = True):
    ft = scene()
    probe = ProbeResult(name, "rgb_to_hsv", ok, value, error=error)
    marks = [cylinder_marker(0.1, 1.2)] if used else []
    return context([ft], [frame_run(ft, markers=marks)], probes={name: probe})


def test_a_correct_conversion_the_node_never_uses_earns_nothing() -> None:
    vals = [skeleton_rgb_to_hsv(*c) for c in _colors()]
    res = rgb_to_hsv(_hsv_ctx(vals, used=False), HSV_PARAMS)
    assert res.score == 0.0
    assert "published no cylinder" in res.output


def _colors():
    return hsv_probe_colors(0, 1000)


def test_skeleton_rgb_to_hsv_passes() -> None:
    vals = [skeleton_rgb_to_hsv(*c) for c in _colors()]
    res = rgb_to_hsv(_hsv_ctx(vals), HSV_PARAMS)
    assert res.score == 1.0
    assert "the skeleton's" in res.interpretations[0]["read_as"]


def test_hue_in_unit_range_is_scaled_by_360() -> None:
    vals = [colorsys.rgb_to_hsv(*c) for c in _colors()]
    res = rgb_to_hsv(_hsv_ctx(vals), HSV_PARAMS)
    assert res.score == 1.0
    assert "scaled by 360" in res.output


def test_opencv_180_and_255_is_read() -> None:
    vals = []
    for c in _colors():
        h, s, v = colorsys.rgb_to_hsv(*c)
        vals.append(
            np.array([round(h * 180) % 180, round(s * 255), round(v * 255)], dtype=np.uint8)
        )
    res = rgb_to_hsv(_hsv_ctx(vals), HSV_PARAMS)
    assert res.score == 1.0
    assert "OpenCV" in res.output


def test_vectorized_variants() -> None:
    rgb = _colors()
    hsv = np.array([skeleton_rgb_to_hsv(*c) for c in rgb], dtype=float)
    assert rgb_to_hsv(_hsv_ctx(hsv, HSV_MATRIX), HSV_PARAMS).score == 1.0
    res = rgb_to_hsv(_hsv_ctx((hsv[:, 0], hsv[:, 1], hsv[:, 2]), HSV_ARRAYS), HSV_PARAMS)
    assert res.score == 1.0 and "three arrays" in res.output


def test_wrong_green_branch_fails_with_worst_examples() -> None:
    def buggy(r, g, b):
        h, s, v = skeleton_rgb_to_hsv(r, g, b)
        if g == max(r, g, b) and r != g:
            h = (h - 120) % 360  # forgot the +120 offset
        return h, s, v

    res = rgb_to_hsv(_hsv_ctx([buggy(*c) for c in _colors()]), HSV_PARAMS)
    assert res.score == 0.0
    assert "Worst disagreements" in res.output
    assert len(res.details["worst"]) == 5


def test_grey_hue_is_free_even_nan() -> None:
    vals = []
    for c in _colors():
        h, s, v = skeleton_rgb_to_hsv(*c)
        vals.append((float("nan") if s == 0 else h, s, v))
    assert rgb_to_hsv(_hsv_ctx(vals), HSV_PARAMS).score == 1.0


def test_probe_error_goes_to_review() -> None:
    err = StudentError(
        "exception",
        "TypeError: rgb_to_hsv() missing 2 required positional arguments",
        "node.py",
        40,
    )
    res = rgb_to_hsv(_hsv_ctx(None, ok=False, error=err), HSV_PARAMS)
    assert res.score == 0.0 and res.review
    assert "node.py:40" in res.output


def test_hsv_probes_shape() -> None:
    specs = hsv_probes(1, 1000)
    assert [s.name for s in specs][0] == HSV_SCALAR
    assert len(specs[0].calls) == 1000 and len(specs[0].calls[0]) == 3
    assert specs[3].args[0].shape == (1000, 3)
    assert np.array_equal(hsv_probe_colors(1, 1000), hsv_probe_colors(1, 1000))


# ----------------------------------------------------------------------------- label reading


def test_name_color_reads_names_inside_strings() -> None:
    assert name_color("cyl_red_0") == ("red", None)
    assert name_color("RedCylinder")[0] == "red"
    assert name_color("GREEN")[0] == "green"
    assert name_color("b")[0] == "blue"
    assert name_color("cylinder_detected_3") == (
        None,
        None,
    )  # 'red' inside 'detected' is not a name
    assert name_color("magenta")[0] is None and name_color("magenta")[1]
    assert name_color("red_or_green")[0] is None


def test_color_of_rgb() -> None:
    assert color_of_rgb((1.0, 0.0, 0.0))[0] == "red"
    assert color_of_rgb((0.0, 255.0, 0.0))[0] == "green"
    assert color_of_rgb((0.1, 0.2, 0.9))[0] == "blue"
    assert color_of_rgb((1.0, 0.4, 0.7))[0] == "pink"
    assert color_of_rgb((1.0, 0.0, 1.0))[0] is None  # magenta: not read
    label, _how, confident = color_of_rgb((0.8, 0.64, 0.68))  # a measured washed-out red
    assert not confident


def _label_frames(
    labeller, cyls=(("red", -0.3, 1.0), ("green", 0.3, 1.4), ("blue", 0.0, 1.8)), n=2
):
    frames = [scene(list(cyls), seed=i, index=i) for i in range(n)]
    runs = []
    for ft in frames:
        ms = [delete_all()]
        for i, c in enumerate(ft.truth.cylinders):
            ms.extend(labeller(i, c))
        runs.append(frame_run(ft, markers=ms))
    return context(frames, runs)


def test_labels_from_ns() -> None:
    ctx = _label_frames(
        lambda i, c: [
            cylinder_marker(
                c.center[0], c.center[2], ns=f"cyl_{c.color}_{i}", mid=i, color=(0.5, 0.5, 0.5, 1)
            )
        ]
    )
    res = color_labels(ctx, LABEL_PARAMS)
    assert res.score == pytest.approx(2.0)
    assert "ns" in res.output


def test_labels_from_text() -> None:
    ctx = _label_frames(
        lambda i, c: [
            cylinder_marker(
                c.center[0], c.center[2], mid=i, text=c.color.upper(), color=(0.5, 0.5, 0.5, 1)
            )
        ]
    )
    res = color_labels(ctx, LABEL_PARAMS)
    assert res.score == pytest.approx(2.0)
    assert res.details["labels"][0]["source"] == "text"


def test_labels_from_a_text_marker() -> None:
    def lab(i, c):
        x, z = c.center[0], c.center[2]
        text = MarkerData(
            "viz/labels",
            "labels",
            100 + i,
            9,
            0,
            "",
            (x + 0.02, -0.3, z),
            (0, 0, 0, 1),
            (0, 0, 0.1),
            (1, 1, 1, 1),
            f"{c.color} cylinder",
        )
        return [cylinder_marker(x, z, mid=i, color=(0.5, 0.5, 0.5, 1)), text]

    res = color_labels(_label_frames(lab), LABEL_PARAMS)
    assert res.score == pytest.approx(2.0)
    assert res.details["labels"][0]["source"] == "text-marker"


def test_labels_from_marker_colour_and_partial_credit() -> None:
    def lab(i, c):
        # Blue is labelled green: 2 of 3 right.
        color = COLORS["green"] if c.color == "blue" else COLORS[c.color]
        return [cylinder_marker(c.center[0], c.center[2], mid=i, color=color)]

    res = color_labels(_label_frames(lab), LABEL_PARAMS)
    assert res.score == pytest.approx(2.0 * (2 / 3) / 0.9, abs=1e-3)
    assert "the blue cylinder labelled green" in res.output
    assert res.details["labels"][0]["source"] == "colour"


def test_label_is_judged_even_when_the_centre_is_off() -> None:
    # 8 cm off: no detection credit, but the label is still checked (not charged twice).
    ctx = _label_frames(
        lambda i, c: [
            cylinder_marker(c.center[0] + 0.08, c.center[2], mid=i, color=COLORS[c.color])
        ]
    )
    assert color_labels(ctx, LABEL_PARAMS).score == pytest.approx(2.0)


def test_magenta_goes_to_review() -> None:
    ctx = _label_frames(
        lambda i, c: [
            cylinder_marker(
                c.center[0], c.center[2], mid=i, color=(1.0, 0.0, 1.0, 1.0), ns="magenta"
            )
        ],
        cyls=(("red", -0.3, 1.0),),
    )
    res = color_labels(ctx, LABEL_PARAMS)
    assert res.score == 0.0
    assert res.review and "favour" in res.review[0]["why"]


def test_read_label_order_prefers_ns_over_colour() -> None:
    m = cylinder_marker(0.0, 1.0, ns="blue_cyl", color=COLORS["red"])
    assert read_label(m, [])[:2] == ("blue", "ns")


def test_no_detections_no_labels() -> None:
    ctx = _label_frames(lambda i, c: [])
    res = color_labels(ctx, LABEL_PARAMS)
    assert res.score == 0.0 and "no label could be checked" in res.output


# ----------------------------------------------------------------------------- pink


def _pink_ctx(pink_frames: int, n: int = 4):
    frames = [scene([("red", -0.3, 1.0), ("pink", 0.3, 1.3)], seed=i, index=i) for i in range(n)]
    runs = []
    for k, ft in enumerate(frames):
        ms = [delete_all()]
        for i, c in enumerate(ft.truth.cylinders):
            label = c.color if (c.color != "pink" or k < pink_frames) else "red"
            ms.append(cylinder_marker(c.center[0], c.center[2], mid=i, color=COLORS[label]))
        runs.append(frame_run(ft, markers=ms))
    return context(frames, runs)


def test_pink_bonus_earned_and_not() -> None:
    assert pink(_pink_ctx(3), PINK_PARAMS).score == 1.0  # 75% >= 70%
    res = pink(_pink_ctx(2), PINK_PARAMS)
    assert res.score == 0.0 and "red ×2" in res.output


def test_pink_never_detected() -> None:
    frames = [scene([("pink", 0.3, 1.3)], seed=0)]
    res = pink(context(frames, [frame_run(frames[0])]), PINK_PARAMS)
    assert res.score == 0.0 and "never detected" in res.output


def test_pink_absent_goes_to_review() -> None:
    frames = [scene([("red", 0.3, 1.3)], seed=0)]
    res = pink(context(frames, [frame_run(frames[0])]), PINK_PARAMS)
    assert res.score == 0.0 and res.review


def test_checks_are_deterministic() -> None:
    a = color_labels(_pink_ctx(3), LABEL_PARAMS)
    b = color_labels(_pink_ctx(3), LABEL_PARAMS)
    assert a.output == b.output and a.score == b.score
    assert not math.isnan(a.score)


@pytest.mark.parametrize(
    "check_id", ["plane_removal", "cylinder_f1", "rgb_to_hsv", "color_labels", "pink"]
)
def test_every_check_scores_zero_when_the_node_never_imported(check_id) -> None:
    import json

    import grader.checks.cylinders  # noqa: F401  (registers)
    import grader.checks.labeling  # noqa: F401
    import grader.checks.planes  # noqa: F401
    from grader.checks.base import REGISTRY, CheckContext
    from grader.evidence import RunEvidence
    from grader.recordings.decoded import RecordingTruth

    err = StudentError("exception", "SyntaxError: invalid syntax", "src/pkg/node.py", 12)
    ctx = CheckContext(
        run=RunEvidence(imported=False, import_error=err),
        truths={"rec": RecordingTruth("rec", "", [scene()])},
    )
    res = REGISTRY[check_id](ctx, {})
    assert res.score == 0.0 and res.id == check_id
    assert "never ran" in res.output and "src/pkg/node.py:12" in res.output
    json.dumps(res.details)


@pytest.mark.parametrize(
    "check_id", ["plane_removal", "cylinder_f1", "rgb_to_hsv", "color_labels", "pink"]
)
def test_every_check_survives_empty_evidence(check_id) -> None:
    import grader.checks.cylinders  # noqa: F401
    import grader.checks.planes  # noqa: F401
    from grader.checks.base import REGISTRY, CheckContext
    from grader.evidence import RunEvidence

    res = REGISTRY[check_id](
        CheckContext(run=RunEvidence(imported=True, constructed=True), truths={}), {}
    )
    assert res.score == 0.0
    assert res.output


def test_seed_mismatch_is_flagged_as_a_grader_fault() -> None:
    vals = [skeleton_rgb_to_hsv(*c) for c in hsv_probe_colors(999, 1000)]
    res = rgb_to_hsv(_hsv_ctx(vals), HSV_PARAMS)
    assert res.score == 0.0
    assert any("seed" in r["why"] for r in res.review)


def test_washed_out_marker_colour_is_reviewed_but_a_clear_wrong_label_is_not() -> None:
    measured_red = (0.80, 0.64, 0.69, 1.0)  # H ~340, S 0.2: the real red cylinder's mean colour
    ctx = _label_frames(
        lambda i, c: [cylinder_marker(c.center[0], c.center[2], mid=i, color=measured_red)],
        cyls=(("red", -0.3, 1.0),),
    )
    res = color_labels(ctx, LABEL_PARAMS)
    assert res.score == 0.0 and res.review
    ctx = _label_frames(
        lambda i, c: [cylinder_marker(c.center[0], c.center[2], mid=i, color=COLORS["blue"])],
        cyls=(("red", -0.3, 1.0),),
    )
    res = color_labels(ctx, LABEL_PARAMS)
    assert res.score == 0.0 and not res.review


@pytest.mark.parametrize("grey", [(0.5, 0.5, 0.5, 1.0), (1.0, 1.0, 1.0, 1.0), (0.0, 0.0, 0.0, 1.0)])
def test_grey_white_or_black_marker_is_a_confident_no_colour(grey) -> None:
    # A node that does not attempt pink gives the pink cylinder a neutral marker and no text:
    # it is not pink, and there is nothing for a TA to decide.
    label, how, confident = color_of_rgb(grey[:3])
    assert label is None and confident and "names no colour" in how
    assert read_label(cylinder_marker(0.3, 1.3, color=grey), [])[3] is False

    def lab(i, c):
        return [cylinder_marker(c.center[0], c.center[2], mid=i,
                                color=grey if c.color == "pink" else COLORS[c.color])]

    ctx = _label_frames(lab, cyls=(("red", -0.3, 1.0), ("pink", 0.3, 1.3)), n=4)
    res = pink(ctx, PINK_PARAMS)
    assert res.score == 0.0 and not res.review, res.review
    res = color_labels(ctx, LABEL_PARAMS)
    assert not res.review, res.review
    assert res.score == pytest.approx(2.0)  # the pink cylinder is the bonus's to judge


def test_grey_marker_with_a_doubtful_text_is_still_reviewed() -> None:
    # The marker's colour names nothing, but its text names two colours: a TA decides.
    m = cylinder_marker(0.3, 1.3, color=(0.5, 0.5, 0.5, 1.0), text="red or blue")
    label, source, note, ambiguous = read_label(m, [])
    assert (label, source, ambiguous) == (None, "none", True)
    assert "names blue, red" in note
    plain = cylinder_marker(0.3, 1.3, color=(0.5, 0.5, 0.5, 1.0), text="cyl_3")
    assert read_label(plain, [])[3] is False


# ----------------------------------------------------------------------------- measure, verdict


def test_measure_labels_counts_the_right_and_wrong_labels() -> None:
    def lab(i, c):
        color = COLORS["green"] if c.color == "blue" else COLORS[c.color]  # blue read as green
        return [cylinder_marker(c.center[0], c.center[2], mid=i, color=color)]

    m = measure_labels(_label_frames(lab), {**LABEL_DEFAULTS, **LABEL_PARAMS})
    assert (len(m.matches), m.correct, m.doubtful_wrong) == (6, 4, [])
    wrong = [lm for lm in m.matches if not lm.correct]
    assert [(lm.frame, lm.truth, lm.detection.label) for lm in wrong] == [
        (0, "blue", "green"),
        (1, "blue", "green"),
    ]
    v = label_verdict(m, {**LABEL_DEFAULTS, **LABEL_PARAMS})
    assert v.judged and v.score == pytest.approx(round(2.0 * (4 / 6) / 0.9, 4))
    assert v.favourable is None
    assert label_verdict(m, {**LABEL_DEFAULTS, "accuracy_for_full": 0.6}).score == 2.0


def _labelled(truths: list[str], labels: list[str | None], ambiguous: bool = False):
    dets = [
        Detection(0.0, 0.0, 1.0, 0.055, "viz/detections", "", i, "", (1.0, 0.0, 0.0, 1.0),
                  label=lb, ambiguous=ambiguous)
        for i, lb in enumerate(labels)
    ]
    return LabelMeasurement(
        recordings=[RecordingMatches("rec", "viz/detections")],
        matches=[LabelledMatch("rec", i, t, d) for i, (t, d) in enumerate(zip(truths, dets, strict=True))],
    )


def test_label_verdict_reads_doubtful_wrong_labels_in_the_students_favour() -> None:
    p = {**LABEL_DEFAULTS, "points": 2.0}
    doubtful = _labelled(["red", "red"], ["red", None], ambiguous=True)
    v = label_verdict(doubtful, p)
    assert v.score == pytest.approx(round(2.0 * 0.5 / 0.9, 4)) and v.favourable == 2.0
    sure = _labelled(["red", "red"], ["red", None])
    assert label_verdict(sure, p).favourable is None
    # Already full marks: reading the doubtful label the other way changes nothing.
    full = _labelled(["red"] * 10, ["red"] * 9 + [None], ambiguous=True)
    assert label_verdict(full, p).score == 2.0 and label_verdict(full, p).favourable is None
    for m in (LabelMeasurement("The node never ran."), LabelMeasurement(),
              _labelled([], [])):
        v = label_verdict(m, p)
        assert (v.score, v.max_score, v.judged) == (0.0, 2.0, False)


def test_measure_pink_counts_frames_matches_and_other_labels() -> None:
    m = measure_pink(_pink_ctx(2), {**PINK_DEFAULTS, **PINK_PARAMS})
    assert (m.frames_with_pink, len(m.matches), m.labelled) == (4, 4, 2)
    assert m.others == {"red": 2} and m.doubtful == [] and m.failed_frames == 0
    v = pink_verdict(m, {**PINK_DEFAULTS, **PINK_PARAMS})
    assert (v.score, v.earned) == (0.0, False)
    assert pink_verdict(m, {**PINK_DEFAULTS, "fraction": 0.5}).earned  # 50% >= 50%
    m3 = measure_pink(_pink_ctx(3), {**PINK_DEFAULTS, **PINK_PARAMS})
    v3 = pink_verdict(m3, {**PINK_DEFAULTS, **PINK_PARAMS, "points": 2})
    assert (v3.score, v3.max_score, v3.earned) == (2.0, 2.0, True)


def test_pink_verdict_without_a_match_is_no_bonus() -> None:
    frames = [scene([("pink", 0.3, 1.3)], seed=0)]
    unseen = measure_pink(context(frames, [frame_run(frames[0])]), PINK_DEFAULTS)
    assert (unseen.frames_with_pink, unseen.matches) == (1, [])
    for m in (unseen, PinkMeasurement("The node never ran."), PinkMeasurement()):
        v = pink_verdict(m, PINK_DEFAULTS)
        assert (v.score, v.max_score, v.earned) == (0.0, 1.0, False)


def _hsv_measured(vals, name: str = HSV_SCALAR, **kw):
    return measure_hsv(_hsv_ctx(vals, name, **kw), {**HSV_DEFAULTS, **HSV_PARAMS})


def test_measure_hsv_keeps_the_probe_that_agrees_most() -> None:
    rgb = _colors()
    good = np.array([skeleton_rgb_to_hsv(*c) for c in rgb], dtype=float)
    half = good.copy()
    half[::2, 2] += 0.5  # V off on every other colour
    ctx = _hsv_ctx(half.tolist())
    ctx.run.probes[HSV_MATRIX] = ProbeResult(HSV_MATRIX, "rgb_to_hsv", True, good)
    ctx.run.probes[HSV_ARRAYS] = ProbeResult(HSV_ARRAYS, "rgb_to_hsv", True, [1.0, 2.0])
    m = measure_hsv(ctx, {**HSV_DEFAULTS, **HSV_PARAMS})
    assert m.samples == 1000 and m.used
    assert m.best is not None and m.best.probe == HSV_MATRIX
    assert m.best.agreement.fraction == 1.0
    assert m.tried == [
        f"{HSV_ARRAYS} (rgb_to_hsv): returned something that is not 1000 (h, s, v) triples"
    ]
    v = hsv_verdict(m, {**HSV_DEFAULTS, **HSV_PARAMS})
    assert (v.score, v.agrees, v.seed_fault, v.scaled_255) == (1.0, True, False, False)
    ctx.run.probes.pop(HSV_MATRIX)
    m = measure_hsv(ctx, {**HSV_DEFAULTS, **HSV_PARAMS})
    assert m.best.probe == HSV_SCALAR and m.best.agreement.fraction == 0.5
    assert hsv_verdict(m, {**HSV_DEFAULTS, "agree_fraction": 0.5}).score == 1.0
    assert hsv_verdict(m, HSV_DEFAULTS).score == 0.0


def test_hsv_verdict_needs_the_node_to_label_with_it() -> None:
    vals = [skeleton_rgb_to_hsv(*c) for c in _colors()]
    m = _hsv_measured(vals, used=False)
    assert not m.used and m.best.agreement.fraction == 1.0
    v = hsv_verdict(m, HSV_DEFAULTS)
    assert (v.score, v.max_score, v.agrees) == (0.0, 1.0, True)
    v = hsv_verdict(_hsv_measured(vals), {**HSV_DEFAULTS, "points": 2})
    assert (v.score, v.max_score) == (2.0, 2.0)


def test_hsv_verdict_names_input_in_0_255_and_a_seed_mismatch() -> None:
    # Written for 0-255 input: V is 255 times too small (H and S are right).
    scaled = [(h, s, v / 255.0) for h, s, v in (skeleton_rgb_to_hsv(*c) for c in _colors())]
    v = hsv_verdict(_hsv_measured(scaled), HSV_DEFAULTS)
    assert not v.agrees and v.scaled_255 and not v.seed_fault
    other_seed = [skeleton_rgb_to_hsv(*c) for c in hsv_probe_colors(999, 1000)]
    m = _hsv_measured(other_seed)
    assert m.best.agreement.agree[:18].all() and m.best.seeded_fraction() < 0.5
    v = hsv_verdict(m, HSV_DEFAULTS)
    assert v.seed_fault and not v.scaled_255 and v.score == 0.0


def test_hsv_verdict_without_a_readable_probe_is_zero() -> None:
    m = _hsv_measured(None, ok=False)
    assert m.best is None and m.tried == ["rgb_to_hsv (rgb_to_hsv): failed"]
    v = hsv_verdict(m, HSV_DEFAULTS)
    assert (v.score, v.max_score, v.agrees) == (0.0, 1.0, False)
