"""A TA's corrections to a truth sidecar (``NAME.truth-fix.yaml``), applied wherever truth is read.

The file sits beside ``NAME.truth.json``::

    exclude_frames: [3, 7]         # frames not graded at all
    cylinders:
      - {frame: 4, index: 1, color: red}     # this cylinder is red
      - {frame: all, was: pink, color: red}  # every "pink" cylinder is red
      - {frame: [5, 6], index: 0, drop: true}  # not a cylinder: drop it
    note: "frame 3 is motion-blurred"

Frame numbers are positions on the recording's topic from 0 (as the report and
``grader truth review`` number them); ``index`` is the cylinder's number within the frame as the
review labels it; ``was`` picks cylinders by their sidecar colour instead.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from grader.recordings import RecordingError
from grader.recordings.truth import COLORS, Truth, TruthFrame
from grader.yamlfile import load_yaml

SUFFIX = ".truth-fix.yaml"


@dataclass
class CylinderFix:
    """One correction: which cylinders (frames and index or colour) and what to do."""

    frames: list[int] | None  # None: every frame
    index: int | None = None
    was: str | None = None
    color: str | None = None
    drop: bool = False

    def picks(self, frame: int, index: int, color: str) -> bool:
        """Whether this correction is about cylinder ``index`` (of ``color``) in ``frame``."""
        if self.frames is not None and frame not in self.frames:
            return False
        if self.index is not None and index != self.index:
            return False
        return self.was is None or color == self.was


@dataclass
class TruthFix:
    """A parsed ``NAME.truth-fix.yaml``."""

    path: str
    exclude_frames: list[int] = field(default_factory=list)
    cylinders: list[CylinderFix] = field(default_factory=list)
    note: str = ""


@dataclass
class Applied:
    """What applying a fix changed: said in ``results.json`` and on the review page."""

    file: str
    excluded_frames: list[int] = field(default_factory=list)
    recoloured: list[str] = field(default_factory=list)  # "frame 4 cylinder 1: pink -> red"
    dropped: list[str] = field(default_factory=list)  # "frame 5 cylinder 0 (green)"
    unmatched: list[str] = field(default_factory=list)  # corrections about nothing: typos?
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able summary."""
        return {"file": self.file, "excluded_frames": list(self.excluded_frames),
                "recoloured": list(self.recoloured), "dropped": list(self.dropped),
                "unmatched": list(self.unmatched), "note": self.note}


def fix_path_for(truth_path: Path) -> Path:
    """``NAME.truth-fix.yaml`` beside ``NAME.truth.json`` (which may not exist)."""
    truth_path = Path(truth_path)
    name = truth_path.name
    stem = name[: -len(".truth.json")] if name.endswith(".truth.json") else truth_path.stem
    return truth_path.with_name(stem + SUFFIX)


def _frames(value: Any, where: str, path: Path) -> list[int] | None:
    if value == "all":
        return None
    items = value if isinstance(value, list) else [value]
    if not items or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0
                            for v in items):
        raise RecordingError(f"{path}: {where}: frame must be a frame number, a list of them, "
                             "or all")
    return [int(v) for v in items]


def _color(value: Any, where: str, path: Path) -> str:
    if value not in COLORS:
        raise RecordingError(f"{path}: {where}: colour must be one of {', '.join(COLORS)}")
    return str(value)


