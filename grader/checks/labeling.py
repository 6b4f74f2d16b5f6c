"""Semantic labelling: rgb_to_hsv against colorsys, cylinder colour labels, the pink bonus."""

from __future__ import annotations

import colorsys
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grader.checks.base import CheckContext, CheckResult, register
from grader.checks.common import first_few
from grader.checks.conventions import HsvAgreement, hsv_agreement, hsv_triples, probe_seed
from grader.checks.cylinders import RecordingMatches, match_recordings
from grader.checks.matching import Detection, FrameMatch, run_problem
from grader.checks.steps import Verdict, Words, never_ran, scored
from grader.evidence import ProbeResult, ProbeSpec

CATEGORY = "semantic_labeling"
HSV_NAME = "rgb_to_hsv agrees with colorsys"
LABEL_NAME = "Red, green and blue cylinders labelled correctly"
PINK_NAME = "Pink cylinder labelled pink"
HSV_METHODS = ["rgb_to_hsv", "rgb2hsv", "convert_rgb_to_hsv", "to_hsv", "hsv"]
# Probe names, in the order they are preferred when several agree equally.
HSV_SCALAR, HSV_MODULE, HSV_ARRAYS, HSV_MATRIX, HSV_MATRIX_255 = (
    "rgb_to_hsv",
    "rgb_to_hsv_module",
    "rgb_to_hsv_arrays",
    "rgb_to_hsv_matrix",
    "rgb_to_hsv_matrix_255",
)
# One colour a call as one (3,) array, in [0, 1] or 0-255 (``rgb_to_hsv(rgb)``), on the
# pipeline and on the module functions: a helper that takes one triple reads as written.
HSV_TRIPLE, HSV_TRIPLE_MODULE, HSV_TRIPLE_255, HSV_TRIPLE_255_MODULE = (
    "rgb_to_hsv_triple",
    "rgb_to_hsv_triple_module",
    "rgb_to_hsv_triple_255",
    "rgb_to_hsv_triple_255_module",
)
HSV_PROBES = (HSV_SCALAR, HSV_MODULE, HSV_ARRAYS, HSV_MATRIX, HSV_MATRIX_255, HSV_TRIPLE,
              HSV_TRIPLE_MODULE, HSV_TRIPLE_255, HSV_TRIPLE_255_MODULE)
# How each probe called the function, as the report says it.
HSV_CALLED = {
    HSV_SCALAR: "one colour per call",
    HSV_MODULE: "one colour per call (module function)",
    HSV_ARRAYS: "vectorized, three arrays r, g, b",
    HSV_MATRIX: "vectorized, one (N, 3) array",
    HSV_MATRIX_255: "vectorized, one (N, 3) array of 0–255 values",
    HSV_TRIPLE: "one colour per call as one (3,) array in [0, 1]",
    HSV_TRIPLE_MODULE: "one colour per call as one (3,) array in [0, 1] (module function)",
    HSV_TRIPLE_255: "one colour per call as one (3,) array of 0–255 values",
    HSV_TRIPLE_255_MODULE: "one colour per call as one (3,) array of 0–255 values (module function)",
}
HSV_DEFAULTS: dict[str, Any] = {
    "samples": 1000,
    "hue_tolerance_deg": 0.5,
    "sv_tolerance": 0.005,
    "agree_fraction": 0.99,
}
LABEL_DEFAULTS: dict[str, Any] = {
    "match_distance": 0.10,
    "accuracy_for_full": 0.9,
    "min_visible_points": 200,
}
PINK_DEFAULTS: dict[str, Any] = {
    "fraction": 0.70,
    "match_distance": 0.10,
    "min_visible_points": 200,
}
RGB = ("red", "green", "blue")
N_FIXED = 18  # edge-case colours at the head of every probe, whatever the seed


