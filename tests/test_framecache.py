"""The frame cache: round trip, reuse, staleness, atomic install under concurrent writers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from grader.recordings import RecordingError
from grader.recordings.cloud import decode_cloud, encode_cloud
from grader.recordings.framecache import (
    cache_dir_for,
    cache_key,
    cached_frames,
    fingerprint,
    iter_cached_frames,
    iter_frame_inputs,
    read_frame_input,
    write_frame_inputs,
)
from grader.recordings.model import CloudMessage
from grader.recordings.reader import read_clouds
from grader.recordings.writer import write_mcap, write_rosbag2

T0 = 1_700_000_000_000_000_000


def clouds(n: int = 3, seed: int = 0) -> list[CloudMessage]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        xyz = rng.normal(size=(4 * 6, 3)).astype(np.float32)
        xyz[::4] = np.nan
        rgb = rng.integers(0, 256, size=(24, 3), dtype=np.uint8)
        out.append(encode_cloud(xyz, rgb, height=4, stamp_ns=T0 + i * 7, frame_id="cam", index=i))
    return out


def test_round_trip(tmp_path: Path):
    bag = write_rosbag2(tmp_path / "bag", clouds())
    dest = tmp_path / "cache" / "bag"
    frames = write_frame_inputs(bag, dest)
    assert [f["index"] for f in frames] == [0, 1, 2]
    assert [f["stamp_ns"] for f in frames] == [T0, T0 + 7, T0 + 14]
    assert sorted(p.name for p in dest.iterdir()) == [
        "0000.json",
        "0000.npy",
        "0001.json",
        "0001.npy",
        "0002.json",
        "0002.npy",
        "index.json",
    ]
    doc = json.loads((dest / "0001.json").read_text())
    assert set(doc) == {
        "stamp_ns",
        "frame_id",
        "height",
        "width",
        "fields",
        "is_bigendian",
        "point_step",
        "row_step",
        "is_dense",
    }
    raw = np.load(dest / "0001.npy", allow_pickle=False)
    assert raw.dtype == np.uint8 and raw.ndim == 1
    for want in read_clouds(bag):
        got = read_frame_input(dest, want.index)
        assert got.fields == want.fields
        assert (got.stamp_ns, got.frame_id, got.height, got.width) == (
            want.stamp_ns,
            want.frame_id,
            want.height,
            want.width,
        )
        assert (got.point_step, got.row_step, got.is_dense, got.is_bigendian) == (
            want.point_step,
            want.row_step,
            want.is_dense,
            want.is_bigendian,
        )
        assert got.data.tobytes() == want.data.tobytes()
        assert got.index == want.index
        assert np.array_equal(decode_cloud(got).xyz, decode_cloud(want).xyz, equal_nan=True)
    # Nothing but the cache folder itself is left in the parent (no temporary folders).
    assert [p.name for p in (tmp_path / "cache").iterdir()] == ["bag"]


def test_complete_cache_is_reused(tmp_path: Path):
    bag = write_mcap(tmp_path / "b.mcap", clouds())
    dest = tmp_path / "c"
    first = write_frame_inputs(bag, dest)
    stamp = (dest / "index.json").stat().st_mtime_ns
    inode = (dest / "0000.npy").stat().st_ino
    assert write_frame_inputs(bag, dest) == first
    assert (dest / "index.json").stat().st_mtime_ns == stamp
    assert (dest / "0000.npy").stat().st_ino == inode


def test_stale_or_incomplete_cache_is_rewritten(tmp_path: Path):
    bag = tmp_path / "b.mcap"
    write_mcap(bag, clouds(3))
    dest = tmp_path / "c"
    write_frame_inputs(bag, dest)
    write_mcap(bag, clouds(2, seed=5))
    os.utime(bag, ns=(1, 2))  # a different mtime even on a coarse clock
    frames = write_frame_inputs(bag, dest)
    assert len(frames) == 2
    assert not (dest / "0002.json").exists()
    assert read_frame_input(dest, 1).data.tobytes() == clouds(2, seed=5)[1].data.tobytes()
    # An index without "complete" (a crashed writer that bypassed the rename) is not trusted.
    doc = json.loads((dest / "index.json").read_text())
    doc["complete"] = False
    (dest / "index.json").write_text(json.dumps(doc))
    assert len(write_frame_inputs(bag, dest)) == 2
    assert json.loads((dest / "index.json").read_text())["complete"] is True


def test_max_frames(tmp_path: Path):
    bag = write_mcap(tmp_path / "b.mcap", clouds(5))
    frames = write_frame_inputs(bag, tmp_path / "c", max_frames=2)
    assert [f["index"] for f in frames] == [0, 1]
    assert not (tmp_path / "c" / "0002.npy").exists()


def test_cached_frames_key(tmp_path: Path):
    bag = write_rosbag2(tmp_path / "bag", clouds())
    root = tmp_path / "root"
    folder = cached_frames(bag, root)
    assert folder == root / cache_key(fingerprint(bag))
    assert len(folder.name) == 64
    assert (folder / "index.json").is_file()
    assert cached_frames(bag, root) == folder
    assert cached_frames(bag, root, max_frames=1) != folder
    fp = fingerprint(bag)
    assert fp["path"] == str(bag.resolve())
    assert fp["size"] == sum(p.stat().st_size for p in bag.iterdir())


def test_errors(tmp_path: Path):
    with pytest.raises(RecordingError, match="no such recording"):
        write_frame_inputs(tmp_path / "nope.mcap", tmp_path / "c")
    bag = write_mcap(tmp_path / "b.mcap", clouds(1))
    with pytest.raises(RecordingError, match="no topic /x"):
        write_frame_inputs(bag, tmp_path / "c", topic="/x")
    assert not (tmp_path / "c").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.mcap"]
    dest = tmp_path / "d"
    write_frame_inputs(bag, dest)
    with pytest.raises(RecordingError, match="frame 0005 is missing"):
        read_frame_input(dest, 5)
    np.save(dest / "0000.npy", np.zeros((2, 2), np.float32))
    with pytest.raises(RecordingError, match="not a 1-D uint8"):
        read_frame_input(dest, 0)
    np.save(dest / "0000.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(RecordingError, match="malformed"):
        read_frame_input(dest, 0)


CONCURRENT = """
import sys
from grader.recordings.framecache import cached_frames
print(cached_frames(sys.argv[1], sys.argv[2]))
"""


def test_concurrent_writers_agree(tmp_path: Path):
    bag = write_rosbag2(tmp_path / "bag", clouds(4))
    root = tmp_path / "root"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", CONCURRENT, str(bag), str(root)],
            stdout=subprocess.PIPE,
            text=True,
        )
        for _ in range(3)
    ]
    outs = [p.communicate(timeout=60)[0].strip() for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0]
    assert len(set(outs)) == 1
    folder = Path(outs[0])
    assert [p.name for p in root.iterdir()] == [folder.name]  # losers cleaned up
    assert len(json.loads((folder / "index.json").read_text())["frames"]) == 4


def test_iter_frame_inputs_yields_the_recordings_messages(tmp_path: Path):
    bag = write_mcap(tmp_path / "bag.mcap", clouds(4, seed=3))
    dest = cached_frames(bag, tmp_path / "cache")
    got = list(iter_frame_inputs(dest))
    want = list(read_clouds(bag))
    assert [m.index for m in got] == [m.index for m in want] == [0, 1, 2, 3]
    for g, w in zip(got, want):
        assert (g.stamp_ns, g.frame_id, g.height, g.width, g.fields, g.point_step) == (
            w.stamp_ns, w.frame_id, w.height, w.width, w.fields, w.point_step)
        assert type(g.data) is np.ndarray and not g.data.flags.writeable
        assert np.array_equal(g.data, w.data)
        a, b = decode_cloud(g), decode_cloud(w)
        assert np.array_equal(a.xyz, b.xyz, equal_nan=True) and np.array_equal(a.rgb, b.rgb)
    (dest / "index.json").unlink()
    with pytest.raises(RecordingError, match="not a complete frame cache"):
        next(iter_frame_inputs(dest))


def _same_messages(got: list[CloudMessage], want: list[CloudMessage]) -> None:
    assert [m.index for m in got] == [m.index for m in want]
    for g, w in zip(got, want):
        assert (g.stamp_ns, g.frame_id, g.height, g.width, g.fields) == (
            w.stamp_ns, w.frame_id, w.height, w.width, w.fields)
        assert np.array_equal(np.asarray(g.data), np.asarray(w.data))


def test_iter_cached_frames_yields_while_writing_then_reads_the_cache(tmp_path: Path, monkeypatch):
    import threading

    from grader.recordings import framecache

    bag = write_rosbag2(tmp_path / "bag", clouds(5, seed=4))
    want = list(read_clouds(bag))
    root = tmp_path / "cache"
    threads = []
    real = framecache.write_frame_inputs

    def spy(*a, **k):
        threads.append(threading.current_thread().name)
        return real(*a, **k)

    monkeypatch.setattr(framecache, "write_frame_inputs", spy)
    got = list(iter_cached_frames(bag, root))
    _same_messages(got, want)
    assert threads == ["frame-cache"]  # written by the background thread
    dest = cache_dir_for(bag, root)
    assert [p.name for p in root.iterdir()] == [dest.name]
    _same_messages(list(iter_frame_inputs(dest)), want)
    # The second time the complete cache is read, and nothing is written.
    _same_messages(list(iter_cached_frames(bag, root)), want)
    assert threads == ["frame-cache"]
    assert threading.active_count() == 1


def test_iter_cached_frames_stopped_early_leaves_no_cache(tmp_path: Path):
    import threading

    bag = write_mcap(tmp_path / "bag.mcap", clouds(6))
    root = tmp_path / "cache"
    it = iter_cached_frames(bag, root)
    assert next(it).index == 0
    it.close()  # the reader goes away (e.g. a decode failed)
    assert threading.active_count() == 1
    assert not root.exists() or list(root.iterdir()) == []
    assert [m.index for m in iter_cached_frames(bag, root)] == list(range(6))


def test_iter_cached_frames_raises_what_the_writer_met(tmp_path: Path):
    bag = write_mcap(tmp_path / "b.mcap", clouds(3))
    with pytest.raises(RecordingError, match="no topic /x"):
        list(iter_cached_frames(bag, tmp_path / "c", topic="/x"))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bag.read_bytes()[: bag.stat().st_size // 2])
    with pytest.raises(RecordingError):
        list(iter_cached_frames(cut, tmp_path / "d"))
    assert not (tmp_path / "d").exists() or list((tmp_path / "d").iterdir()) == []
