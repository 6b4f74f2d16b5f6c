"""Which recordings a grade reads: 1280x720 copies by default, the bundled 320x180 with --quick."""

from __future__ import annotations

import io
import json
from pathlib import Path
from types import SimpleNamespace

from grader.grade.recordings import recording_paths
from grader.progress import Progress
from grader.recordings.generate import ensure_full, is_full_current
from grader.resources import cache_dir, recordings_dir
from grader.rubric import load_rubric


def _opts(quick: bool, names: list[str]) -> SimpleNamespace:
    import dataclasses

    rubric = dataclasses.replace(load_rubric(), recordings=names)
    return SimpleNamespace(bags=None, rubric=rubric, quick=quick)


def _size(path: Path) -> tuple[int, int]:
    """Width and height of a rosbag2 recording's first frame (its frame-cache header)."""
    from grader.recordings.framecache import cached_frames

    frames = cached_frames(path, cache_dir() / "frames", "/oakd/points")
    head = json.loads(sorted(frames.glob("[0-9]*.json"))[0].read_text())
    return int(head["width"]), int(head["height"])


def test_default_is_the_1280x720_copy_rendered_into_the_cache() -> None:
    # rgbd_bag_1 is the timing recording: its full copy is rendered once for every timed grade.
    ensure_full("rgbd_bag_1")
    assert is_full_current("rgbd_bag_1")
    stream = io.StringIO()
    ((name, path, truth),) = recording_paths(_opts(False, ["rgbd_bag_1"]),
                                             Progress(stream, enabled=True))
    assert name == "rgbd_bag_1" and path.parent == cache_dir() / "full"
    assert truth == cache_dir() / "full" / "rgbd_bag_1.truth.json" and truth.is_file()
    assert "render" not in stream.getvalue()  # in the cache already: nothing rendered
    assert _size(path) == (1280, 720)
    ((_, small, small_truth),) = recording_paths(_opts(True, ["rgbd_bag_1"]))
    assert small.parent == recordings_dir() and small_truth.is_file()
    assert _size(small) == (320, 180)



def test_timing_frames_cache_only_the_frames_timed_unless_the_whole_is_cached(tmp_path: Path):
    import dataclasses

    from grader.grade.recordings import load_recording, timing_frames
    from grader.grade.setting import Setting
    from grader.recordings.framecache import complete_cache

    rubric = load_rubric()
    rubric = dataclasses.replace(rubric, timing={**rubric.timing, "frames": 2})
    root = tmp_path / "frames"
    opts = SimpleNamespace(rubric=rubric, frame_cache=root)
    path = ensure_full("rgbd_bag_1")
    got = timing_frames(Setting.of(opts, tmp_path, Progress(io.StringIO()))).frames_dir
    assert got is not None and sorted(p.name for p in got.glob("[0-9]*.npy")) == [
        "0000.npy", "0001.npy"]
    assert complete_cache(path, root, rubric.topic) is None  # the whole was not written
    # A grade that graded the recording wrote it whole: timing reads that cache.
    whole = load_recording("rgbd_bag_1", path, None, rubric.topic, root).frames_dir
    timing = timing_frames(Setting.of(opts, tmp_path, Progress(io.StringIO())))
    assert timing.frames_dir == whole and len(timing.stamps) == 2