def hsv_probe_colors(seed: int, samples: int = 1000) -> np.ndarray:
    """The colours sent to rgb_to_hsv: edge cases first, then seeded 8-bit colours.

    Args:
        seed: Seeds the random colours.
        samples: How many colours in all.

    Returns:
        (samples, 3) floats in [0, 1], each a multiple of 1/255 (as decoded from a cloud).
    """
    fixed = np.array(
        [
            [0, 0, 0], [255, 255, 255], [128, 128, 128], [255, 0, 0], [0, 255, 0], [0, 0, 255],
            [255, 255, 0], [0, 255, 255], [255, 0, 255], [255, 128, 0], [200, 10, 60], [60, 200, 10],
            [10, 60, 200], [255, 192, 203], [180, 150, 160], [150, 160, 145], [100, 110, 190], [1, 0, 0],
        ],
        dtype=float,
    )  # fmt: skip
    assert len(fixed) == N_FIXED
    rng = np.random.default_rng(seed)
    rand = rng.integers(0, 256, size=(max(samples - len(fixed), 0), 3)).astype(float)
    return (np.vstack([fixed, rand])[:samples]) / 255.0


def hsv_probes(seed: int, samples: int = 1000) -> list[ProbeSpec]:
    """Probes of rgb_to_hsv: scalar calls (pipeline method and module function), three
    vectorized variants (three arrays; one (N, 3) array in [0, 1]; the same in 0–255, as a
    helper that takes colours straight from the cloud's bytes reads them), and one (3,) array
    a call, in [0, 1] and in 0–255 (pipeline and module function each).

    Args:
        seed: The rubric's seed (the check rebuilds the input from ``CheckContext.seed``).
        samples: ``params.samples``.

    Returns:
        Nine probes; the check reads whichever agrees best.
    """
    rgb = hsv_probe_colors(seed, samples)
    calls = [[float(r), float(g), float(b)] for r, g, b in rgb]
    # Small arrays in calls travel inline (protocol.encode_probe_args), not as a file each.
    triples = [[np.array(c, dtype=np.float64)] for c in calls]
    triples_255 = [[np.array(c, dtype=np.float64) * 255.0] for c in calls]
    return [
        ProbeSpec(HSV_SCALAR, list(HSV_METHODS), target="pipeline", seed=seed, calls=calls),
        ProbeSpec(HSV_MODULE, list(HSV_METHODS), target="module", seed=seed, calls=calls),
        ProbeSpec(
            HSV_ARRAYS,
            list(HSV_METHODS),
            args=[rgb[:, 0].copy(), rgb[:, 1].copy(), rgb[:, 2].copy()],
            target="pipeline",
            seed=seed,
        ),
        ProbeSpec(HSV_MATRIX, list(HSV_METHODS), args=[rgb.copy()], target="pipeline", seed=seed),
        ProbeSpec(HSV_MATRIX_255, list(HSV_METHODS), args=[rgb * 255.0], target="pipeline",
                  seed=seed),
        ProbeSpec(HSV_TRIPLE, list(HSV_METHODS), target="pipeline", seed=seed, calls=triples),
        ProbeSpec(HSV_TRIPLE_MODULE, list(HSV_METHODS), target="module", seed=seed,
                  calls=triples),
        ProbeSpec(HSV_TRIPLE_255, list(HSV_METHODS), target="pipeline", seed=seed,
                  calls=triples_255),
        ProbeSpec(HSV_TRIPLE_255_MODULE, list(HSV_METHODS), target="module", seed=seed,
                  calls=triples_255),
    ]


def colorsys_hsv(rgb: np.ndarray) -> np.ndarray:
    """Python's colorsys HSV with H in degrees."""
    out = np.array([colorsys.rgb_to_hsv(*map(float, c)) for c in rgb]).reshape(-1, 3)
    out[:, 0] *= 360.0
    return out


def _fmt(rgb: np.ndarray) -> str:
    return "(" + ", ".join(f"{c:.3f}" for c in rgb) + ")"


def _worst(
    a: HsvAgreement, rgb: np.ndarray, truth: np.ndarray, got: np.ndarray, k: int = 5
) -> list[dict[str, Any]]:
    bad = np.flatnonzero(~a.agree)
    if len(bad) == 0:
        return []
    err = np.nan_to_num(a.hue_err[bad] / max(a.hue_tol, 1e-9), nan=0.0) + np.nan_to_num(
        np.maximum(a.s_err[bad], a.v_err[bad]) / max(a.sv_tol, 1e-9), nan=1e9
    )
    order = bad[np.argsort(-err, kind="stable")][:k]
    return [
        {
            "rgb": [round(float(x), 4) for x in rgb[i]],
            "expected_hsv": [round(float(x), 4) for x in truth[i]],
            "returned": [None if not np.isfinite(x) else round(float(x), 4) for x in got[i]],
        }
        for i in order
    ]


