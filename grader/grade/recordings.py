"""The recordings a grade runs on: found, decoded for the parent, cached as the worker's input frames."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from grader.grade.setting import Setting
from grader.recordings.decoded import FrameTruth, RecordingTruth
from grader.resources import cache_dir, recordings_dir

if TYPE_CHECKING:
    from grader.options import GradeOptions
    from grader.progress import Progress


@dataclass
class GradedRecording:
    """A recording ready to grade: the parent's truth and the worker's input frames."""

    truth: RecordingTruth
    frames_dir: Path
    fix: Any = None  # recordings.truthfix.Applied: what NAME.truth-fix.yaml changed, if any


def frame_root(opts: GradeOptions) -> Path:
    """The frame cache's root: the batch's shared one (``--frame-cache``), else the user cache's."""
    root = opts.frame_cache or (cache_dir() / "frames")
    root.mkdir(parents=True, exist_ok=True)
    return root


def recording_paths(opts: GradeOptions, progress: Progress | None = None,
                    ) -> list[tuple[str, Path, Path | None]]:
    """The recordings to grade on: ``(name, path, truth_path)``.

    ``--bags DIR`` takes every recording in DIR that has truth. Otherwise the rubric's list:
    by default the 1280x720 copies, rendered into the cache on first use; with ``--quick``
    the bundled 320x180 ones. A name with no synthetic scene falls back to the bundled copy.

    Args:
        opts: The options.
        progress: Shows the rendering of a recording not in the cache yet.

    Returns:
        The recordings, in rubric order.
    """
    from grader.recordings.catalog import find_recordings
    from grader.recordings.generate import ensure_full, is_full_current
    from grader.recordings.scenes import SPECS

    if opts.bags is not None:
        found = find_recordings(opts.bags)
        return [(r.name, r.path, r.truth_path) for r in found if r.truth_path is not None]
    by_name = {r.name: r for r in find_recordings(recordings_dir())}
    out = []
    for name in opts.rubric.recordings:
        if not opts.quick and name in SPECS:
            if progress is not None and not is_full_current(name):
                progress.step("render", f"{name} at 1280x720 (first use; later runs reuse it)")
            path = ensure_full(name, progress=progress.frame if progress else None)
            out.append((name, path, path.parent / f"{name}.truth.json"))
        elif name in by_name:
            r = by_name[name]
            out.append((r.name, r.path, r.truth_path))
    return out


def load_recording(
    name: str, path: Path, truth_path: Path | None, topic: str, frame_root: Path,
    progress=None, seconds: dict[str, float] | None = None,
) -> GradedRecording:
    """Decode a recording for the parent (clouds, truth, point labels) and cache worker inputs.

    ``seconds["labels"]`` (when given) accumulates the time spent on labels.
    """
    from grader.recordings.cloud import decode_cloud
    from grader.recordings.framecache import cache_dir_for, cached_frames, iter_cached_frames
    from grader.recordings.labels import label_points
    from grader.recordings.parsedcache import ParsedWriter, load_parsed, parsed_root
    from grader.recordings.pointindex import finite_rows
    from grader.recordings.truthfix import load_fixed_truth

    truth, fix = load_fixed_truth(truth_path) if truth_path else (None, None)
    cached = load_parsed(name, path, topic, truth, truth_path, parsed_root(frame_root))
    if cached is not None:
        return GradedRecording(cached, cached_frames(path, frame_root, topic), fix)
    by_stamp = truth.by_stamp() if truth else {}
    frames = []
    writer = ParsedWriter(path, topic, truth_path, parsed_root(frame_root))
    try:
        # Each message is decoded as the frame cache is written (the next one decompressing
        # meanwhile), or from the cache when it exists: the recording is decompressed once.
        for msg in iter_cached_frames(path, frame_root, topic):
            cloud = decode_cloud(msg)
            tf = by_stamp.get(msg.stamp_ns)
            plane_idx = cyl_idx = None
            t0 = time.monotonic()
            if tf is not None:
                plane_idx, cyl_idx = label_points(cloud.xyz, tf)
            if seconds is not None:
                seconds["labels"] = round(seconds.get("labels", 0.0) + time.monotonic() - t0, 4)
            # No point index here: most grades never search the whole cloud, so a check makes
            # it on first use (checks.common.frame_index) and the derived cache keeps it.
            # Counted here, where the thread waits for decompression anyway (the report's).
            finite = int(np.count_nonzero(finite_rows(cloud.xyz)))
            fr = FrameTruth(msg.index, msg.stamp_ns, cloud, tf, plane_idx, cyl_idx, finite=finite)
            frames.append(fr)
            writer.add(fr)
            if progress is not None:  # (task, done, total): frames decoded so far
                progress(f"decode {name}", len(frames), len(truth.frames) if truth else 0)
        rec = RecordingTruth(name, str(path), frames)
        writer.finish(rec)
    finally:
        writer.discard()
    return GradedRecording(rec, cache_dir_for(path, frame_root, topic), fix)


