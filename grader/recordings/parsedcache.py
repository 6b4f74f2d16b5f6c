"""The parent's side of the frame cache: decoded clouds and point labels, kept once per batch.

Worker inputs (``framecache``) hold only what a node may see. This cache holds what only the
grader may see — truth-derived point labels — so it lives in a sibling folder that the
sandbox lists as forbidden.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from grader.evidence import FrameTruth, RecordingTruth
from grader.recordings.framecache import cache_key, fingerprint
from grader.recordings.model import Cloud
from grader.recordings.truth import Truth
from grader.recordings.truthfix import fix_path_for

FORMAT = "parsed-cache/1"


def parsed_root(frame_root: Path) -> Path:
    """The truth-side cache folder beside a frame cache root (never given to a worker)."""
    return frame_root.with_name(frame_root.name + "-truth")


def _key(path: Path, topic: str, truth_path: Path | None) -> str:
    h = hashlib.sha256(cache_key(fingerprint(path, topic)).encode())
    h.update(FORMAT.encode())
    if truth_path is not None:
        h.update(Path(truth_path).read_bytes())
        fix = fix_path_for(Path(truth_path))  # a changed fix changes the truth and the labels
        if fix.is_file():
            h.update(b"truth-fix\0" + fix.read_bytes())
    # Labels depend on the labeller's code: a change there must not reuse stale labels.
    h.update(Path(__file__).with_name("labels.py").read_bytes())
    return h.hexdigest()


def load_parsed(
    name: str, path: Path, topic: str, truth: Truth | None, truth_path: Path | None, root: Path
) -> RecordingTruth | None:
    """The cached decoded recording, or None when there is none (or it is stale)."""
    f = root / f"{_key(path, topic, truth_path)}.npz"
    if not f.is_file():
        return None
    try:
        with np.load(f, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            by_stamp = truth.by_stamp() if truth else {}
            frames = []
            for i, m in enumerate(meta["frames"]):
                rgb = z[f"rgb{i}"] if m["has_rgb"] else None
                cloud = Cloud(z[f"xyz{i}"], rgb, m["height"], m["width"], m["stamp_ns"], m["frame_id"])
                plane = z[f"plane{i}"] if m["labels"] else None
                cyl = z[f"cyl{i}"] if m["labels"] else None
                frames.append(FrameTruth(m["index"], m["stamp_ns"], cloud,
                                         by_stamp.get(m["stamp_ns"]), plane, cyl))
    except (OSError, ValueError, KeyError):
        return None
    return RecordingTruth(name, str(path), frames)


def save_parsed(rec: RecordingTruth, path: Path, topic: str, truth_path: Path | None, root: Path) -> None:
    """Store a decoded recording atomically (concurrent batch children may race; last wins)."""
    root.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    metas = []
    for i, fr in enumerate(rec.frames):
        arrays[f"xyz{i}"] = fr.cloud.xyz
        if fr.cloud.rgb is not None:
            arrays[f"rgb{i}"] = fr.cloud.rgb
        labels = fr.plane_index is not None and fr.cylinder_index is not None
        if labels:
            arrays[f"plane{i}"] = fr.plane_index
            arrays[f"cyl{i}"] = fr.cylinder_index
        metas.append({"index": fr.index, "stamp_ns": fr.stamp_ns, "height": fr.cloud.height,
                      "width": fr.cloud.width, "frame_id": fr.cloud.frame_id,
                      "has_rgb": fr.cloud.rgb is not None, "labels": labels})
    arrays["meta"] = np.array(json.dumps({"format": FORMAT, "frames": metas}))
    fd, tmp = tempfile.mkstemp(dir=root, suffix=".part")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, root / f"{_key(path, topic, truth_path)}.npz")
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
