"""Detections from published markers, their labels, and their matching to truth cylinders."""

from __future__ import annotations

import importlib.util
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from grader.evidence import FrameRun, MarkerData, RecordingRun, RunEvidence
from grader.recordings.decoded import FrameTruth, RecordingTruth
from grader.recordings.truth import Cylinder

# visualization_msgs/Marker constants.
CYLINDER = 3
TEXT_VIEW_FACING = 9
ADD, MODIFY, DELETE, DELETEALL = 0, 0, 2, 3

COLORS = ("red", "green", "blue", "pink")
# The skeleton's default box; the rubric may override it (params box_min / box_max).
BOX_MIN = (-1.0, -0.6, 0.2)
BOX_MAX = (1.0, 0.6, 2.0)
TEXT_RADIUS = 0.10  # a text marker this close in x-z names the cylinder it labels

# Whole words that name a colour besides the colour itself.
_SYNONYMS = {"r": "red", "g": "green", "b": "blue", "p": "pink", "rosa": "pink"}
# Words that might mean pink but might not: never read automatically.
_AMBIGUOUS_WORDS = ("magenta", "purple", "violet", "fuchsia", "rose", "crimson", "maroon")


def _words(text: str) -> list[str]:
    """Split 'cyl_red_0', 'RedCylinder', 'RED-1' into lower-case words."""
    text = re.sub(r"([a-z])([A-Z])", r"\1 \2", text)
    return [w.lower() for w in re.split(r"[^A-Za-z]+", text) if w]


def name_color(text: str) -> tuple[str | None, str | None]:
    """Read a colour name out of a marker's ``ns`` or ``text``.

    Args:
        text: The string, e.g. ``"cyl_red_0"``, ``"GREEN"``, ``"b"``.

    Returns:
        ``(colour, None)`` when exactly one colour is named, ``(None, why)`` when the string
        names a doubtful colour (``magenta``) or several, ``(None, None)`` when it names none.
    """
    if not text:
        return None, None
    words = _words(text)
    found: list[str] = []
    doubtful: list[str] = []
    for w in words:
        if w in COLORS:
            found.append(w)
        elif w in _SYNONYMS and len(words) <= 3:
            # A lone letter is a colour only in a short name ("r", "cyl_r"), not in a sentence.
            found.append(_SYNONYMS[w])
        elif w in _AMBIGUOUS_WORDS:
            doubtful.append(w)
    names = sorted(set(found))
    if len(names) == 1 and not doubtful:
        return names[0], None
    if doubtful or len(names) > 1:
        return None, f"'{text}' names {', '.join(names + doubtful)}"
    return None, None


def rgb_hsv(rgb: tuple[float, float, float]) -> tuple[float, float, float]:
    """HSV (H degrees, S and V in [0, 1]) of a colour given in [0, 1] (or in [0, 255])."""
    r, g, b = (float(c) for c in rgb[:3])
    if max(r, g, b) > 1.0 + 1e-6:
        r, g, b = r / 255.0, g / 255.0, b / 255.0
    r, g, b = (min(max(c, 0.0), 1.0) for c in (r, g, b))
    mx, mn = max(r, g, b), min(r, g, b)
    df = mx - mn
    if df <= 0:
        h = 0.0
    elif mx == r:
        h = (60.0 * (g - b) / df) % 360.0
    elif mx == g:
        h = 60.0 * (b - r) / df + 120.0
    else:
        h = 60.0 * (r - g) / df + 240.0
    return h, (0.0 if mx <= 0 else df / mx), mx


