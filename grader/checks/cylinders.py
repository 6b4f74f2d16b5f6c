"""Cylinder detection: published CYLINDER markers against the truth, scored by weighted F1."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grader.checks.base import CheckContext, CheckResult, register
from grader.checks.common import first_few
from grader.checks.conventions import pick_probe, probe_seed, read_cylinder_return
from grader.checks.matching import (
    FrameMatch,
    cylinder_topics,
    frame_table,
    graded_recordings,
    match_frame,
    pair_frames,
    run_problem,
)
from grader.checks.steps import ProbeSummary, Verdict, Words, never_ran, scored
from grader.evidence import ProbeSpec

CATEGORY = "cylinder_detection"
NAME = "Cylinders found where they are, with the right radius"
PROBE_NAME = "find_single_cylinder"
CYLINDER_METHODS = [
    "find_single_cylinder",
    "find_cylinder",
    "ransac_cylinder",
    "cylinder_ransac",
    "fit_cylinder",
    "fit_cylinder_ransac",
    "detect_cylinder",
]
DEFAULTS: dict[str, Any] = {
    "min_visible_points": 200,
    "match_distance": 0.10,
    "full_center": 0.03,
    "full_radius": 0.01,
    "half_center": 0.06,
    "half_radius": 0.02,
    "f1_for_full": 0.9,
    "bias_offset": 0.015,  # a centre this far toward the camera counts as biased
    "bias_fraction": 0.70,  # ... in this share of the matches
}
PROBE_CENTER = (0.10, 0.10, 1.20)
PROBE_RADIUS = 0.055


def cylinder_probe_input(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The probe's points and normals: one upright cylinder's near half, seen from the camera.

    Args:
        seed: Seeds the noise and the order.

    Returns:
        ``(points (N, 3), normals (N, 3))``, about 800 points, with 10% scattered clutter.
    """
    rng = np.random.default_rng(seed)
    cx, cy, cz = PROBE_CENTER
    n = 720
    ang = np.arctan2(-cz, -cx) + rng.uniform(-np.pi / 2 * 0.95, np.pi / 2 * 0.95, n)
    nrm = np.column_stack([np.cos(ang), np.zeros(n), np.sin(ang)])
    pts = np.column_stack(
        [
            cx + PROBE_RADIUS * nrm[:, 0],
            rng.uniform(cy - 0.19, cy + 0.19, n),
            cz + PROBE_RADIUS * nrm[:, 2],
        ]
    )
    pts += rng.normal(0, 0.002, pts.shape)
    clutter = np.column_stack(
        [rng.uniform(-0.5, 0.5, 80), rng.uniform(-0.2, 0.28, 80), rng.uniform(0.8, 1.8, 80)]
    )
    cn = rng.normal(size=(80, 3))
    cn /= np.linalg.norm(cn, axis=1, keepdims=True)
    pts, nrm = np.vstack([pts, clutter]), np.vstack([nrm, cn])
    order = rng.permutation(len(pts))
    return pts[order], nrm[order]


def cylinder_probes(seed: int) -> list[ProbeSpec]:
    """The method-level probe of ``find_single_cylinder`` (evidence only).

    Args:
        seed: The rubric's seed (the check rebuilds the input from ``CheckContext.seed``).

    Returns:
        Two probes, ``find_single_cylinder`` (pipeline) and ``find_single_cylinder_module``:
        the student's cylinder method called with points and their normals.
    """
    pts, nrm = cylinder_probe_input(seed)
    return [
        ProbeSpec(
            PROBE_NAME, list(CYLINDER_METHODS), args=[pts, nrm], target="pipeline", seed=seed
        ),
        ProbeSpec(
            PROBE_NAME + "_module",
            list(CYLINDER_METHODS),
            args=[pts, nrm],
            target="module",
            seed=seed,
        ),
    ]