@dataclass
class HsvReading:
    """The rgb_to_hsv probe that agrees best with colorsys, as read."""

    probe: str  # the probe's name, one of HSV_PROBES
    result: ProbeResult
    got: np.ndarray  # (N, 3) as returned
    agreement: HsvAgreement

    @property
    def found(self) -> str:
        """Where the method was found, as the probe's note says (e.g. "pipeline")."""
        note = self.result.note
        return note.split(" on ", 1)[1].split(";", 1)[0] if " on " in note else ""

    def seeded_fraction(self) -> float:
        """The share of the seeded colours (after the fixed ones) that agree."""
        return float(self.agreement.agree[N_FIXED:].mean())

    def v_as_255_fraction(self, truth: np.ndarray, sv_tol: float) -> float:
        """The share of the colours whose V agrees once multiplied by 255."""
        # A function written for 0–255 input returns V about 255 times too small.
        return float(np.mean(np.abs(self.got[:, 2] * 255.0 - truth[:, 2]) <= sv_tol))


@dataclass
class HsvMeasurement:
    """What rgb_to_hsv measured: each probe's agreement with colorsys, the best kept."""

    samples: int
    problem: str = ""  # why the node never ran; nothing else is measured then
    rgb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    truth: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    tried: list[str] = field(default_factory=list)  # probes that failed or could not be read
    best: HsvReading | None = None
    used: bool = False  # the node published a cylinder (to label with the conversion)


def _read_hsv_probe(pr: ProbeResult, pname: str, n: int, truth: np.ndarray, hue_tol: float,
                    sv_tol: float) -> HsvReading | str:
    """One probe as read, or why it could not be."""
    if not pr.ok:
        why = pr.error.short() if pr.error else pr.note or "failed"
        return f"{pname} ({pr.method or 'rgb_to_hsv'}): {why}"
    got = hsv_triples(pr.value, n)
    if got is None or len(got) != n:
        return f"{pname} ({pr.method}): returned something that is not {n} (h, s, v) triples"
    return HsvReading(pname, pr, got, hsv_agreement(got, truth, hue_tol, sv_tol)[0])


def measure_hsv(ctx: CheckContext, params: dict[str, Any]) -> HsvMeasurement:
    """Compare every rgb_to_hsv probe with colorsys on the seeded colours.

    Args:
        ctx: The run (its rgb_to_hsv probes).
        params: :data:`HSV_DEFAULTS` with the rubric's parameters over them.

    Returns:
        The measurement; the best probe is the first that agrees most.
    """
    n = int(params["samples"])
    problem = run_problem(ctx.run)
    if problem:
        return HsvMeasurement(n, problem)
    rgb = hsv_probe_colors(probe_seed(ctx, params), n)
    m = HsvMeasurement(n, "", rgb, colorsys_hsv(rgb))
    ht, st = float(params["hue_tolerance_deg"]), float(params["sv_tolerance"])
    for pname in HSV_PROBES:
        pr = ctx.run.probes.get(pname)
        if pr is None:
            continue
        read = _read_hsv_probe(pr, pname, n, m.truth, ht, st)
        if isinstance(read, str):
            m.tried.append(read)
        elif m.best is None or read.agreement.fraction > m.best.agreement.fraction:
            m.best = read
    if m.best is not None:
        from grader.checks.ros_integration import cylinder_markers

        m.used = bool(cylinder_markers(ctx))
    return m


@dataclass
class HsvVerdict(Verdict):
    """rgb_to_hsv's verdict."""

    agree_fraction: float  # the share of the colours that must agree
    agrees: bool = False
    seed_fault: bool = False  # the seed-free colours agree, the seeded ones do not
    scaled_255: bool = False  # V agrees once multiplied by 255