def color_of_rgb(rgb: tuple[float, float, float]) -> tuple[str | None, str, bool]:
    """Name the colour a marker is drawn in, by hue (how a student colours a class).

    Red about 0°, green about 120°, blue about 240°, pink 305–355° and not fully saturated
    (hot pink, CSS pink). Magenta (300°, fully saturated), greys, yellows, cyans and dark
    colours are not read. A washed-out colour (S < 0.45 or V < 0.5) is read but not trusted:
    it may be the cylinder's measured mean colour rather than the class the node chose (the
    real red cylinder measures H 335–342, S 0.2, which reads as pink).

    Args:
        rgb: The marker's ``color.r, color.g, color.b``.

    Returns:
        ``(colour, how, confident)``; colour is None when the colour names no class, and then
        ``confident`` says whether that "no colour" is sure (grey, white, black) or the colour
        lies between classes (magenta, orange, ...).
    """
    h, s, v = rgb_hsv(rgb)
    desc = f"marker colour ({rgb[0]:.2f}, {rgb[1]:.2f}, {rgb[2]:.2f}) = H {h:.0f}°, S {s:.2f}, V {v:.2f}"
    if s < 0.15 or v < 0.15:
        # Grey, white or black is what a node that does not classify a cylinder gives it: a
        # confident "no colour", not a TA's question.
        return None, f"{desc}: grey, white or black, names no colour", True
    label = None
    if 75.0 <= h <= 165.0:
        label = "green"
    elif 195.0 <= h <= 265.0:
        label = "blue"
    elif (h <= 20.0 or h >= 355.0) and s >= 0.5:
        label = "red"
    elif 305.0 <= h < 355.0 and s < 0.9:
        label = "pink"
    if label is None:
        return None, f"{desc}: between classes (magenta, orange, purple, ...), not read", False
    confident = s >= 0.45 and v >= 0.5
    if confident:
        return label, f"{desc}: read as {label}", True
    return label, f"{desc}: read as {label}, but so washed out it may be the measured colour", False


@dataclass
class Detection:
    """One published CYLINDER marker as a detection, in the marker's frame."""

    x: float
    y: float
    z: float
    radius: float
    topic: str
    ns: str
    id: int
    frame_id: str
    color: tuple[float, float, float, float]
    label: str | None = None
    label_source: str = "none"  # "ns", "text", "text-marker", "colour", "none"
    label_note: str = ""
    ambiguous: bool = False  # a label source was there but could not be read with confidence

    def brief(self) -> dict[str, Any]:
        return {
            "x": round(self.x, 4),
            "z": round(self.z, 4),
            "r": round(self.radius, 4),
            "label": self.label,
            "label_source": self.label_source,
            "topic": self.topic,
            "ns": self.ns,
            "id": self.id,
        }


def _finite(*values: float) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def active_markers(markers: list[MarkerData]) -> list[MarkerData]:
    """Markers left standing after one callback, as RViz would show them.

    Per topic, a DELETEALL clears what came before it (a MarkerArray starts with one); a
    marker with the same ``ns``/``id`` replaces the earlier one; DELETE removes it.

    Args:
        markers: The frame's markers in publish order.

    Returns:
        The markers whose action is ADD, in publish order.
    """
    standing: dict[tuple[str, str, int], MarkerData] = {}
    for m in markers:
        if m.action == DELETEALL:
            for key in [k for k in standing if k[0] == m.topic]:
                del standing[key]
        elif m.action == DELETE:
            standing.pop((m.topic, m.ns, m.id), None)
        elif m.action == ADD:
            key = (m.topic, m.ns, m.id)
            standing.pop(key, None)  # re-insert so order follows the latest publish
            standing[key] = m
    return list(standing.values())


def read_label(marker: MarkerData, texts: list[MarkerData]) -> tuple[str | None, str, str, bool]:
    """Read the colour a detection was given: its name, a text marker, or its colour.

    Args:
        marker: The CYLINDER marker.
        texts: The frame's standing TEXT_VIEW_FACING markers (any topic).

    Returns:
        ``(label, source, note, ambiguous)``.
    """
    doubts = []
    for source, text in (("ns", marker.ns), ("text", marker.text)):
        label, why = name_color(text)
        if label:
            return label, source, f"read from the marker's {source} '{text}'", False
        if why:
            doubts.append(f"{source}: {why}")
    near = []
    for t in texts:
        if not _finite(t.position[0], t.position[2]):
            continue
        dist = math.hypot(t.position[0] - marker.position[0], t.position[2] - marker.position[2])
        if dist <= TEXT_RADIUS:
            near.append((dist, t))
    near.sort(key=lambda p: p[0])
    for _dist, t in near:
        label, why = name_color(t.text)
        if label:
            return label, "text-marker", f"read from the text marker '{t.text}' beside it", False
        if why:
            doubts.append(f"text marker: {why}")
    label, how, confident = color_of_rgb(marker.color[:3])
    if label:
        note = how + ("" if not doubts else f" ({'; '.join(doubts)})")
        return label, "colour", note, bool(doubts) or not confident
    return None, "none", "; ".join(doubts + [how]), bool(doubts) or not confident


