"""The frame cache: raw frames of a recording written once, as worker inputs."""

from __future__ import annotations

import hashlib
import json
import os
import queue
import shutil
import tempfile
import threading
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from grader.recordings import RecordingError
from grader.recordings.model import DEFAULT_TOPIC, CloudMessage, Field
from grader.recordings.reader import read_clouds
from grader.resources import touch

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

FORMAT = "frame-cache/1"
INDEX = "index.json"


def fingerprint(
    recording_path: Path | str, topic: str = DEFAULT_TOPIC, max_frames: int | None = None
) -> dict:
    """Identify a recording's current contents cheaply: path, total size, newest mtime.

    Args:
        recording_path: A recording file or rosbag2 folder.
        topic: The cloud topic cached.
        max_frames: The frame limit cached.

    Returns:
        A JSON-able dict.

    Raises:
        RecordingError: The path does not exist.
    """
    path = Path(recording_path).resolve()
    if not path.exists():
        raise RecordingError(f"{path}: no such recording")
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    stats = [p.stat() for p in files]
    return {
        "path": str(path),
        "size": sum(s.st_size for s in stats),
        "mtime_ns": max((s.st_mtime_ns for s in stats), default=0),
        "files": len(files),
        "topic": topic,
        "max_frames": max_frames,
    }


def cache_key(fp: dict) -> str:
    """Return the sha256 hex digest of a fingerprint (the cache folder's name)."""
    return hashlib.sha256(json.dumps(fp, sort_keys=True).encode()).hexdigest()


def _frame_doc(msg: CloudMessage) -> dict:
    return {
        "stamp_ns": int(msg.stamp_ns),
        "frame_id": msg.frame_id,
        "height": int(msg.height),
        "width": int(msg.width),
        "fields": [
            {"name": f.name, "offset": f.offset, "datatype": f.datatype, "count": f.count}
            for f in msg.fields
        ],
        "is_bigendian": bool(msg.is_bigendian),
        "point_step": int(msg.point_step),
        "row_step": int(msg.row_step),
        "is_dense": bool(msg.is_dense),
    }


def _load_index(dest: Path) -> dict | None:
    try:
        doc = json.loads((dest / INDEX).read_text("utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or not doc.get("complete"):
        return None
    return doc


def write_frame_inputs(
    recording_path: Path | str,
    dest_dir: Path | str,
    topic: str = DEFAULT_TOPIC,
    max_frames: int | None = None,
    on_frame: Callable[[CloudMessage], None] | None = None,
) -> list[dict]:
    """Write each frame as ``NNNN.json`` + ``NNNN.npy`` and an ``index.json``, once.

    A complete cache in ``dest_dir`` whose source fingerprint matches is reused as it is.
    Otherwise the frames go to a temporary sibling folder that is renamed into place when
    complete, so a concurrent reader never sees half a cache; when two processes race, the
    first rename wins and the other's copy is dropped.

    Args:
        recording_path: The recording.
        dest_dir: The cache folder for this recording.
        topic: The cloud topic.
        max_frames: Keep only the first this many frames.
        on_frame: Called with each message once it is written (not when the cache is reused),
            so a caller can decode it while the next is decompressed; an exception it raises
            stops the writing and is raised here.

    Returns:
        The index's frame entries: ``index``, ``stamp_ns``, ``json``, ``npy``, ``nbytes``.

    Raises:
        RecordingError: The recording cannot be read.
    """
    dest = Path(dest_dir)
    fp = fingerprint(recording_path, topic, max_frames)
    doc = _load_index(dest)
    if doc is not None and doc.get("source") == fp:
        touch(dest)  # used now: pruned after the less recently used ones
        return doc["frames"]
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".part", dir=dest.parent))
    try:
        frames = []
        for msg in read_clouds(recording_path, topic):
            if max_frames is not None and msg.index >= max_frames:
                break
            stem = f"{msg.index:04d}"
            (tmp / f"{stem}.json").write_text(json.dumps(_frame_doc(msg), indent=1))
            np.save(
                tmp / f"{stem}.npy",
                np.ascontiguousarray(msg.data, dtype=np.uint8),
                allow_pickle=False,
            )
            frames.append(
                {
                    "index": msg.index,
                    "stamp_ns": int(msg.stamp_ns),
                    "json": f"{stem}.json",
                    "npy": f"{stem}.npy",
                    "nbytes": int(msg.nbytes),
                }
            )
            if on_frame is not None:
                on_frame(msg)
            del msg
        index = {"format": FORMAT, "source": fp, "topic": topic, "complete": True, "frames": frames}
        (tmp / INDEX).write_text(json.dumps(index, indent=1))
        os.chmod(tmp, 0o755)  # mkdtemp makes it 0700; the worker may run as another user
        _install(tmp, dest, fp)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    doc = _load_index(dest)
    if doc is None:
        raise RecordingError(f"{dest}: frame cache vanished while it was being written")
    return doc["frames"]