def hsv_verdict(m: HsvMeasurement, params: dict[str, Any]) -> HsvVerdict:
    """The point when enough colours agree and the node labels with the conversion.

    Args:
        m: The probes as read against colorsys.
        params: ``points``, ``agree_fraction`` and ``sv_tolerance`` (for the 0–255 reading).

    Returns:
        The point (none when no probe could be read) and what to put before the TA.
    """
    max_score = float(params.get("points", 1.0))
    need = float(params["agree_fraction"])
    if m.best is None:
        return HsvVerdict(0.0, max_score, need)
    ok = m.best.agreement.fraction >= need
    # The skeleton ships a working rgb_to_hsv: the point is for a conversion the node uses to
    # label what it finds, so a node that never publishes a cylinder cannot earn it.
    v = HsvVerdict(max_score if ok and m.used else 0.0, max_score, need, ok)
    if not ok:
        # The fixed colours (seed-free) agree and the seeded ones do not: the probe was most
        # likely built with another seed than this check regenerated. A grader fault.
        v.seed_fault = (
            m.samples > N_FIXED
            and bool(m.best.agreement.agree[:N_FIXED].all())
            and m.best.seeded_fraction() < 0.5
        )
        v.scaled_255 = m.best.v_as_255_fraction(m.truth, float(params["sv_tolerance"])) > need
    return v


def _hsv_measured_words(params: dict[str, Any]) -> str:
    return (
        f"Measured: your rgb_to_hsv called on {int(params['samples'])} seeded colours (components in [0, 1]) against Python's colorsys "
        f"(H in degrees, S and V in [0, 1]); a colour agrees when H is within {float(params['hue_tolerance_deg']):g}° (circularly; any H for a grey) "
        f"and S and V within {float(params['sv_tolerance']):g}. Full marks when at least {float(params['agree_fraction']):.0%} agree."
    )


def hsv_words(m: HsvMeasurement, v: HsvVerdict, worst: list[dict[str, Any]],
              params: dict[str, Any]) -> Words:
    """Write rgb_to_hsv's output, review and interpretation entries.

    Args:
        m: The probes as read against colorsys.
        v: The point and what to put before the TA.
        worst: The worst disagreements (:func:`_worst`'s rows).
        params: The sample count, the tolerances and the share, which the output states.

    Returns:
        The output, the review entries and how the return value was read.
    """
    measured = _hsv_measured_words(params)
    if m.problem:
        return never_ran(m.problem, measured)
    if m.best is None:
        why = (
            "; ".join(m.tried) if m.tried else "no rgb_to_hsv probe was run (no such method was found)"
        )
        return Words(
            f"{measured}\nYour rgb_to_hsv could not be checked: {why}. Score 0 (a TA will look).",
            [{"item": "rgb_to_hsv", "why": why}],
        )
    a, pr, found = m.best.agreement, m.best.result, m.best.found
    how = HSV_CALLED[m.best.probe]
    interp = [{"item": f"{pr.method} return value", "read_as": a.convention, "called": how,
               "found": found}]
    lines = [measured, f"Called {pr.method}" + (f" (found as the {found})" if found else "")
             + f" {how}; its values read as {a.convention}."]
    if a.convention != "degrees, S and V in [0, 1] (the skeleton's)":
        lines.append(
            f"The skeleton leaves room for this scale, so it costs nothing; it was converted before comparing (tolerance H {a.hue_tol:g}°, S/V {a.sv_tol:.4f})."
        )
    lines.append(
        f"{a.fraction:.1%} of the colours agree (need {v.agree_fraction:.0%}): score {v.score:g} of {v.max_score:g}."
    )
    if v.agrees and not m.used:
        lines.append(
            "The conversion agrees, but your node published no cylinder to label with it (the "
            "skeleton provides rgb_to_hsv; the point is for using it to label detections)."
        )
    review = []
    if v.seed_fault:
        review.append(
            {
                "item": "rgb_to_hsv",
                "why": "the seed-free colours agree but the seeded ones do not: check that params.seed matches the probe's seed",
            }
        )
    if not v.agrees:
        if v.scaled_255:
            review.append(
                {
                    "item": "rgb_to_hsv",
                    "why": "the values look right for input in 0–255: the function divides by 255 itself",
                }
            )
            lines.append(
                "Your V comes out 255 times too small, as if the function expects colours in 0–255; a TA will look."
            )
        lines.append(
            "Worst disagreements (rgb → expected H, S, V vs yours): "
            + "; ".join(
                f"{_fmt(np.array(w['rgb']))} → {w['expected_hsv']} vs {w['returned']}"
                for w in worst
            )
            + "."
        )
        if m.tried:
            lines.append("Other calls that failed: " + "; ".join(m.tried) + ".")
    return Words("\n".join(lines), review, interp)