def cylinder_detections(
    markers: list[MarkerData], topic: str | None = None
) -> tuple[list[Detection], list[str]]:
    """Turn one callback's markers into detections.

    Args:
        markers: The frame's markers (all topics), in publish order.
        topic: Only CYLINDER markers on this topic count (text markers may be on any).

    Returns:
        ``(detections, notes)``; notes say what was ignored (NaN positions, zero size).
    """
    standing = active_markers(markers)
    texts = [m for m in standing if m.type == TEXT_VIEW_FACING]
    out: list[Detection] = []
    notes: list[str] = []
    for m in standing:
        if m.type != CYLINDER or (topic is not None and m.topic != topic):
            continue
        if not _finite(*m.position, m.scale[0], m.scale[1]):
            notes.append(
                f"marker {m.ns}/{m.id} on {m.topic} has a NaN or infinite position or size: ignored"
            )
            continue
        radius = (abs(float(m.scale[0])) + abs(float(m.scale[1]))) / 4.0
        label, source, note, ambiguous = read_label(m, texts)
        out.append(
            Detection(
                x=float(m.position[0]),
                y=float(m.position[1]),
                z=float(m.position[2]),
                radius=radius,
                topic=m.topic,
                ns=m.ns,
                id=m.id,
                frame_id=m.frame_id,
                color=tuple(float(c) for c in m.color),  # type: ignore[arg-type]
                label=label,
                label_source=source,
                label_note=note,
                ambiguous=ambiguous,
            )
        )
    return out, notes


def cylinder_topics(rec: RecordingRun | None) -> list[str]:
    """Topics that carried at least one CYLINDER marker in a recording, sorted."""
    topics = set()
    if rec is not None:
        for fr in rec.frames:
            topics.update(m.topic for m in fr.markers if m.type == CYLINDER)
    return sorted(topics)