def load_recordings(setting: Setting) -> dict[str, GradedRecording]:
    """Every recording graded on (:func:`recording_paths`), decoded, by name in rubric order.

    Args:
        setting: The grade's setting (``seconds["labels"]`` and ``["decode"]`` add up here).

    Returns:
        The recordings.
    """
    t0 = time.monotonic()
    root = frame_root(setting.opts)
    out = {}
    for name, path, truth_path in recording_paths(setting.opts, setting.progress):
        setting.progress.step("decode", name)
        out[name] = load_recording(name, path, truth_path, setting.rubric.topic, root,
                                   progress=setting.progress.frame, seconds=setting.seconds)
    setting.timed("decode", t0)
    return out


@dataclass
class TimingFrames:
    """The timing frames: the full-resolution recording the node's speed is measured on.

    ``frames_dir`` is None when the rubric names no timing recording; ``name`` is the timing
    run's name in the evidence (``timing:NAME``), ``stamps`` the frames' stamps in order.
    """

    frames_dir: Path | None = None
    name: str | None = None
    stamps: list[int] = field(default_factory=list)


def timing_frames(setting: Setting) -> TimingFrames:
    """The rubric's timing frames, written into the frame cache when they are not there yet.

    Args:
        setting: The grade's setting.

    Returns:
        The timing frames (none when the rubric names no timing recording).
    """
    from grader.recordings.framecache import cached_frames, complete_cache
    from grader.recordings.generate import ensure_full

    rubric = setting.rubric
    name = rubric.timing.get("recording")
    if not name:
        return TimingFrames()
    t0 = time.monotonic()
    setting.progress.step("timing", f"full-resolution {name}")
    path = ensure_full(name)
    nframes = int(rubric.timing.get("frames", 8))
    root, topic = frame_root(setting.opts), rubric.topic
    # The whole recording's cache when a graded recording wrote it, else only the frames
    # timed (the rest would be decompressed and written for nothing).
    frames_dir = complete_cache(path, root, topic) or cached_frames(path, root, topic, nframes)
    # The cached frame headers hold the stamps: no need to decompress the clouds again.
    stamps = []
    for header in sorted(frames_dir.glob("[0-9]*.json"))[:nframes]:
        stamps.append(int(json.loads(header.read_text())["stamp_ns"]))
    setting.timed("decode", t0)
    return TimingFrames(frames_dir, f"timing:{name}", stamps)


def first_frame_colours(recordings: dict[str, GradedRecording]) -> dict[str, set[str]]:
    """Per recording, the colours of the truth cylinders in its first frame."""
    out = {}
    for name, rec in recordings.items():
        first = next((f for f in rec.truth.frames if f.index == 0), None)
        if first is not None and first.truth is not None:
            out[name] = {c.color for c in first.truth.cylinders}
    return out