def _install(tmp: Path, dest: Path, fp: dict) -> None:
    try:
        tmp.rename(dest)
        return
    except OSError:
        pass  # dest exists: someone else's fresh copy, or a stale one
    doc = _load_index(dest)
    if doc is not None and doc.get("source") == fp:
        return
    old = dest.with_name(f".{dest.name}.{os.getpid()}.old")
    try:
        dest.rename(old)
    except OSError:
        pass  # another process moved it first
    try:
        tmp.rename(dest)
    except OSError:
        doc = _load_index(dest)
        if doc is None or doc.get("source") != fp:
            raise RecordingError(f"{dest}: cannot install the frame cache") from None
    shutil.rmtree(old, ignore_errors=True)


def read_frame_input(cache_dir: Path | str, i: int, mmap: bool = False) -> CloudMessage:
    """Load frame ``i`` of a cache folder.

    Args:
        cache_dir: The cache folder.
        i: The frame's index.
        mmap: Map the data read-only instead of reading it (the parent decodes each frame
            once, straight from the page cache the frame was just written to).

    Returns:
        The message (``data`` is a 1-D uint8 array).

    Raises:
        RecordingError: The frame is missing or malformed.
    """
    cache_dir = Path(cache_dir)
    stem = f"{i:04d}"
    try:
        doc = json.loads((cache_dir / f"{stem}.json").read_text("utf-8"))
        data = np.load(cache_dir / f"{stem}.npy", mmap_mode="r" if mmap else None,
                       allow_pickle=False)
        if mmap:
            data = data.view(np.ndarray)  # a plain read-only array over the mapping
        fields = [
            Field(str(f["name"]), int(f["offset"]), int(f["datatype"]), int(f["count"]))
            for f in doc["fields"]
        ]
        msg = CloudMessage(
            stamp_ns=int(doc["stamp_ns"]),
            frame_id=str(doc["frame_id"]),
            height=int(doc["height"]),
            width=int(doc["width"]),
            fields=fields,
            is_bigendian=bool(doc["is_bigendian"]),
            point_step=int(doc["point_step"]),
            row_step=int(doc["row_step"]),
            data=data,
            is_dense=bool(doc["is_dense"]),
            index=i,
        )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise RecordingError(f"{cache_dir}: frame {stem} is missing or malformed: {exc}") from exc
    if data.dtype != np.uint8 or data.ndim != 1:
        raise RecordingError(f"{cache_dir}: frame {stem} data is not a 1-D uint8 array")
    return msg


def iter_frame_inputs(cache_dir: Path | str) -> Iterator[CloudMessage]:
    """Yield the frames of a complete cache folder in order, each memory-mapped read-only.

    Decoding from here instead of the recording skips a second decompression of every chunk.

    Args:
        cache_dir: A folder :func:`cached_frames` returned.

    Yields:
        Messages, as :func:`read_frame_input` with ``mmap=True`` loads them.

    Raises:
        RecordingError: The cache is incomplete or a frame is malformed.
    """
    doc = _load_index(Path(cache_dir))
    if doc is None:
        raise RecordingError(f"{cache_dir}: not a complete frame cache")
    for entry in doc["frames"]:
        yield read_frame_input(cache_dir, int(entry["index"]), mmap=True)


