"""``grader truth review``: every frame of a recording pictured with its truth, doubts flagged."""

from __future__ import annotations

import argparse
import colorsys
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from grader.pictures.camera import fit_camera
from grader.pictures.frames import anchor, encode, truth_overlay
from grader.recordings import RecordingError
from grader.recordings.decoded import FrameTruth
from grader.recordings.model import DEFAULT_TOPIC
from grader.recordings.truth import Truth, truth_path_for
from grader.recordings.truthfix import Applied, fix_path_for, load_fixed_truth
from grader.report.page import env, style, write

MIN_VISIBLE = 200  # the rubric's min_visible_points: a cylinder with fewer is not graded
FEW_POINTS = 2 * MIN_VISIBLE  # flagged: near the cut-off, a noisy frame may lose it entirely
MIN_LABELLED = 20  # labelled points in this cloud below which the cylinder is hardly there
STILL = 12.0  # mean grey difference (0-255) of two 80x45 views under which the camera barely moved
SAME_PLACE = 0.30  # metres: a cylinder this close in the next frame is the same one
LEVEL_DEG = 25.0  # a floor/ceiling/table tilted more than this from level may be a wall
PINK_S, PINK_H = 0.28, 330.0  # a red-ish mean this saturated, or this low in hue, reads as pink
HUES = {"green": (75.0, 165.0), "blue": (195.0, 265.0)}


class ReviewError(RecordingError):
    """The review cannot be written."""


@dataclass
class FrameReview:
    """One frame of the review: its picture, its cylinders and what looks doubtful."""

    index: int
    stamp_ns: int
    flags: list[str] = field(default_factory=list)
    cylinders: list[dict[str, Any]] = field(default_factory=list)
    planes: list[dict[str, Any]] = field(default_factory=list)
    picture: dict[str, Any] | None = None
    excluded: bool = False