def hsv_details(m: HsvMeasurement, worst: list[dict[str, Any]]) -> dict[str, Any]:
    """The report's evidence: the probes tried, the one read, its agreement, the worst cases.

    Args:
        m: The measurement.
        worst: The worst disagreements of the probe read.

    Returns:
        JSON-able details; none when the node never ran.
    """
    if m.problem:
        return {}
    details: dict[str, Any] = {"samples": m.samples, "tried": m.tried}
    if m.best is None:
        return details
    return {
        **details,
        "probe": m.best.probe,
        "method": m.best.result.method,
        "found": m.best.found,
        "convention": m.best.agreement.convention,
        "agree_fraction": round(m.best.agreement.fraction, 4),
        "worst": worst,
        "used_for_labels": m.used,
    }


@register("rgb_to_hsv")
def rgb_to_hsv(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """Full point when the student's rgb_to_hsv agrees with colorsys on ≥ 99% of the colours.

    Args:
        ctx: The run (its rgb_to_hsv probes).
        params: ``samples``, ``hue_tolerance_deg``, ``sv_tolerance``, ``agree_fraction``,
            ``seed``, ``points``.

    Returns:
        The result.
    """
    params = {**HSV_DEFAULTS, **(params or {})}
    m = measure_hsv(ctx, params)
    v = hsv_verdict(m, params)
    b = m.best
    worst = _worst(b.agreement, m.rgb, m.truth, b.got) if b is not None else []
    return scored("rgb_to_hsv", CATEGORY, HSV_NAME, v, hsv_words(m, v, worst, params),
                  hsv_details(m, worst))


# ----------------------------------------------------------------------------- labels


def _label_rank(frames: list[FrameMatch]) -> tuple[int, int, int]:
    correct = matched = 0
    for fm in frames:
        for m in fm.scored_matches:
            matched += 1
            correct += fm.detections[m.det].label == fm.truth[m.truth].color
    return (-correct, -matched, sum(len(fm.detections) for fm in frames))


def _loose(params: dict[str, Any]) -> dict[str, Any]:
    """Matching for labels: any match within match_distance, accurate or not."""
    p = dict(params)
    p.update(full_center=np.inf, full_radius=np.inf, half_center=np.inf, half_radius=np.inf)
    return p


def _source_note(rms: list[RecordingMatches], colors: tuple[str, ...]) -> str:
    c = Counter(
        fm.detections[m.det].label_source
        for rm in rms
        for fm in rm.frames
        for m in fm.scored_matches
        if fm.truth[m.truth].color in colors
    )
    names = {
        "ns": "the marker's ns",
        "text": "the marker's text",
        "text-marker": "a text marker beside it",
        "colour": "the marker's colour",
        "none": "nowhere (unreadable)",
    }
    return ", ".join(f"{names.get(k, k)} for {v}" for k, v in sorted(c.items()))


@dataclass
class LabelledMatch:
    """A matched red, green or blue cylinder and the detection that matched it."""

    recording: str
    frame: int
    truth: str  # the cylinder's colour
    detection: Detection

    @property
    def correct(self) -> bool:
        return self.detection.label == self.truth


@dataclass
class LabelMeasurement:
    """What color_labels measured: every matched red, green or blue cylinder's label."""

    problem: str = ""  # why the node never ran; nothing else is measured then
    recordings: list[RecordingMatches] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    matches: list[LabelledMatch] = field(default_factory=list)

    @property
    def correct(self) -> int:
        return sum(lm.correct for lm in self.matches)

    @property
    def doubtful_wrong(self) -> list[Detection]:
        """The wrong labels that could not be read with confidence."""
        return [lm.detection for lm in self.matches if lm.detection.ambiguous and not lm.correct]


def measure_labels(ctx: CheckContext, params: dict[str, Any]) -> LabelMeasurement:
    """Match the published cylinders (however accurate) and read their labels.

    Args:
        ctx: The run and the truth.
        params: :data:`LABEL_DEFAULTS` with the rubric's parameters over them.

    Returns:
        The measurement; only ``problem`` when the node never ran.
    """
    problem = run_problem(ctx.run)
    if problem:
        return LabelMeasurement(problem)
    rms, notes = match_recordings(ctx, _loose(params), rank=_label_rank)
    matches = [
        LabelledMatch(rm.name, fm.index, fm.truth[m.truth].color, fm.detections[m.det])
        for rm in rms
        for fm in rm.frames
        for m in fm.scored_matches
        if fm.truth[m.truth].color in RGB
    ]
    return LabelMeasurement("", rms, notes, matches)


@dataclass
class LabelVerdict(Verdict):
    """color_labels' verdict."""

    accuracy_for_full: float
    judged: bool  # some red, green or blue cylinder was matched
    favourable: float | None = None  # the score were the doubtful wrong labels right, if higher


def _accuracy_score(max_score: float, correct: int, total: int, acc_full: float) -> float:
    return round(max_score * min(1.0, correct / total / acc_full if acc_full > 0 else 1.0), 4)


def label_verdict(m: LabelMeasurement, params: dict[str, Any]) -> LabelVerdict:
    """Score the labels: ``points × min(1, accuracy / accuracy_for_full)``.

    Args:
        m: The measurement.
        params: ``points``, ``accuracy_for_full``.

    Returns:
        The verdict; score 0 when no label could be checked.
    """
    max_score = float(params.get("points", 2.0))
    acc_full = float(params["accuracy_for_full"])
    total = len(m.matches)
    if m.problem or not m.recordings or total == 0:
        return LabelVerdict(0.0, max_score, acc_full, False)
    score = _accuracy_score(max_score, m.correct, total, acc_full)
    v = LabelVerdict(score, max_score, acc_full, True)
    if m.doubtful_wrong:
        # Only worth a TA's look when reading the doubtful labels the other way changes the score.
        alt = _accuracy_score(max_score, m.correct + len(m.doubtful_wrong), total, acc_full)
        v.favourable = alt if alt > score else None
    return v


def _label_measured_words(params: dict[str, Any]) -> str:
    return (
        f"Measured: for every red, green or blue cylinder your node detected (a marker within {params['match_distance'] * 100:.0f} cm "
        "in x–z, however accurate), whether its label names the right colour. A label is read from the marker's ns or text, "
        "else a text marker within 10 cm, else the marker's colour. "
        f"Full marks at {float(params['accuracy_for_full']):.0%} correct."
    )


def label_words(m: LabelMeasurement, v: LabelVerdict, params: dict[str, Any]) -> Words:
    """Write color_labels' output, review and interpretation entries.

    Args:
        m: Every matched red, green or blue cylinder's label.
        v: The score, and the one read in the student's favour.
        params: The matching distance and the accuracy the output states.

    Returns:
        The output, a review entry where doubtful labels decide, and where labels were read.
    """
    measured = _label_measured_words(params)
    if m.problem:
        return never_ran(m.problem, measured)
    review: list[dict[str, Any]] = []
    total = len(m.matches)
    source = _source_note(m.recordings, RGB)
    interp = [{"item": "cylinder labels", "read_as": f"read from {source}"}] if total else []
    if not m.recordings:
        review.append({"item": "color_labels", "why": "no graded recording had truth frames"})
        text = f"{measured}\nNo graded recording has truth frames: nothing to judge, score 0 (a TA will look)."
        return Words("\n".join([text, *m.notes]), review, interp)
    if total == 0:
        crashed = [
            f"{rm.name} frame {fm.index}: {fm.error}"
            for rm in m.recordings
            for fm in rm.frames
            if fm.error
        ]
        text = f"{measured}\nNo red, green or blue cylinder was detected, so no label could be checked: score 0."
        if crashed:
            text += " Frames with no result: " + "; ".join(crashed[:6]) + "."
        return Words("\n".join([text, *m.notes]), review, interp)
    acc = m.correct / total
    lines = [
        measured,
        f"{m.correct} of {total} matched red/green/blue cylinders labelled right ({acc:.0%}): score {v.max_score:g} × min(1, {acc:.2f} / {v.accuracy_for_full:.2f}) = {v.score:g}.",
        f"Labels were read from {source} detection(s).",
    ]
    wrong = [
        f"{lm.recording} frame {lm.frame}: the {lm.truth} cylinder labelled "
        f"{lm.detection.label or 'nothing readable'} ({lm.detection.label_note})"
        for lm in m.matches
        if not lm.correct
    ]
    if wrong:
        lines.append("Wrong: " + first_few(wrong) + ".")
    doubtful = m.doubtful_wrong
    if v.favourable is not None:
        review.append(
            {
                "item": "color_labels",
                "why": f"{len(doubtful)} wrong label(s) could not be read with confidence "
                f"(e.g. {doubtful[0].label_note}); read in the student's favour the score would be {v.favourable:g}",
            }
        )
        lines.append(
            f"{len(doubtful)} of the wrong labels could not be read with confidence; a TA will look."
        )
    return Words("\n".join([*lines, *m.notes]), review, interp)


def label_details(m: LabelMeasurement) -> dict[str, Any]:
    """The report's evidence: every label read, the counts, the marker topic read.

    Args:
        m: The measurement.

    Returns:
        JSON-able details; none when the node never ran.
    """
    if m.problem:
        return {}
    rows = [
        {
            "recording": lm.recording,
            "frame": lm.frame,
            "truth": lm.truth,
            "label": lm.detection.label,
            "source": lm.detection.label_source,
            "how": lm.detection.label_note,
            "correct": lm.correct,
        }
        for lm in m.matches
    ]
    return {
        "labels": rows,
        "correct": m.correct,
        "matched": len(m.matches),
        "topics": {rm.name: rm.topic for rm in m.recordings},
    }


@register("color_labels")
def color_labels(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """Score the labels of matched red, green and blue cylinders.

    Args:
        ctx: The run and the truth.
        params: ``match_distance``, ``accuracy_for_full``, ``min_visible_points``, ``points``.

    Returns:
        The result: ``points × min(1, accuracy / accuracy_for_full)``.
    """
    params = {**LABEL_DEFAULTS, **(params or {})}
    m = measure_labels(ctx, params)
    v = label_verdict(m, params)
    return scored("color_labels", CATEGORY, LABEL_NAME, v, label_words(m, v, params),
                  label_details(m))


def _pink_rank(frames: list[FrameMatch]) -> tuple[int, int, int]:
    pink = matched = 0
    for fm in frames:
        for m in fm.scored_matches:
            if fm.truth[m.truth].color == "pink":
                matched += 1
                pink += fm.detections[m.det].label == "pink"
    return (-pink, -matched, sum(len(fm.detections) for fm in frames))


@dataclass
class PinkMeasurement:
    """What pink measured: the frames showing the pink cylinder and its matches' labels."""

    problem: str = ""  # why the node never ran; nothing else is measured then
    recordings: list[RecordingMatches] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    frames_with_pink: int = 0  # graded frames where the pink cylinder is eligible
    matches: list[tuple[str, int, Detection]] = field(default_factory=list)  # (recording, frame, its detection)
    public_only: bool = False

    @property
    def labelled(self) -> int:
        return sum(d.label == "pink" for _, _, d in self.matches)

    @property
    def others(self) -> Counter:
        """The labels other than pink, counted."""
        return Counter(d.label or "nothing readable" for _, _, d in self.matches if d.label != "pink")

    @property
    def doubtful(self) -> list[str]:
        """How each label other than pink that could not be read with confidence was read."""
        return [d.label_note for _, _, d in self.matches if d.ambiguous and d.label != "pink"]

    @property
    def failed_frames(self) -> int:
        return sum(1 for rm in self.recordings for fm in rm.frames if fm.error)


def measure_pink(ctx: CheckContext, params: dict[str, Any]) -> PinkMeasurement:
    """Match the published cylinders (however accurate) and read the pink cylinder's labels.

    Args:
        ctx: The run and the truth.
        params: :data:`PINK_DEFAULTS` with the rubric's parameters over them.

    Returns:
        The measurement; only ``problem`` when the node never ran.
    """
    problem = run_problem(ctx.run)
    if problem:
        return PinkMeasurement(problem)
    rms, notes = match_recordings(ctx, _loose(params), rank=_pink_rank)
    m = PinkMeasurement("", rms, notes, public_only=ctx.public_only)
    for rm in rms:
        for fm in rm.frames:
            ids = [i for i, c in enumerate(fm.truth) if c.color == "pink" and fm.eligible[i]]
            if not ids:
                continue
            m.frames_with_pink += 1
            m.matches += [
                (rm.name, fm.index, fm.detections[x.det]) for x in fm.scored_matches
                if x.truth in ids
            ]
    return m


@dataclass
class PinkVerdict(Verdict):
    """pink's verdict."""

    fraction: float  # the share of the matches that must be labelled pink
    earned: bool


def pink_verdict(m: PinkMeasurement, params: dict[str, Any]) -> PinkVerdict:
    """The bonus: ``points`` when at least ``fraction`` of the matches are labelled pink.

    Args:
        m: The measurement.
        params: ``points``, ``fraction``.

    Returns:
        The verdict; no bonus when the pink cylinder was never matched.
    """
    max_score = float(params.get("points", 1.0))
    need = float(params["fraction"])
    if m.problem or not m.matches:
        return PinkVerdict(0.0, max_score, need, False)
    earned = m.labelled / len(m.matches) >= need
    return PinkVerdict(max_score if earned else 0.0, max_score, need, earned)


def pink_words(m: PinkMeasurement, v: PinkVerdict, params: dict[str, Any]) -> Words:
    """Write pink's output and review entries.

    Args:
        m: The frames showing the pink cylinder and the labels its matches got.
        v: Whether the bonus is earned.
        params: ``match_distance``, which the output states.

    Returns:
        The output and, when a TA should look at doubtful labels, a review entry.
    """
    measured = (
        f"Measured: in the frames where your node detected the pink cylinder (a marker within {params['match_distance'] * 100:.0f} cm in x–z), "
        f"the share labelled pink (need at least {v.fraction:.0%})."
    )
    if m.problem:
        return never_ran(m.problem, measured)
    if m.frames_with_pink == 0 and m.public_only:
        # A self-check on recordings without the pink cylinder: nothing for anyone to look at.
        return Words(
            f"{measured}\nNo recording checked here shows the pink cylinder: nothing to judge."
        )
    if m.frames_with_pink == 0:
        return Words(
            f"{measured}\nNo graded frame shows the pink cylinder: nothing to judge (a TA will look).",
            [{"item": "pink", "why": "no graded frame shows the pink cylinder"}],
        )
    if not m.matches:
        text = f"{measured}\nThe pink cylinder is in {m.frames_with_pink} frame(s) but your node never detected it: no bonus."
        if m.failed_frames:
            text += f" ({m.failed_frames} frame(s) had no result because the node failed.)"
        return Words("\n".join([text, *m.notes]))
    frac = m.labelled / len(m.matches)
    lines = [
        measured,
        f"Detected in {len(m.matches)} of {m.frames_with_pink} frame(s) showing it; labelled pink in {m.labelled} ({frac:.0%}): {'bonus earned' if v.earned else 'no bonus'}.",
    ]
    if m.others:
        lines.append(
            "Other labels it got: "
            + ", ".join(f"{k} ×{n}" for k, n in sorted(m.others.items()))
            + "."
        )
    review = []
    if m.doubtful and not v.earned:
        review.append(
            {
                "item": "pink",
                "why": f"{len(m.doubtful)} label(s) of the pink cylinder could not be read with confidence: {m.doubtful[0]}",
            }
        )
        lines.append(
            "Some labels could not be read with confidence (e.g. a magenta marker); a TA will look."
        )
    return Words("\n".join([*lines, *m.notes]), review)


def pink_details(m: PinkMeasurement) -> dict[str, Any]:
    """The report's evidence: the frames showing the pink cylinder and the labels read.

    Args:
        m: The pink cylinder's frames and the labels its matches got.

    Returns:
        JSON-able details (empty when the node never ran).
    """
    if m.problem:
        return {}
    rows = [
        {"recording": rec, "frame": frame, "label": d.label, "source": d.label_source,
         "how": d.label_note}
        for rec, frame, d in m.matches
    ]
    return {
        "frames_with_pink": m.frames_with_pink,
        "matched": len(m.matches),
        "labelled_pink": m.labelled,
        "labels": rows,
    }


@register("pink")
def pink(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """Bonus: the pink cylinder labelled pink in at least ``fraction`` of the frames it is matched.

    Args:
        ctx: The run and the truth.
        params: ``fraction``, ``match_distance``, ``min_visible_points``, ``points``.

    Returns:
        The result (a bonus item: max 1).
    """
    params = {**PINK_DEFAULTS, **(params or {})}
    m = measure_pink(ctx, params)
    v = pink_verdict(m, params)
    return scored("pink", "pink_bonus", PINK_NAME, v, pink_words(m, v, params), pink_details(m))
