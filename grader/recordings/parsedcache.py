"""The parent's side of the frame cache: decoded clouds and point labels, kept once per batch.

Worker inputs (``framecache``) hold only what a node may see. This cache holds what only the
grader may see — truth-derived point labels — so it lives in a sibling folder that the
sandbox lists as forbidden.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from grader.recordings.decoded import FrameTruth, RecordingTruth
from grader.recordings.derivedcache import FrameStore
from grader.recordings.framecache import cache_key, fingerprint
from grader.recordings.model import Cloud
from grader.recordings.truth import Truth
from grader.recordings.truthfix import fix_path_for
from grader.resources import touch

FORMAT = "parsed-cache/3"
META = "meta.json"
DERIVED = "derived"  # the checks' per-frame arrays (derivedcache), added by later grades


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
    # Labels and the point index depend on their code: a change must not reuse stale ones.
    for module in ("labels.py", "pointindex.py"):
        h.update(Path(__file__).with_name(module).read_bytes())
    return h.hexdigest()


def load_parsed(
    name: str, path: Path, topic: str, truth: Truth | None, truth_path: Path | None, root: Path
) -> RecordingTruth | None:
    """The cached decoded recording, or None when there is none (or it is stale).

    The arrays are memory-mapped read-only, so a second grade reads only what its checks use.
    """
    folder = root / _key(path, topic, truth_path)
    try:
        meta = json.loads((folder / META).read_text("utf-8"))
        if meta.get("format") != FORMAT:
            return None
        by_stamp = truth.by_stamp() if truth else {}

        def arr(n: str) -> np.ndarray:
            a = np.load(folder / f"{n}.npy", mmap_mode="r", allow_pickle=False)
            return a.view(np.ndarray)  # a plain read-only array over the mapping

        frames = []
        for i, m in enumerate(meta["frames"]):
            rgb = arr(f"rgb{i}") if m["has_rgb"] else None
            xyz = arr(f"xyz{i}")
            cloud = Cloud(xyz, rgb, m["height"], m["width"], m["stamp_ns"], m["frame_id"])
            plane = arr(f"plane{i}") if m["labels"] else None
            cyl = arr(f"cyl{i}") if m["labels"] else None
            finite = m.get("finite")
            frames.append(FrameTruth(m["index"], m["stamp_ns"], cloud,
                                     by_stamp.get(m["stamp_ns"]), plane, cyl,
                                     finite=finite if isinstance(finite, int) else None,
                                     store=FrameStore(folder / DERIVED, i)))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    touch(folder)  # used now: pruned after the less recently used ones
    return RecordingTruth(name, str(path), frames)


class ParsedWriter:
    """Writes a decoded recording into the parsed cache frame by frame; installed whole at the end.

    Frames are written as they are decoded (on a cold grade the decoding thread waits for
    decompression anyway), into a private folder renamed into place by :meth:`finish`, so a
    reader never sees half of it; when concurrent batch children race, the first rename wins.
    """

    def __init__(self, path: Path, topic: str, truth_path: Path | None, root: Path) -> None:
        """Args: the recording, its topic and truth file (they key the folder); the cache root."""
        root.mkdir(parents=True, exist_ok=True)
        self.source = fingerprint(path, topic)  # what `grader cache prune` checks it against
        self.dest = root / _key(path, topic, truth_path)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.dest.name}.", suffix=".part", dir=root))
        self.metas: list[dict] = []

    def add(self, fr: FrameTruth) -> None:
        """Write one frame's cloud and point labels (frames in recording order).

        The frame's arrays are then replaced by read-only mappings of the files written, as
        :func:`load_parsed` gives them: a first grade holds no more of its frames in memory
        than a regrade does (the mappings stay valid when the folder is renamed, or removed
        because another grade stored the recording first).
        """
        i = len(self.metas)
        arrays = {"xyz": fr.cloud.xyz}
        if fr.cloud.rgb is not None:
            arrays["rgb"] = fr.cloud.rgb
        labels = fr.plane_index is not None and fr.cylinder_index is not None
        if labels:
            arrays["plane"] = fr.plane_index
            arrays["cyl"] = fr.cylinder_index
        mapped = {}
        for n, a in arrays.items():
            path = self.tmp / f"{n}{i}.npy"
            np.save(path, np.ascontiguousarray(a), allow_pickle=False)
            mapped[n] = np.load(path, mmap_mode="r", allow_pickle=False).view(np.ndarray)
        fr.cloud.xyz = mapped["xyz"]
        fr.cloud.rgb = mapped.get("rgb")
        if labels:
            fr.plane_index, fr.cylinder_index = mapped["plane"], mapped["cyl"]
        self.metas.append({"index": fr.index, "stamp_ns": fr.stamp_ns, "height": fr.cloud.height,
                           "width": fr.cloud.width, "frame_id": fr.cloud.frame_id,
                           "has_rgb": fr.cloud.rgb is not None, "labels": labels,
                           "finite": fr.finite})

    def finish(self, rec: RecordingTruth) -> None:
        """Install the folder and give each frame of ``rec`` its derived store there.

        What this grade's checks derive (point indexes among them) then serves the next grade.
        """
        try:
            (self.tmp / META).write_text(json.dumps({"format": FORMAT, "frames": self.metas,
                                                     "source": self.source}), "utf-8")
            try:
                os.rename(self.tmp, self.dest)
            except OSError:  # another grade stored it first: keep that one
                pass
            if self.dest.is_dir():
                for i, fr in enumerate(rec.frames):
                    fr.store = FrameStore(self.dest / DERIVED, i)
        finally:
            self.discard()

    def discard(self) -> None:
        """Drop what was written and not installed (nothing, after :meth:`finish`)."""
        shutil.rmtree(self.tmp, ignore_errors=True)


def save_parsed(rec: RecordingTruth, path: Path, topic: str, truth_path: Path | None, root: Path) -> None:
    """Store a decoded recording: each frame's cloud and point labels (see :class:`ParsedWriter`)."""
    writer = ParsedWriter(path, topic, truth_path, root)
    try:
        for fr in rec.frames:
            writer.add(fr)
        writer.finish(rec)
    finally:
        writer.discard()