def cache_dir_for(
    recording_path: Path | str,
    cache_root: Path | str,
    topic: str = DEFAULT_TOPIC,
    max_frames: int | None = None,
) -> Path:
    """The cache folder of a recording (written or not): ``cache_root / <sha256>``."""
    return Path(cache_root) / cache_key(fingerprint(recording_path, topic, max_frames))


def complete_cache(
    recording_path: Path | str,
    cache_root: Path | str,
    topic: str = DEFAULT_TOPIC,
    max_frames: int | None = None,
) -> Path | None:
    """The recording's cache folder when it is complete and current, else None (nothing written)."""
    fp = fingerprint(recording_path, topic, max_frames)
    dest = Path(cache_root) / cache_key(fp)
    doc = _load_index(dest)
    if doc is None or doc.get("source") != fp:
        return None
    touch(dest)  # used now: pruned after the less recently used ones
    return dest


class _Stopped(Exception):
    """The reader of :func:`iter_cached_frames` went away: stop writing."""


_END = object()


def iter_cached_frames(
    recording_path: Path | str,
    cache_root: Path | str,
    topic: str = DEFAULT_TOPIC,
    max_frames: int | None = None,
) -> Iterator[CloudMessage]:
    """Yield a recording's frames in order, writing its frame cache first if needed.

    A complete cache is read memory-mapped. Otherwise a background thread writes it, and each
    frame is yielded as soon as it is written while the thread decompresses the next: on two
    cores decoding a frame overlaps reading the next (decompression and file writes release
    the GIL). At most two written frames wait for the reader. The cache is complete when the
    iteration is; a reader that stops early stops the writing, and no cache is left.

    Args:
        recording_path: The recording.
        cache_root: Where cache folders live (see :func:`cached_frames`).
        topic: The cloud topic.
        max_frames: Keep only the first this many frames.

    Yields:
        Messages (``data`` a 1-D uint8 array).

    Raises:
        RecordingError: The recording cannot be read.
    """
    done = complete_cache(recording_path, cache_root, topic, max_frames)
    if done is not None:
        yield from iter_frame_inputs(done)
        return
    dest = cache_dir_for(recording_path, cache_root, topic, max_frames)
    ready: queue.Queue = queue.Queue(maxsize=2)
    stop = threading.Event()
    failure: list[BaseException] = []

    def hand_over(item: object) -> None:
        while not stop.is_set():
            try:
                ready.put(item, timeout=0.2)
                return
            except queue.Full:
                continue
        raise _Stopped

    def write() -> None:
        try:
            write_frame_inputs(recording_path, dest, topic, max_frames, hand_over)
        except BaseException as exc:  # handed to the reader's thread, raised there
            failure.append(exc)
        try:
            hand_over(_END)
        except _Stopped:
            pass

    writer = threading.Thread(target=write, name="frame-cache", daemon=True)
    writer.start()
    handed = 0
    try:
        while (item := ready.get()) is not _END:
            handed += 1
            yield item  # type: ignore[misc]
    finally:
        stop.set()
        writer.join()
    if failure and not isinstance(failure[0], _Stopped):
        raise failure[0]
    if handed == 0:  # another process completed the cache first (or it holds no frame)
        yield from iter_frame_inputs(dest)


def cached_frames(
    recording_path: Path | str,
    cache_root: Path | str,
    topic: str = DEFAULT_TOPIC,
    max_frames: int | None = None,
) -> Path:
    """Return the (complete) cache folder of a recording, writing it first if needed.

    Args:
        recording_path: The recording.
        cache_root: Where cache folders live; each is named by the sha256 of the fingerprint.
        topic: The cloud topic.
        max_frames: Keep only the first this many frames.

    Returns:
        ``cache_root / <sha256>``.

    Raises:
        RecordingError: The recording cannot be read.
    """
    dest = cache_dir_for(recording_path, cache_root, topic, max_frames)
    write_frame_inputs(recording_path, dest, topic, max_frames)
    return dest
