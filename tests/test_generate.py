"""``grader fixtures make`` and ``ensure_full``: determinism, the files, the bundled set."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from grader.cli import main
from grader.recordings import RecordingError
from grader.recordings.catalog import find_recordings
from grader.recordings.cloud import decode_cloud
from grader.recordings.generate import (
    DECIMATION,
    GENERATOR_VERSION,
    make_fixtures,
    write_recording,
)
from grader.recordings.reader import read_clouds
from grader.recordings.scenes import SPECS
from grader.recordings.truth import load_truth, save_truth
from grader.resources import recordings_dir

NAME = "stress_far"


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    a = tmp_path_factory.mktemp("a")
    b = tmp_path_factory.mktemp("b")
    make_fixtures(a, full=False, seed=5, only=[NAME])
    # The second run goes through the command line.
    assert main(["fixtures", "make", "--out", str(b), "--seed", "5", "--only", NAME]) == 0
    return a, b


def test_same_seed_gives_identical_files_and_messages(two_runs):
    a, b = two_runs
    assert (a / f"{NAME}.truth.json").read_bytes() == (b / f"{NAME}.truth.json").read_bytes()
    files_a = sorted(p.relative_to(a) for p in (a / NAME).rglob("*"))
    assert files_a == sorted(p.relative_to(b) for p in (b / NAME).rglob("*"))
    for rel in files_a:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    for ma, mb in zip(read_clouds(a / NAME), read_clouds(b / NAME), strict=True):
        ca, cb = decode_cloud(ma), decode_cloud(mb)
        assert np.array_equal(ca.xyz, cb.xyz, equal_nan=True)
        assert np.array_equal(ca.rgb, cb.rgb)


def test_other_seed_differs(two_runs, tmp_path):
    a, _ = two_runs
    write_recording(tmp_path, NAME, 6, full=False, frames=1)
    one = load_truth(tmp_path / f"{NAME}.truth.json").frames
    assert len(one) == 1 and one[0] != load_truth(a / f"{NAME}.truth.json").frames[0]


def test_truth_round_trip(two_runs, tmp_path):
    a, _ = two_runs
    truth = load_truth(a / f"{NAME}.truth.json")
    again = save_truth(truth, tmp_path / "again.truth.json")
    assert load_truth(again) == truth
    assert again.read_bytes() == (a / f"{NAME}.truth.json").read_bytes()
    doc = json.loads(again.read_text())
    assert doc["format"] == "cylinder-truth/1" and doc["source"] == "synthetic"


def test_written_recording_format(two_runs):
    a, _ = two_runs
    truth = load_truth(a / f"{NAME}.truth.json")
    msgs = list(read_clouds(a / NAME))
    assert len(msgs) == SPECS[NAME].frames_bundled == len(truth.frames)
    assert [m.stamp_ns for m in msgs] == [f.stamp_ns for f in truth.frames]
    assert np.diff([m.stamp_ns for m in msgs]).tolist() == [500_000_000] * (len(msgs) - 1)
    for m, fr in zip(msgs, truth.frames):
        assert m.frame_id == "oakd_rgb_camera_optical_frame"
        assert (m.height, m.width) == (720 // DECIMATION, 1280 // DECIMATION)
        assert m.point_step == 32 and {f.name: f.offset for f in m.fields}["rgb"] == 16
        cloud = decode_cloud(m)
        assert np.isnan(cloud.xyz[:, 2]).any()
        # visible_points counts the full-resolution frame: ~k^2 times the decimated points.
        for cyl in fr.cylinders:
            assert cyl.visible_points > 3 * DECIMATION * DECIMATION
    assert (a / NAME / f"{NAME}_0.mcap").read_bytes()[:8] == b"\x89MCAP0\r\n"
    meta = (a / NAME / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in meta


def test_unknown_name_is_a_usage_error(tmp_path, capsys):
    assert main(["fixtures", "make", "--out", str(tmp_path), "--only", "rgbd_bag_7"]) == 2
    assert "rgbd_bag_7" in capsys.readouterr().err
    with pytest.raises(RecordingError):
        make_fixtures(tmp_path, full=False, seed=1, only=["nope"])


def test_bundled_fixtures_are_complete_and_small():
    folder = recordings_dir()
    recs = {r.name: r for r in find_recordings(folder)}
    assert set(SPECS) <= set(recs)
    for name in SPECS:
        assert recs[name].truth_path is not None and recs[name].truth_path.is_file()
        truth = load_truth(recs[name].truth_path)
        assert len(truth.frames) == SPECS[name].frames_bundled
        assert any(f.cylinders for f in truth.frames)
    total = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
    assert total < 20 * 1024 * 1024


ENSURE = (
    "import sys; from grader.recordings.generate import ensure_full; "
    "print(ensure_full(sys.argv[1], int(sys.argv[2])))"
)


@pytest.mark.slow
def test_ensure_full_concurrently(tmp_path):
    env = dict(os.environ, GRADER_CACHE=str(tmp_path))
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", ENSURE, "stress_wall", "9"],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    paths = {Path(o[0].strip()) for o in outs}
    assert len(paths) == 1
    path = paths.pop()
    assert path == tmp_path / "full" / "seed-9" / "stress_wall"
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".")]
    msgs = list(read_clouds(path))
    assert len(msgs) == SPECS["stress_wall"].frames_full
    assert (msgs[0].height, msgs[0].width) == (720, 1280)
    truth = load_truth(path.parent / "stress_wall.truth.json")
    assert [f.stamp_ns for f in truth.frames] == [m.stamp_ns for m in msgs]
    marker = (path.parent / "stress_wall.generator").read_text()
    assert GENERATOR_VERSION in marker
    # A second call finds it and does not rewrite it.
    before = (path / "stress_wall_0.mcap").stat().st_mtime_ns
    again = subprocess.run(
        [sys.executable, "-c", ENSURE, "stress_wall", "9"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    assert Path(again.stdout.strip()) == path
    assert (path / "stress_wall_0.mcap").stat().st_mtime_ns == before