@dataclass
class Tally:
    """Weighted true positives against detections and truth cylinders."""

    tp: float = 0.0
    detections: int = 0
    truth: int = 0

    def add(self, fm: FrameMatch) -> None:
        tp, nd, nt = fm.counts()
        self.tp += tp
        self.detections += nd
        self.truth += nt

    @property
    def precision(self) -> float:
        return self.tp / self.detections if self.detections else 0.0

    @property
    def recall(self) -> float:
        return self.tp / self.truth if self.truth else 0.0

    @property
    def f1(self) -> float:
        denom = self.detections + self.truth
        return 2.0 * self.tp / denom if denom else 1.0


def tally(frames: list[FrameMatch]) -> Tally:
    t = Tally()
    for fm in frames:
        t.add(fm)
    return t


@dataclass
class RecordingMatches:
    """One recording's matching on the marker topic read."""

    name: str
    topic: str | None
    topics: dict[str, float] = field(default_factory=dict)  # topic -> its F1
    frames: list[FrameMatch] = field(default_factory=list)
    frame_ids: set[str] = field(default_factory=set)  # marker frames that are not the input's
    input_frame: str = ""


def _f1_rank(frames: list[FrameMatch]) -> tuple[float, int]:
    t = tally(frames)
    return (-t.f1, t.detections)


def match_recordings(
    ctx: CheckContext,
    params: dict[str, Any],
    rank: Callable[[list[FrameMatch]], tuple] = _f1_rank,
) -> tuple[list[RecordingMatches], list[str]]:
    """Match every graded recording's published cylinders to its truth.

    Per recording, the CYLINDER-marker topic that ranks best is read (by default: the highest
    F1, then fewer detections), so a node that mirrors its markers on two topics is not
    charged twice.

    Args:
        ctx: The run and the truth.
        params: Matching parameters.
        rank: Lower is better.

    Returns:
        ``(recordings, notes)``.
    """
    recs, notes = graded_recordings(ctx.truths)
    out = []
    for rt in recs:
        rec = ctx.run.recordings.get(rt.name)
        pairs = [(ft, fr) for ft, fr in pair_frames(rec, rt) if ft.truth is not None]
        topics = cylinder_topics(rec)
        options: dict[str | None, list[FrameMatch]] = {}
        for t in topics or [None]:
            options[t] = [match_frame(ft, fr, rec, t, params) for ft, fr in pairs]
        best = min(options, key=lambda t: (*rank(options[t]), t or ""))
        rm = RecordingMatches(
            rt.name,
            best,
            {t: round(tally(v).f1, 4) for t, v in options.items() if t},
            options[best],
        )
        rm.input_frame = next((ft.cloud.frame_id for ft, _ in pairs if ft.cloud.frame_id), "")
        for fm in rm.frames:
            for d in fm.detections:
                if d.frame_id and rm.input_frame and d.frame_id != rm.input_frame:
                    rm.frame_ids.add(d.frame_id)
        if rec is None:
            notes.append(f"{rt.name}: the node was never run on this recording.")
        out.append(rm)
    return out, notes