def load_fix(path: Path) -> TruthFix:
    """Read and validate a truth-fix file.

    Args:
        path: The ``NAME.truth-fix.yaml``.

    Returns:
        The corrections.

    Raises:
        RecordingError: The file cannot be read or says something this format does not.
    """
    path = Path(path)
    try:
        doc = load_yaml(path.read_text(encoding="utf-8")) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise RecordingError(f"{path}: cannot read the truth fix: {exc}") from exc
    if not isinstance(doc, dict):
        raise RecordingError(f"{path}: a truth fix is a mapping (exclude_frames, cylinders, note)")
    unknown = set(doc) - {"exclude_frames", "cylinders", "note"}
    if unknown:
        raise RecordingError(f"{path}: unknown key(s) {', '.join(sorted(map(str, unknown)))}")
    fix = TruthFix(str(path), note=str(doc.get("note") or ""))
    excl = doc.get("exclude_frames")
    if excl == "all":
        raise RecordingError(f"{path}: exclude_frames: to grade none of it, remove the recording")
    fix.exclude_frames = _frames(excl, "exclude_frames", path) or [] if excl not in (None, []) else []
    for i, c in enumerate(doc.get("cylinders") or []):
        where = f"cylinders[{i}]"
        if not isinstance(c, dict) or "frame" not in c:
            raise RecordingError(f"{path}: {where}: needs frame (a number, a list, or all)")
        bad = set(c) - {"frame", "index", "was", "color", "drop"}
        if bad:
            raise RecordingError(f"{path}: {where}: unknown key(s) {', '.join(sorted(map(str, bad)))}")
        index = c.get("index")
        if index is not None and (not isinstance(index, int) or isinstance(index, bool) or index < 0):
            raise RecordingError(f"{path}: {where}: index must be a cylinder number from 0")
        if index is None and c.get("was") is None:
            raise RecordingError(f"{path}: {where}: say which cylinder: index or was (its colour)")
        drop = c.get("drop", False)
        if not isinstance(drop, bool):
            raise RecordingError(f"{path}: {where}: drop must be true or false")
        if drop == (c.get("color") is not None):
            raise RecordingError(f"{path}: {where}: give either color or drop: true")
        fix.cylinders.append(CylinderFix(
            _frames(c["frame"], where, path), index,
            _color(c["was"], where, path) if c.get("was") is not None else None,
            _color(c["color"], where, path) if c.get("color") is not None else None, drop))
    return fix


def apply_fix(truth: Truth, fix: TruthFix) -> tuple[Truth, Applied]:
    """The truth with the corrections made (the input is not changed).

    Frame numbers are positions in stamp order, which is the recording's order on its topic
    (every sidecar has one frame per message).

    Args:
        truth: The sidecar as written.
        fix: The TA's corrections.

    Returns:
        ``(corrected truth, what changed)``; excluded frames are left out of the truth, so
        grading treats them as frames without truth.
    """
    done = Applied(fix.path, note=fix.note)
    frames: list[TruthFrame] = []
    for n, tf in enumerate(sorted(truth.frames, key=lambda f: f.stamp_ns)):
        if n in fix.exclude_frames:
            done.excluded_frames.append(n)
            continue
        tf = copy.deepcopy(tf)
        kept = []
        for j, cyl in enumerate(tf.cylinders):
            fx = next((c for c in fix.cylinders if c.picks(n, j, cyl.color)), None)
            if fx is not None and fx.drop:
                done.dropped.append(f"frame {n} cylinder {j} ({cyl.color})")
                continue
            if fx is not None and fx.color and fx.color != cyl.color:
                done.recoloured.append(f"frame {n} cylinder {j}: {cyl.color} -> {fx.color}")
                cyl.color = fx.color
            kept.append(cyl)
        tf.cylinders = kept
        frames.append(tf)
    # A correction that picks nothing is most likely a wrong frame or index: say so, since
    # grading goes on against a truth the TA believes corrected.
    n_frames = len(truth.frames)
    done.unmatched += [f"exclude_frames: frame {n} (the recording has {n_frames})"
                       for n in fix.exclude_frames if n >= n_frames]
    for k, fx in enumerate(fix.cylinders):
        if not any(fx.picks(n, j, cyl.color)
                   for n, tf in enumerate(sorted(truth.frames, key=lambda f: f.stamp_ns))
                   if n not in fix.exclude_frames for j, cyl in enumerate(tf.cylinders)):
            done.unmatched.append(f"cylinders entry {k + 1} picks no cylinder")
    return Truth(frames, truth.topic, truth.frame_id, truth.source), done


def load_fixed_truth(truth_path: Path) -> tuple[Truth, Applied | None]:
    """Read a sidecar and apply ``NAME.truth-fix.yaml`` when there is one.

    Args:
        truth_path: ``NAME.truth.json``.

    Returns:
        ``(truth, what the fix changed or None)``.

    Raises:
        RecordingError: The sidecar or the fix cannot be read.
    """
    from grader.recordings.truth import load_truth

    truth = load_truth(truth_path)
    fix_path = fix_path_for(truth_path)
    if not fix_path.is_file():
        return truth, None
    return apply_fix(truth, load_fix(fix_path))