def _thumb(ft: FrameTruth) -> np.ndarray | None:
    c = ft.cloud
    if c.rgb is None or c.height < 2 or c.height * c.width != len(c.xyz):
        return None
    img = np.asarray(c.rgb).reshape(c.height, c.width, 3).mean(axis=2)
    sy, sx = max(1, c.height // 45), max(1, c.width // 80)
    return img[::sy, ::sx][:45, :80]


def _hsv(rgb: np.ndarray) -> tuple[float, float, float]:
    h, s, v = colorsys.rgb_to_hsv(*(float(x) / 255.0 for x in rgb))
    return h * 360.0, s, v


def colour_doubt(color: str, rgb: np.ndarray) -> str | None:
    """Why a cylinder's measured mean colour makes its truth colour doubtful, or None.

    Args:
        color: The sidecar's colour.
        rgb: Mean R, G, B (0-255) of the cylinder's points.

    Returns:
        One sentence, or None when the colour is plainly the sidecar's.
    """
    h, s, v = _hsv(rgb)
    seen = f"mean H {h:.0f}°, S {s:.2f}, V {v:.2f}"
    if color in HUES:
        lo, hi = HUES[color]
        return None if lo <= h <= hi else f"said {color}, but its points measure {seen}"
    if not (h >= 290.0 or h <= 25.0):
        return f"said {color}, but its points measure {seen}"
    # The real red cylinder measures H 335-342, S 0.17-0.23; pink sits lower in hue and
    # deeper in saturation. Between the two, a reference's guess may be wrong either way.
    pinkish = s >= PINK_S or h < PINK_H
    if abs(s - PINK_S) < 0.03 or abs(h - PINK_H) < 3.0:
        return f"red or pink? its points measure {seen}, between the two"
    if (color == "pink") != pinkish:
        return f"said {color}, but its points measure {seen}, which reads as " + (
            "pink" if pinkish else "red")
    return None


def _plane_doubt(kind: str, coeffs: list[float], k: int) -> str | None:
    n = np.asarray(coeffs[:3], float)
    norm = float(np.linalg.norm(n))
    if not norm or not math.isfinite(norm):
        return f"{kind}#{k} has no normal"
    tilt = math.degrees(math.acos(min(1.0, abs(float(n[1])) / norm)))
    if kind in ("floor", "ceiling", "table") and tilt > LEVEL_DEG:
        return f"{kind}#{k} is {tilt:.0f}° off level: a wall taken for the {kind}?"
    if kind == "wall" and tilt < LEVEL_DEG:
        return f"wall#{k} is level ({tilt:.0f}° off): a floor or table taken for a wall?"
    return None


def review_frames(frames: list[FrameTruth], excluded: list[int] | None = None
                  ) -> list[FrameReview]:
    """Flag what looks wrong in a recording's truth, frame by frame.

    Flags: a cylinder with few visible points (or hardly any in the cloud); a cylinder present
    in one frame and missing in the next though the view barely changed; a colour its points
    do not support (red and pink when washed out); a floor, ceiling or table that is not level
    (a wall?) and a wall that is.

    Args:
        frames: The recording's frames with (corrected) truth and point labels.
        excluded: Frame numbers the truth fix excludes.

    Returns:
        One review per frame, in order.
    """
    out: list[FrameReview] = []
    prev: FrameTruth | None = None
    prev_thumb = None
    for ft in frames:
        fr = FrameReview(ft.index, ft.stamp_ns, excluded=ft.index in (excluded or []))
        thumb = _thumb(ft)
        if ft.truth is None:
            fr.flags.append("excluded by the truth fix" if fr.excluded else "no truth for this frame")
            out.append(fr)
            prev, prev_thumb = None, thumb
            continue
        ci = None if ft.cylinder_index is None else np.asarray(ft.cylinder_index)
        for j, cy in enumerate(ft.truth.cylinders):
            sel = ci == j if ci is not None else None
            n = int(sel.sum()) if sel is not None else None
            row = {"index": j, "color": cy.color, "radius_cm": round(cy.radius * 100, 1),
                   "x": round(cy.center[0], 2), "z": round(cy.center[2], 2),
                   "visible_points": cy.visible_points, "labelled": n}
            if cy.visible_points < FEW_POINTS:
                fr.flags.append(f"cylinder {j} ({cy.color}) has only {cy.visible_points} visible "
                                f"points (not graded under {MIN_VISIBLE})")
            elif n is not None and n < MIN_LABELLED:
                fr.flags.append(f"cylinder {j} ({cy.color}): only {n} points of this cloud lie "
                                "on it: is it there?")
            if sel is not None and n and ft.cloud.rgb is not None:
                rgb = np.asarray(ft.cloud.rgb)[sel].astype(float).mean(axis=0)
                row["hsv"] = [round(v, 2) for v in _hsv(rgb)]
                doubt = colour_doubt(cy.color, rgb)
                if doubt:
                    fr.flags.append(f"cylinder {j}: {doubt}")
            fr.cylinders.append(row)
        for k, pl in enumerate(ft.truth.planes):
            fr.planes.append({"kind": pl.kind, "coeffs": [round(float(c), 3) for c in pl.coeffs]})
            doubt = _plane_doubt(pl.kind, pl.coeffs, k)
            if doubt:
                fr.flags.append(doubt)
        if prev is not None and prev.truth is not None and thumb is not None \
                and prev_thumb is not None and thumb.shape == prev_thumb.shape:
            moved = float(np.abs(thumb - prev_thumb).mean())
            if moved < STILL:
                fr.flags += _vanished(prev, ft, moved)
        out.append(fr)
        prev, prev_thumb = ft, thumb
    return out


def _vanished(a: FrameTruth, b: FrameTruth, moved: float) -> list[str]:
    flags = []
    for first, second, verb in ((a, b, "is missing here"), (b, a, "appears here")):
        for cy in first.truth.cylinders:
            near = [c for c in second.truth.cylinders if c.color == cy.color and math.dist(
                (c.center[0], c.center[2]), (cy.center[0], cy.center[2])) <= SAME_PLACE]
            if not near:
                where = f"x {cy.center[0]:.2f}, z {cy.center[2]:.2f}"
                other = first.index if verb == "is missing here" else b.index
                flags.append(f"the {cy.color} cylinder at {where} (frame {other}) {verb}, "
                             f"though the view barely changed (mean difference {moved:.0f}/255)")
    return flags


def load_frames(recording: Path, truth: Truth, topic: str) -> list[FrameTruth]:
    """Decode a recording and label its points with the (corrected) truth."""
    from grader.recordings.cloud import decode_cloud
    from grader.recordings.labels import label_points
    from grader.recordings.reader import read_clouds

    by_stamp = truth.by_stamp()
    frames = []
    for msg in read_clouds(recording, topic):
        cloud = decode_cloud(msg)
        tf = by_stamp.get(msg.stamp_ns)
        pl = cy = None
        if tf is not None:
            pl, cy = label_points(cloud.xyz, tf)
        frames.append(FrameTruth(msg.index, msg.stamp_ns, cloud, tf, pl, cy))
    return frames


def write_review(recording: Path, topic: str = DEFAULT_TOPIC, out: Path | None = None) -> Path:
    """Write ``RECORDING.truth-review.html`` beside the sidecar.

    Args:
        recording: The recording (folder, ``.mcap`` or ``.bag``) with ``NAME.truth.json``.
        topic: The cloud topic.
        out: Where to write instead (default: beside the sidecar).

    Returns:
        The page's path.

    Raises:
        ReviewError: There is no sidecar, or the recording or the fix cannot be read.
    """
    recording = Path(recording)
    truth_path = truth_path_for(recording)
    if not truth_path.is_file():
        raise ReviewError(f"{truth_path}: no truth sidecar to review (grader truth make first)")
    try:
        truth, fix = load_fixed_truth(truth_path)
        frames = load_frames(recording, truth, topic)
    except RecordingError as exc:
        raise ReviewError(str(exc)) from exc
    reviews = review_frames(frames, fix.excluded_frames if fix else [])
    cam = fit_camera(frames[0].cloud) if frames else None
    for ft, rv in zip(frames, reviews):
        uri, w, h, n = encode(ft, truth_overlay(ft, rv.flags[:1], cam), cam)
        rv.picture = {"uri": uri, "width": w, "height": h, "bytes": n, "recording": recording.name,
                      "frame": ft.index, "anchor": anchor(recording.name, ft.index),
                      "lost": 0, "why": [], "note": ""}
    name = truth_path.name[: -len(".truth.json")]
    path = Path(out) if out else truth_path.with_name(f"{name}.truth-review.html")
    html = env().get_template("truth-review.html.j2").render(
        name=name, recording=str(recording), sidecar=str(truth_path), source=truth.source,
        fix_path=str(fix_path_for(truth_path)), fix=fix.to_dict() if isinstance(fix, Applied)
        else None, frames=reviews, flagged=[r for r in reviews if r.flags], style=style(),
        messages=len(frames), truth_frames=len(truth.frames))
    write(path, html)
    return path


def cli_truth_review(args: argparse.Namespace) -> int:
    """``grader truth review RECORDING [--topic T] [--out FILE]``.

    Returns:
        0 when the page was written, 2 when the recording or its truth cannot be read.
    """
    try:
        path = write_review(Path(args.recording), getattr(args, "topic", None) or DEFAULT_TOPIC,
                            Path(args.out) if getattr(args, "out", None) else None)
    except RecordingError as exc:
        print(f"grader truth review: {exc}", file=sys.stderr)
        return 2
    print(f"truth review: {path}")
    return 0