def frame_notes(rms: list[RecordingMatches]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Interpretations and review items about the markers' frames."""
    interp, review = [], []
    for rm in rms:
        if rm.frame_ids:
            item = f"{rm.name}: markers in frame {', '.join(sorted(rm.frame_ids))}"
            interp.append(
                {"item": item, "read_as": f"positions taken as they are, as if in {rm.input_frame}"}
            )
            review.append(
                {
                    "item": item,
                    "why": f"markers are not in the input frame {rm.input_frame}; no transform is known",
                }
            )
    return interp, review


@dataclass
class BiasReading:
    """How far the matched centres sit toward the camera (the surface bias)."""

    matches: int
    offset: float  # a centre this far toward the camera counts as off
    mean_toward: float = 0.0
    fraction: float = 0.0  # share of the matches at least ``offset`` toward the camera
    median_toward: float = 0.0
    median_radius: float = 0.0

    @property
    def kind(self) -> str:
        """The nearer explanation: ``one_radius`` (the axis on the surface) or ``visible_mean``."""
        off, r = self.median_toward, self.median_radius
        return "one_radius" if abs(off - r) <= abs(off - 2 * r / math.pi) else "visible_mean"

    def info(self, named: bool) -> dict[str, Any]:
        """The report's bias entry; ``bias`` only when the verdict names it."""
        info: dict[str, Any] = {"matches": self.matches}
        if self.matches == 0:
            return info
        info["mean_toward_camera"] = round(self.mean_toward, 4)
        info["fraction_toward_camera"] = round(self.fraction, 4)
        if named:
            info["bias"] = self.kind
        return info


def measure_bias(frames: list[FrameMatch], offset: float) -> BiasReading:
    """Measure how far the scored matches' centres sit toward the camera.

    Args:
        frames: The matched frames.
        offset: A centre this far toward the camera (m) counts as off.

    Returns:
        The reading; only ``matches`` and ``offset`` when nothing was matched.
    """
    toward = np.array([m.toward for fm in frames for m in fm.scored_matches], dtype=float)
    radii = np.array(
        [fm.truth[m.truth].radius for fm in frames for m in fm.scored_matches], dtype=float
    )
    if len(toward) == 0:
        return BiasReading(0, offset)
    return BiasReading(
        int(len(toward)),
        offset,
        float(-toward.mean()),
        float(np.mean(toward <= -offset)),
        float(-np.median(toward)),
        float(np.median(radii)),
    )


def bias_words(b: BiasReading) -> str:
    """The sentence naming the surface bias and its likelier cause.

    Args:
        b: The bias as measured (the verdict has named it).

    Returns:
        The sentence, with the share of the matches off toward the camera.
    """
    cm = b.median_toward * 100
    if b.kind == "one_radius":
        text = (
            f"Your centres sit about {cm:.1f} cm toward the camera — about one radius: the axis is placed "
            "through surface points instead of one radius inward along the normal."
        )
    else:
        text = (
            f"Your centres sit about {cm:.1f} cm toward the camera — about 2r/π, the mean of the visible points: "
            "only the near half of a cylinder is seen, so its points' mean is not the axis."
        )
    return (
        text
        + f" ({b.fraction:.0%} of the matches are off toward the camera by {b.offset * 100:.1f} cm or more.)"
    )



def probe_summary(
    ctx: CheckContext, params: dict[str, Any]
) -> tuple[str, dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
    """Read the find_single_cylinder probe (evidence only)."""
    pr = pick_probe(ctx.run.probes, PROBE_NAME)
    if pr is None:
        return "", {}, [], []
    if not pr.ok:
        why = pr.error.short() if pr.error else (pr.note or "the call failed")
        return (
            f"Called directly on one cylinder's points and normals, {pr.method or PROBE_NAME} failed: {why}.",
            {"ok": False, "error": why},
            [],
            [],
        )
    pts, _ = cylinder_probe_input(probe_seed(ctx, params))
    reading = read_cylinder_return(pr.value, pts)
    det = reading.against(np.array(PROBE_CENTER), PROBE_RADIUS)
    det["method"] = pr.method
    interp = [
        {"item": f"{pr.method} return value", "read_as": reading.convention, "notes": reading.notes}
    ]
    if not reading.readable:
        return (
            f"{pr.method} returned a value the grader could not read ({reading.convention}).",
            det,
            interp,
            [
                {
                    "item": f"{pr.method} return value",
                    "why": f"could not be read: {reading.convention}",
                }
            ],
        )
    if not reading.found:
        return (
            f"Called directly on one cylinder's points and normals, {pr.method} returned {reading.convention}: no cylinder.",
            det,
            interp,
            [],
        )
    text = f"Called directly on one cylinder's points and normals, {pr.method} returned {reading.convention}"
    if "center_error_xz" in det:
        text += f"; its centre is {det['center_error_xz'] * 100:.1f} cm from the true axis in x–z"
    if "radius_error" in det:
        text += f" and its radius {det['radius_error'] * 100:+.1f} cm off"
    return text + " (information only).", det, interp, []


def frame_issues(frames: list[FrameMatch]) -> list[str]:
    """Plain lines for the misses, false positives and off matches of each frame."""
    out = []
    for fm in frames:
        if fm.error:
            continue  # said once, with the error line
        for i in fm.misses:
            c = fm.truth[i]
            out.append(
                f"frame {fm.index}: missed the {c.color} cylinder at x {c.center[0]:.2f}, z {c.center[2]:.2f}"
            )
        for m in fm.scored_matches:
            if m.weight < 1.0:
                c = fm.truth[m.truth]
                out.append(
                    f"frame {fm.index}: the {c.color} cylinder found {m.center_err * 100:.1f} cm off "
                    f"with radius {m.radius_err * 100:+.1f} cm (counts {m.weight:g})"
                )
        for i in fm.false_positives:
            d = fm.detections[i]
            out.append(
                f"frame {fm.index}: a cylinder at x {d.x:.2f}, z {d.z:.2f} that is not there"
            )
    return out


def error_table(rms: list[RecordingMatches]) -> list[dict[str, Any]]:
    rows = []
    for rm in rms:
        for fm in rm.frames:
            for m in fm.scored_matches:
                det, cy = fm.detections[m.det], fm.truth[m.truth]
                rows.append(
                    {
                        "recording": rm.name,
                        "frame": fm.index,
                        "color": cy.color,
                        "center_err": round(m.center_err, 4),
                        "radius_err": round(m.radius_err, 4),
                        "toward_camera": round(-m.toward, 4),
                        # The offset along x and z, for the report's systematic-offset line.
                        "dx": round(det.x - float(cy.center[0]), 4),
                        "dz": round(det.z - float(cy.center[2]), 4),
                        "weight": m.weight,
                    }
                )
    return rows


@dataclass
class RecordingCounts:
    """One recording's scored matches by weight, its misses and false positives."""

    tally: Tally
    full: int
    half: int
    zero: int
    misses: int
    false_positives: int


def count_recording(rm: RecordingMatches) -> RecordingCounts:
    """Count one recording's matches by weight (1, 0.5, 0), its misses and false positives.

    Args:
        rm: The recording's matching on the marker topic read.

    Returns:
        The counts, with the recording's tally.
    """
    weights = [m.weight for fm in rm.frames for m in fm.scored_matches]
    return RecordingCounts(
        tally(rm.frames),
        sum(1 for w in weights if w == 1.0),
        sum(1 for w in weights if w == 0.5),
        sum(1 for w in weights if w == 0.0),
        sum(len(fm.misses) for fm in rm.frames),
        sum(len(fm.false_positives) for fm in rm.frames),
    )


@dataclass
class CylinderMeasurement:
    """What cylinder_f1 measured: the matches per recording, their tallies, the bias."""

    probe: ProbeSummary
    problem: str = ""  # why the node never ran; nothing else is measured then
    recordings: list[RecordingMatches] = field(default_factory=list)
    counts: list[RecordingCounts] = field(default_factory=list)  # one per recording
    notes: list[str] = field(default_factory=list)
    total: Tally = field(default_factory=Tally)
    bias: BiasReading = field(default_factory=lambda: BiasReading(0, 0.0))
    errors: list[dict[str, Any]] = field(default_factory=list)  # error_table's rows
    nan_notes: list[str] = field(default_factory=list)
    published: bool = False  # any CYLINDER marker at all
    public_only: bool = False

    @property
    def median_errors(self) -> tuple[float, float] | None:
        """Median centre and radius error (m) of the matched detections, if any."""
        if not self.errors:
            return None
        ce = np.array([e["center_err"] for e in self.errors])
        re_ = np.array([e["radius_err"] for e in self.errors])
        return float(np.median(ce)), float(np.median(re_))


def measure_cylinders(ctx: CheckContext, params: dict[str, Any]) -> CylinderMeasurement:
    """Match the published cylinders to the truth and measure the matches.

    Args:
        ctx: The run and the truth.
        params: :data:`DEFAULTS` with the rubric's parameters over them.

    Returns:
        The measurement; only the probe and ``problem`` when the node never ran.
    """
    probe = ProbeSummary(*probe_summary(ctx, params))
    problem = run_problem(ctx.run)
    if problem:
        return CylinderMeasurement(probe, problem)
    rms, notes = match_recordings(ctx, params)
    all_frames = [fm for rm in rms for fm in rm.frames]
    return CylinderMeasurement(
        probe,
        recordings=rms,
        counts=[count_recording(rm) for rm in rms],
        notes=notes,
        total=tally(all_frames),
        bias=measure_bias(all_frames, float(params["bias_offset"])),
        errors=error_table(rms),
        nan_notes=sorted({n for fm in all_frames for n in fm.notes}),
        published=any(d for fm in all_frames for d in fm.detections),
        public_only=ctx.public_only,
    )


@dataclass
class CylinderVerdict(Verdict):
    """cylinder_f1's verdict."""

    f1_for_full: float
    judged: bool  # the node ran and some graded recording had truth frames
    bias_named: bool  # enough matches sit toward the camera to say so


def cylinder_verdict(m: CylinderMeasurement, params: dict[str, Any]) -> CylinderVerdict:
    """Score the measurement: ``points × min(1, F1 / f1_for_full)``.

    Args:
        m: What measure_cylinders found.
        params: ``points`` (the maximum), ``f1_for_full`` and ``bias_fraction``.

    Returns:
        The score and whether the bias is named; 0, unjudged, when nothing could be judged.
    """
    max_score = float(params.get("points", 5.0))
    f1_full = float(params["f1_for_full"])
    named = m.bias.matches >= 3 and m.bias.fraction >= float(params["bias_fraction"])
    if m.problem or not m.recordings:
        return CylinderVerdict(0.0, max_score, f1_full, False, named)
    score = round(max_score * min(1.0, m.total.f1 / f1_full if f1_full > 0 else 1.0), 4)
    return CylinderVerdict(score, max_score, f1_full, True, named)


def _measured_words(p: dict[str, Any]) -> str:
    return (
        f"Measured: your CYLINDER markers against the true cylinders that have at least {int(p['min_visible_points'])} "
        f"visible points and their centre inside the box, matched one-to-one within {p['match_distance'] * 100:.0f} cm in x–z. "
        f"A match counts 1 when its centre is within {p['full_center'] * 100:.0f} cm and its radius within {p['full_radius'] * 100:.0f} cm, "
        f"0.5 within {p['half_center'] * 100:.0f} cm and {p['half_radius'] * 100:.0f} cm, else 0. "
        f"Full marks at a weighted F1 of {p['f1_for_full']:.2f} or more."
    )


def _recording_words(m: CylinderMeasurement) -> list[str]:
    """A line per recording, with its failed frames and (graded) its misses."""
    lines = []
    for rm, c in zip(m.recordings, m.counts, strict=True):
        where = f"markers on {rm.topic}" if rm.topic else "no CYLINDER markers"
        lines.append(
            f"{rm.name} ({where}): {len(rm.frames)} frames, {c.tally.truth} cylinders to find; matched {c.full} fully, {c.half} half, "
            f"{c.zero} too far off or wrong radius; {c.misses} missed; {c.false_positives} false positives."
        )
        errs = [f"frame {fm.index}: {fm.error}" for fm in rm.frames if fm.error]
        if errs:
            lines.append(f"  Frames where the node failed on {rm.name}: " + first_few(errs) + ".")
        if not m.public_only:
            issues = frame_issues(rm.frames)
            if issues:
                lines.append("  " + first_few(issues) + ".")
    return lines


def _summary_words(m: CylinderMeasurement, v: CylinderVerdict) -> list[str]:
    """The lines after the recordings': the totals, the bias, the errors, the markers."""
    t = m.total
    lines = [
        f"Over all frames: weighted true positives {t.tp:g} of {t.truth} cylinders, {t.detections} detections counted: "
        f"precision {t.precision:.2f}, recall {t.recall:.2f}, F1 {t.f1:.2f}; "
        f"score {v.max_score:g} × min(1, {t.f1:.2f} / {v.f1_for_full:.2f}) = {v.score:g}."
    ]
    if v.bias_named:
        lines.append(bias_words(m.bias))
    if m.median_errors is not None:
        ce, re_ = m.median_errors
        lines.append(
            f"Matched detections: median centre error {ce * 100:.1f} cm, median radius error {re_ * 100:+.1f} cm."
        )
    if not m.published:
        if m.probe.details.get("found"):
            lines.append(
                "Your node published no CYLINDER markers at all, yet your cylinder method finds a cylinder when called directly: "
                "the detections never reach the marker publisher."
            )
        else:
            lines.append(
                "Your node published no CYLINDER markers (Marker.type 3, action ADD) at all."
            )
    return [*lines, *m.nan_notes, *m.notes, *([m.probe.text] if m.probe.text else [])]


def cylinder_words(m: CylinderMeasurement, v: CylinderVerdict, params: dict[str, Any]) -> Words:
    """Write cylinder_f1's output, review and interpretation entries.

    Args:
        m: What measure_cylinders found.
        v: cylinder_verdict's score and its call on the bias.
        params: The matching and weighting parameters, which the output states.

    Returns:
        The output, then the review and interpretation entries (the probe's first).
    """
    measured = _measured_words(params)
    if m.problem:
        return never_ran(m.problem, measured, m.probe)
    interp, review = list(m.probe.interpretations), list(m.probe.review)
    fi, fr = frame_notes(m.recordings)
    interp.extend(fi)
    review.extend(fr)
    interp.append({"item": "marker radius", "read_as": "mean(scale.x, scale.y) / 2"})
    for rm in m.recordings:
        if len(rm.topics) > 1:
            interp.append(
                {
                    "item": f"{rm.name}: marker topic",
                    "read_as": f"{rm.topic} (the CYLINDER-marker topic with the best F1 of {', '.join(sorted(rm.topics))})",
                }
            )
    if not v.judged:
        review.append({"item": "cylinder_f1", "why": "no graded recording had truth frames"})
        text = " ".join([measured, *m.notes, "Nothing to judge: score 0 (a TA will look)."])
        return Words(text, review, interp)
    if m.total.truth == 0:
        review.append({"item": "cylinder_f1", "why": "the graded frames have no eligible cylinder"})
    lines = [measured, *_recording_words(m), *_summary_words(m, v)]
    return Words("\n".join(lines), review, interp)


def cylinder_details(m: CylinderMeasurement, v: CylinderVerdict) -> dict[str, Any]:
    """The report's evidence: per recording and in all, the errors, the bias, the probe.

    Args:
        m: The measurement.
        v: Its verdict (whether the bias is named).

    Returns:
        JSON-able details; only the probe's when the node never ran.
    """
    if m.problem:
        return {"probe": m.probe.details}
    per_rec = {
        rm.name: {
            "topic": rm.topic,
            "topics_f1": rm.topics,
            "precision": round(c.tally.precision, 4),
            "recall": round(c.tally.recall, 4),
            "f1": round(c.tally.f1, 4),
            "frames": [frame_table(fm, m.public_only) for fm in rm.frames],
        }
        for rm, c in zip(m.recordings, m.counts, strict=True)
    }
    t = m.total
    return {
        "recordings": per_rec,
        "precision": round(t.precision, 4),
        "recall": round(t.recall, 4),
        "f1": round(t.f1, 4),
        "weighted_tp": round(t.tp, 4),
        "detections": t.detections,
        "truth": t.truth,
        "errors": m.errors,
        "bias": m.bias.info(v.bias_named),
        "probe": m.probe.details,
    }


@register("cylinder_f1")
def cylinder_f1(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """Score the published cylinders by weighted F1 against the graded truth cylinders.

    Args:
        ctx: The run and the truth.
        params: See :data:`DEFAULTS`; ``points`` sets the maximum (5).

    Returns:
        The result: ``points × min(1, F1 / f1_for_full)``.
    """
    params = {**DEFAULTS, **(params or {})}
    m = measure_cylinders(ctx, params)
    v = cylinder_verdict(m, params)
    return scored("cylinder_f1", CATEGORY, NAME, v, cylinder_words(m, v, params),
                  cylinder_details(m, v))
