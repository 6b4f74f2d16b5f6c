"""Where each check's lost points went: one per-frame ledger that every page naming frames reads.

A check's lost points are shared among the frames in proportion to what each frame lost under
that check's own scoring, so the frames' costs add up to the check's loss:

- the cylinder F1 (``2·tp / (detections + truth)``) loses ``detections + truth − 2·tp`` units
  over all frames, and a frame its own part of that: a miss or a false positive 1, a match of
  weight w its missing ``2·(1 − w)`` (one detection and one truth cylinder, each short of
  ``1 − w``), so a half-credit match costs as much as a miss and a full match nothing;
- plane removal (passed frames / frames): 1 a failed frame;
- colour labels (correct / matched): 1 a wrong label;
- markers (upright share): 1 a marker not upright or not in the input's frame.

The report's first screen (its costliest frame), its Frames section, the self-check's frame
list and the checkoff sheet's frame questions all read :func:`frame_costs`.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

EPS = 1e-9


@dataclass
class Cost:
    """What one frame cost under one check."""

    check: str  # the check id
    name: str  # the check's name, as the report shows it
    points: float
    why: str
    units: float = 0.0  # the frame's share of the check's loss, in the check's own units

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able view."""
        return {"check": self.check, "name": self.name, "points": round(self.points, 4),
                "why": self.why, "units": round(self.units, 4)}


