"""load_recording decodes each frame once, from the frame cache, as decoding the recording would."""

from __future__ import annotations

import numpy as np
from graderun import bags

from grader.grade.recordings import load_recording
from grader.recordings import framecache
from grader.recordings.cloud import decode_cloud
from grader.recordings.labels import label_points
from grader.recordings.reader import read_clouds
from grader.recordings.truth import load_truth


def test_frames_come_from_the_frame_cache_and_match_the_recording(tmp_path, monkeypatch):
    b = bags(tmp_path, ["rgbd_bag_2"])
    path, truth_path = b / "rgbd_bag_2", b / "rgbd_bag_2.truth.json"
    # The recording is decompressed once (for the frame cache), not a second time to decode.
    reads = []
    real = framecache.read_clouds
    monkeypatch.setattr(framecache, "read_clouds", lambda *a, **k: reads.append(a) or real(*a, **k))
    got = load_recording("rgbd_bag_2", path, truth_path, "/oakd/points", tmp_path / "frames")
    assert len(reads) == 1
    by = load_truth(truth_path).by_stamp()
    want = list(read_clouds(path))
    assert [f.index for f in got.truth.frames] == [m.index for m in want]
    for fr, msg in zip(got.truth.frames, want):
        c = decode_cloud(msg)
        assert fr.stamp_ns == msg.stamp_ns and fr.truth == by[msg.stamp_ns]
        assert np.array_equal(fr.cloud.xyz, c.xyz, equal_nan=True)
        assert np.array_equal(fr.cloud.rgb, c.rgb)
        pi, ci = label_points(c.xyz, fr.truth)
        assert np.array_equal(fr.plane_index, pi) and np.array_equal(fr.cylinder_index, ci)
        assert fr.point_index is None  # made by the first check that searches the cloud
        assert fr.finite == int(np.isfinite(c.xyz).all(axis=1).sum())
    # A second load is served from the parsed cache, with the same contents.
    again = load_recording("rgbd_bag_2", path, truth_path, "/oakd/points", tmp_path / "frames")
    assert len(reads) == 1
    for a, b2 in zip(got.truth.frames, again.truth.frames):
        assert np.array_equal(a.cloud.xyz, b2.cloud.xyz, equal_nan=True)
        assert np.array_equal(a.plane_index, b2.plane_index)
        assert np.array_equal(a.cylinder_index, b2.cylinder_index)
        assert a.finite == b2.finite is not None