def box_of(params: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The box from params (``box_min``, ``box_max``), defaulting to the skeleton's."""
    lo = np.asarray(params.get("box_min", BOX_MIN), dtype=float).reshape(3)
    hi = np.asarray(params.get("box_max", BOX_MAX), dtype=float).reshape(3)
    return lo, hi


def eligible(cyl: Cylinder, params: dict[str, Any]) -> bool:
    """A truth cylinder counts when it has enough visible points and its centre is in the box."""
    lo, hi = box_of(params)
    c = np.asarray(cyl.center, dtype=float)
    return bool(
        cyl.visible_points >= int(params.get("min_visible_points", 200))
        and np.all(c >= lo)
        and np.all(c <= hi)
    )


def _load_lsap() -> Callable[..., tuple[np.ndarray, np.ndarray]]:
    """scipy's ``linear_sum_assignment``, loaded from its compiled module alone.

    ``scipy.optimize`` imports a second of code (more on a loaded machine) that grading
    never uses; the assignment lives in one extension module, ``scipy/optimize/_lsap``,
    which is loaded here by its path (the same compiled function). Falls back to the
    package import when the layout differs.
    """
    try:
        import scipy

        so = next((Path(scipy.__file__).parent / "optimize").glob("_lsap.*"))
        spec = importlib.util.spec_from_file_location("scipy.optimize._lsap", so)
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod.linear_sum_assignment
    except Exception:  # any layout surprise: the ordinary (slower) import
        from scipy.optimize import linear_sum_assignment

        return linear_sum_assignment


_LSAP: list[Callable[..., tuple[np.ndarray, np.ndarray]]] = []


def linear_sum_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """scipy's optimal assignment (rows, cols) of a cost matrix, loaded on first use."""
    if not _LSAP:
        _LSAP.append(_load_lsap())
    return _LSAP[0](cost)


def assign(
    truth_xz: np.ndarray, det_xz: np.ndarray, max_dist: float
) -> list[tuple[int, int, float]]:
    """Optimal one-to-one matching in x-z within ``max_dist`` (most pairs, then least distance).

    Args:
        truth_xz: (T, 2).
        det_xz: (D, 2).
        max_dist: Pairs farther apart never match.

    Returns:
        ``(truth_index, detection_index, distance)`` triples, sorted by truth index.
    """
    if len(truth_xz) == 0 or len(det_xz) == 0:
        return []
    dist = np.linalg.norm(truth_xz[:, None, :] - det_xz[None, :, :], axis=2)
    big = 1e6
    # A feasible pair always beats an infeasible one, so the count of pairs is maximal.
    cost = np.where(dist <= max_dist, dist, big)
    rows, cols = linear_sum_assignment(cost)
    pairs = [
        (int(r), int(c), float(dist[r, c]))
        for r, c in zip(rows, cols, strict=True)
        if dist[r, c] <= max_dist
    ]
    return sorted(pairs)


@dataclass
class Weights:
    """How good a match must be for full or half credit."""

    full_center: float = 0.03
    full_radius: float = 0.01
    half_center: float = 0.06
    half_radius: float = 0.02

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> Weights:
        return cls(
            **{
                k: float(params[k])
                for k in ("full_center", "full_radius", "half_center", "half_radius")
                if k in params
            }
        )

    def weight(self, center_err: float, radius_err: float) -> float:
        if center_err <= self.full_center and abs(radius_err) <= self.full_radius:
            return 1.0
        if center_err <= self.half_center and abs(radius_err) <= self.half_radius:
            return 0.5
        return 0.0


@dataclass
class Match:
    """A detection paired with a truth cylinder."""

    truth: int
    det: int
    center_err: float
    radius_err: float
    toward: float  # detection - truth along camera -> truth in x-z; negative = toward the camera
    weight: float


@dataclass
class FrameMatch:
    """One frame's detections against its truth."""

    index: int
    stamp_ns: int
    truth: list[Cylinder]
    eligible: list[bool]
    detections: list[Detection]
    matches: list[Match]
    ignored: list[int]  # detections matched to non-eligible truth
    error: str | None = None  # the student's error on this frame, or why there is no output
    notes: list[str] = field(default_factory=list)

    @property
    def false_positives(self) -> list[int]:
        used = {m.det for m in self.matches} | set(self.ignored)
        return [i for i in range(len(self.detections)) if i not in used]

    @property
    def misses(self) -> list[int]:
        matched = {m.truth for m in self.matches}
        return [i for i, e in enumerate(self.eligible) if e and i not in matched]

    @property
    def scored_matches(self) -> list[Match]:
        return [m for m in self.matches if self.eligible[m.truth]]

    def counts(self) -> tuple[float, int, int]:
        """Weighted true positives, detections counted, eligible truth cylinders."""
        tp = sum(m.weight for m in self.scored_matches)
        return tp, len(self.detections) - len(self.ignored), sum(self.eligible)


def frame_error(fr: FrameRun | None, rec: RecordingRun | None) -> str | None:
    """Why a frame produced nothing to score, in the student's terms, or None."""
    if fr is None:
        if rec is not None and rec.stopped is not None:
            return f"the node never got to this frame (the run stopped: {rec.stopped.short()})"
        return "the node was never given this frame (the run ended early)"
    if not fr.ok:
        if fr.error is not None:
            kind = {"timeout": "timed out", "memory": "ran out of memory", "crash": "crashed"}.get(
                fr.error.kind, "raised an error"
            )
            return f"the node {kind} on this frame: {fr.error.short()}"
        return "the node failed on this frame"
    return None


def pair_frames(
    rec: RecordingRun | None, truth: RecordingTruth
) -> list[tuple[FrameTruth, FrameRun | None]]:
    """Pair each truth frame with the node's run of it (by header stamp, else by index)."""
    by_stamp: dict[int, FrameRun] = {}
    by_index: dict[int, FrameRun] = {}
    if rec is not None:
        for fr in rec.frames:
            by_stamp.setdefault(fr.stamp_ns, fr)
            by_index.setdefault(fr.index, fr)
    return [(ft, by_stamp.get(ft.stamp_ns, by_index.get(ft.index))) for ft in truth.frames]


def match_frame(
    ft: FrameTruth,
    fr: FrameRun | None,
    rec: RecordingRun | None,
    topic: str | None,
    params: dict[str, Any],
) -> FrameMatch:
    """Match one frame's published cylinders to its truth.

    Args:
        ft: The input frame with truth (``ft.truth`` must not be None).
        fr: What the node did with it (None when it never ran).
        rec: The recording run (for why it stopped).
        topic: The marker topic read (None: all).
        params: ``match_distance``, eligibility and weight thresholds.

    Returns:
        The frame's matching.
    """
    assert ft.truth is not None
    truth = list(ft.truth.cylinders)
    elig = [eligible(c, params) for c in truth]
    err = frame_error(fr, rec)
    dets: list[Detection] = []
    notes: list[str] = []
    if fr is not None:
        # A frame that raised after publishing still published: what it published counts.
        dets, notes = cylinder_detections(fr.markers, topic)
    weights = Weights.from_params(params)
    txz = np.array([[c.center[0], c.center[2]] for c in truth], dtype=float).reshape(-1, 2)
    dxz = np.array([[d.x, d.z] for d in dets], dtype=float).reshape(-1, 2)
    matches: list[Match] = []
    ignored: list[int] = []
    for ti, di, dist in assign(txz, dxz, float(params.get("match_distance", 0.10))):
        if not elig[ti]:
            ignored.append(di)
            continue
        c, d = truth[ti], dets[di]
        u = txz[ti] / max(float(np.linalg.norm(txz[ti])), 1e-9)
        toward = float(np.dot(dxz[di] - txz[ti], u))
        rerr = d.radius - c.radius
        matches.append(Match(ti, di, dist, rerr, toward, weights.weight(dist, rerr)))
    return FrameMatch(ft.index, ft.stamp_ns, truth, elig, dets, matches, ignored, err, notes)


def frame_table(fm: FrameMatch, public_only: bool = False) -> dict[str, Any]:
    """A JSON-able record of one frame's matching for the report."""
    by_det = {m.det: m for m in fm.matches}
    dets = []
    for i, d in enumerate(fm.detections):
        row = d.brief()
        if i in by_det:
            m = by_det[i]
            row.update(
                matched_to=m.truth,
                weight=m.weight,
                center_err=round(m.center_err, 4),
                radius_err=round(m.radius_err, 4),
                toward_camera=round(-m.toward, 4),
            )
        elif i in fm.ignored:
            row.update(
                matched_to=None,
                weight=None,
                ignored="matched a cylinder that is not graded (too few points or outside the box)",
            )
        else:
            row.update(matched_to=None, weight=0.0, false_positive=True)
        dets.append(row)
    out: dict[str, Any] = {"frame": fm.index, "stamp_ns": fm.stamp_ns, "detections": dets}
    if not public_only:
        out["truth"] = [
            {
                "x": round(c.center[0], 4),
                "z": round(c.center[2], 4),
                "r": round(c.radius, 4),
                "color": c.color,
                "visible_points": c.visible_points,
                "eligible": e,
            }
            for c, e in zip(fm.truth, fm.eligible, strict=True)
        ]
    # Indices only: the self-check's pictures draw the (public) truth and mark these missed.
    out["misses"] = fm.misses
    out["false_positives"] = fm.false_positives
    if fm.error:
        out["error"] = fm.error
    if fm.notes:
        out["notes"] = fm.notes
    return out


def run_problem(run: RunEvidence) -> str | None:
    """Why the node produced nothing at all (never imported, never constructed), or None."""
    if not run.imported:
        why = run.import_error.short() if run.import_error else "no error was recorded"
        return f"Your node never ran: importing your code failed ({why})."
    if not run.constructed:
        why = run.construct_error.short() if run.construct_error else "no error was recorded"
        return f"Your node never ran: constructing it failed ({why})."
    return None


def graded_recordings(
    ctx_truths: dict[str, RecordingTruth],
) -> tuple[list[RecordingTruth], list[str]]:
    """Recordings with at least one truth frame, in name order; notes for those skipped."""
    keep, notes = [], []
    for name in sorted(ctx_truths):
        rt = ctx_truths[name]
        if not any(ft.truth is not None for ft in rt.frames):
            notes.append(f"Recording {name} has no truth frames: skipped.")
            continue
        keep.append(rt)
    return keep, notes