@dataclass
class FrameCost:
    """Everything one frame cost, costliest check first."""

    recording: str
    frame: int
    costs: list[Cost] = field(default_factory=list)

    @property
    def lost(self) -> float:
        """Points this frame cost, over every check."""
        return sum(c.points for c in self.costs)

    def why(self) -> list[str]:
        """One line per check, ``name: why``, costliest first."""
        return [f"{c.name}: {c.why}" for c in self.costs]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able view (``report-data.json``'s ``ledger.frames``)."""
        return {"recording": self.recording, "frame": self.frame, "lost": round(self.lost, 4),
                "costs": [c.to_dict() for c in self.costs], "why": self.why()}


@dataclass
class CheckLoss:
    """One check's lost points and how much of them the frames carry."""

    check: str
    name: str
    lost: float
    in_frames: float = 0.0
    frames: int = 0

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able view."""
        return {"check": self.check, "name": self.name, "lost": round(self.lost, 4),
                "in_frames": round(self.in_frames, 4), "frames": self.frames}


@dataclass
class Ledger:
    """Every frame that cost points (costliest first) and every check's loss."""

    frames: list[FrameCost] = field(default_factory=list)
    checks: list[CheckLoss] = field(default_factory=list)

    def get(self, recording: str, frame: int) -> FrameCost | None:
        """The frame's costs, or None when it cost nothing."""
        return next((f for f in self.frames if f.recording == recording and f.frame == frame),
                    None)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able view, saved in ``report-data.json`` for the self-check and the sheet."""
        return {"frames": [f.to_dict() for f in self.frames],
                "checks": [c.to_dict() for c in self.checks]}


def _num(v: Any, default: float = 0.0) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return default
    return x if math.isfinite(x) else default


def _xz(c: dict[str, Any]) -> str:
    try:
        return f"x {float(c.get('x')):.2f}, z {float(c.get('z')):.2f}"
    except (TypeError, ValueError):
        return "an unknown place"


def _truth_rows(truths: dict[str, Any] | None, rec: str, frame: int) -> list[dict[str, Any]]:
    # The self-check's details leave the truth out; the recording's own truth fills it in.
    rt = (truths or {}).get(rec)
    ft = next((f for f in rt.frames if f.index == frame), None) if rt else None
    if ft is None or ft.truth is None:
        return []
    return [{"color": c.color, "x": float(c.center[0]), "z": float(c.center[2])}
            for c in ft.truth.cylinders]


def _cm(v: Any) -> str:
    return f"{_num(v) * 100:.1f}"


def credit_words(weight: float) -> str:
    """``half credit``, ``no credit``, or ``credit 0.3``: what a match of this weight earned."""
    return "half credit" if weight == 0.5 else "no credit" if weight == 0 else f"credit {weight:g}"


def match_frame_units(row: dict[str, Any], truth: list[dict[str, Any]]
                      ) -> tuple[float, list[str]]:
    """A cylinder-matching frame's part of the F1's loss, and what it was made of.

    Args:
        row: The frame's row of the check's details (``detections``, ``misses``,
            ``false_positives``, ``error``).
        truth: The frame's truth cylinders (``color``, ``x``, ``z``).

    Returns:
        ``(units, words)``: misses and false positives 1 each, a match of weight w
        ``2·(1 − w)``.
    """
    dets = [d for d in row.get("detections") or [] if isinstance(d, dict)]
    miss = [i for i in row.get("misses") or [] if isinstance(i, int)]
    fps = [i for i in row.get("false_positives") or [] if isinstance(i, int)]
    units = float(len(miss) + len(fps))
    words = []
    if row.get("error"):
        words.append(str(row["error"]))
    words += [f"missed the {truth[i].get('color')} cylinder at {_xz(truth[i])}"
              if i < len(truth) else "missed a cylinder" for i in miss]
    for d in dets:
        w = d.get("weight")
        if d.get("matched_to") is None or not isinstance(w, (int, float)) or w >= 1.0:
            continue
        units += 2.0 * (1.0 - float(w))
        t = d["matched_to"]
        color = truth[t].get("color") if isinstance(t, int) and t < len(truth) else d.get("label")
        off = f"centre {_cm(d.get('center_err'))} cm off"
        if d.get("toward_camera") is not None and abs(_num(d.get("toward_camera"))) >= 0.005:
            off += f" ({_cm(d.get('toward_camera'))} cm toward the camera)"
        credit = credit_words(float(w))
        rerr = round(_num(d.get("radius_err")) * 100, 1) or 0.0  # never -0.0
        words.append(f"the {color or '?'} cylinder matched for {credit}: {off}, radius "
                     f"{rerr:+.1f} cm")
    words += [f"a marker at {_xz(dets[i])} matches no cylinder" for i in fps if i < len(dets)]
    return units, words


def _frame_units(check: str, details: dict[str, Any], truths: dict[str, Any] | None
                 ) -> list[tuple[str, int, float, str]]:
    """``(recording, frame, units, why)`` of every frame that lost anything under a check."""
    out: list[tuple[str, int, float, str]] = []
    recs = details.get("recordings") or {}
    for rec, info in recs.items() if isinstance(recs, dict) else []:
        rows = (info or {}).get("frames") if isinstance(info, dict) else None
        for f in rows or []:
            if not isinstance(f, dict) or not isinstance(f.get("frame"), int):
                continue
            if "misses" in f or "detections" in f:
                truth = f.get("truth") or _truth_rows(truths, str(rec), f["frame"])
                units, words = match_frame_units(f, truth)
                if units > EPS:
                    out.append((str(rec), f["frame"], units, "; ".join(words)))
            elif f.get("passed") is False:
                out.append((str(rec), f["frame"], 1.0, str(f.get("why") or f.get("error")
                                                            or "failed")))
    if check != "pink":  # the bonus's rows say what was read, not what was wrong
        for row in details.get("labels") or []:
            if isinstance(row, dict) and row.get("correct") is False and "frame" in row:
                out.append((str(row.get("recording")), int(row["frame"]), 1.0,
                            f"labelled {row.get('label') or 'nothing'}, it is {row.get('truth')}"))
    for row in details.get("marker_frames") or []:
        if isinstance(row, dict) and _num(row.get("bad")) > 0 and "frame" in row:
            out.append((str(row.get("recording")), int(row["frame"]), _num(row["bad"]),
                        f"{int(_num(row['bad']))} of {int(_num(row.get('markers')))} markers "
                        "not upright in the input frame"))
    return out


def frame_costs(results: dict[str, Any], truths: dict[str, Any] | None = None,
                bonus: set[str] | None = None) -> Ledger:
    """Share each check's lost points among its frames.

    Args:
        results: The results document (each test's ``extra_data.details``).
        truths: The graded recordings (``RecordingTruth`` by name), for details that leave the
            truth out (a self-check).
        bonus: Check ids of bonus checks, whose points are never lost (default: ``pink``).

    Returns:
        The ledger: frames that cost anything, costliest first (then by recording and frame),
        and every check that lost points with the part its frames carry.
    """
    bonus = {"pink"} if bonus is None else bonus
    by_frame: dict[tuple[str, int], list[Cost]] = defaultdict(list)
    checks = []
    for t in results.get("tests") or []:
        if not isinstance(t, dict):
            continue
        extra = t.get("extra_data") or {}
        check = str(extra.get("check") or (t.get("tags") or [""])[-1] or t.get("name"))
        lost = _num(t.get("max_score")) - _num(t.get("score"))
        details = extra.get("details") or {}
        if lost <= EPS or check in bonus or not isinstance(details, dict):
            continue
        name = str(t.get("name") or check)
        loss = CheckLoss(check, name, lost)
        checks.append(loss)
        units = _frame_units(check, details, truths)
        total = sum(u for _, _, u, _ in units)
        if total <= EPS:
            continue
        merged: dict[tuple[str, int], list[tuple[float, str]]] = defaultdict(list)
        for rec, frame, u, why in units:
            merged[(rec, frame)].append((u, why))
        for key, parts in merged.items():
            u = sum(p for p, _ in parts)
            cost = Cost(check, name, lost * u / total, "; ".join(w for _, w in parts if w), u)
            by_frame[key].append(cost)
            loss.in_frames += cost.points
            loss.frames += 1
    frames = []
    for (rec, frame), costs in by_frame.items():
        costs.sort(key=lambda c: (-c.points, c.check))
        frames.append(FrameCost(rec, frame, costs))
    frames.sort(key=lambda f: (-round(f.lost, 9), f.recording, f.frame))
    return Ledger(frames, checks)
