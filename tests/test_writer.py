"""The writer's recordings, checked with rosbags' own readers (not ours)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from grader.recordings import RecordingError
from grader.recordings.cloud import encode_cloud
from grader.recordings.model import CloudMessage
from grader.recordings.writer import write_mcap, write_rosbag1, write_rosbag2

STORE = get_typestore(Stores.ROS2_HUMBLE)


def clouds(n: int = 3, h: int = 4, w: int = 5) -> list[CloudMessage]:
    rng = np.random.default_rng(7)
    out = []
    for i in range(n):
        xyz = rng.normal(size=(h * w, 3)).astype(np.float32)
        xyz[::3] = np.nan
        rgb = rng.integers(0, 256, size=(h * w, 3), dtype=np.uint8)
        out.append(
            encode_cloud(
                xyz,
                rgb,
                height=h,
                width=w,
                stamp_ns=1_700_000_000_123_456_789 + i * 500_000_000,
                frame_id="oakd_rgb_camera_optical_frame",
                index=i,
            )
        )
    return out


def read_with_rosbags(path: Path) -> list:
    with AnyReader([path], default_typestore=STORE) as reader:
        conns = [c for c in reader.connections if c.topic == "/oakd/points"]
        assert [c.msgtype for c in conns] == ["sensor_msgs/msg/PointCloud2"]
        return [
            (t, reader.deserialize(raw, c.msgtype))
            for c, t, raw in reader.messages(connections=conns)
        ]


def check_same(got: list, want: list[CloudMessage]) -> None:
    assert len(got) == len(want)
    for (t, msg), src in zip(got, want, strict=True):
        assert t == src.stamp_ns
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == src.stamp_ns
        assert msg.header.frame_id == src.frame_id
        assert (msg.height, msg.width) == (src.height, src.width)
        assert (msg.point_step, msg.row_step) == (src.point_step, src.row_step)
        assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
            (f.name, f.offset, f.datatype, f.count) for f in src.fields
        ]
        assert msg.is_bigendian == src.is_bigendian
        assert msg.is_dense == src.is_dense
        assert bytes(msg.data) == src.data.tobytes()


@pytest.mark.parametrize(
    ("storage", "compression"),
    [("mcap", "zstd"), ("mcap", "lz4"), ("mcap", None), ("sqlite3", None)],
)
def test_rosbag2_is_read_by_rosbags(tmp_path: Path, storage: str, compression: str | None):
    msgs = clouds()
    bag = write_rosbag2(tmp_path / "bag", msgs, storage=storage, compression=compression)
    assert bag == tmp_path / "bag"
    assert (bag / "metadata.yaml").is_file()
    suffix = ".mcap" if storage == "mcap" else ".db3"
    assert [p.name for p in bag.iterdir() if p.suffix == suffix] == [f"bag_0{suffix}"]
    check_same(read_with_rosbags(bag), msgs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]  # no temporary left


def test_mcap_chunks_are_compressed_as_requested(tmp_path: Path):
    from mcap.reader import make_reader

    msgs = clouds(2, 40, 50)
    for compression, name in (("zstd", "zstd"), ("lz4", "lz4"), (None, "")):
        path = write_mcap(tmp_path / f"{name or 'none'}.mcap", msgs, compression=compression)
        with path.open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            assert summary is not None
            assert {c.compression for c in summary.chunk_indexes} == {name}
            assert reader.get_header().profile == "ros2"
            assert [s.encoding for s in summary.schemas.values()] == ["ros2msg"]
            assert [c.message_encoding for c in summary.channels.values()] == ["cdr"]
            assert "offered_qos_profiles" in next(iter(summary.channels.values())).metadata


def test_bare_mcap_is_read_by_rosbags(tmp_path: Path):
    msgs = clouds()
    path = write_mcap(tmp_path / "bare.mcap", msgs)
    check_same(read_with_rosbags(path), msgs)


def test_rosbag1_is_read_by_rosbags(tmp_path: Path):
    msgs = clouds()
    path = write_rosbag1(tmp_path / "old.bag", msgs)
    with AnyReader([path]) as reader:
        got = [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
    check_same(got, msgs)


@pytest.mark.parametrize("kind", ["mcap", "lz4", "sqlite3", "bare", "ros1"])
def test_output_is_deterministic(tmp_path: Path, kind: str):
    def write(dest: Path) -> dict[str, bytes]:
        msgs = clouds()
        if kind == "bare":
            p = write_mcap(dest / "x.mcap", msgs)
        elif kind == "ros1":
            p = write_rosbag1(dest / "x.bag", msgs)
        elif kind == "lz4":
            p = write_rosbag2(dest / "x", msgs, compression="lz4")
        else:
            p = write_rosbag2(dest / "x", msgs, storage=kind)
        files = sorted(p.iterdir()) if p.is_dir() else [p]
        return {f.name: f.read_bytes() for f in files}

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    assert write(tmp_path / "a") == write(tmp_path / "b")


def test_existing_output_is_replaced(tmp_path: Path):
    write_rosbag2(tmp_path / "bag", clouds(3))
    write_rosbag2(tmp_path / "bag", clouds(1))
    assert len(read_with_rosbags(tmp_path / "bag")) == 1


def test_bad_arguments(tmp_path: Path):
    with pytest.raises(RecordingError, match="storage"):
        write_rosbag2(tmp_path / "a", clouds(1), storage="rosbag")
    with pytest.raises(RecordingError, match="compression"):
        write_rosbag2(tmp_path / "b", clouds(1), compression="bz2")
    with pytest.raises(RecordingError, match="compression"):
        write_mcap(tmp_path / "c.mcap", clouds(1), compression="gzip")
    assert list(tmp_path.iterdir()) == []


def test_a_failing_source_leaves_nothing_behind(tmp_path: Path):
    def broken():
        yield clouds(1)[0]
        raise ValueError("generator failed")

    with pytest.raises(ValueError, match="generator failed"):
        write_rosbag2(tmp_path / "bag", broken())
    with pytest.raises(ValueError, match="generator failed"):
        write_mcap(tmp_path / "bare.mcap", broken())
    with pytest.raises(ValueError, match="generator failed"):
        write_rosbag1(tmp_path / "old.bag", broken())
    assert list(tmp_path.iterdir()) == []


def test_other_topic_and_metadata_counts(tmp_path: Path):
    import yaml

    bag = write_rosbag2(tmp_path / "bag", clouds(4), topic="/camera/points")
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == 4
    assert info["storage_identifier"] == "mcap"
    [topic] = info["topics_with_message_count"]
    assert topic["topic_metadata"]["name"] == "/camera/points"
    assert topic["topic_metadata"]["type"] == "sensor_msgs/msg/PointCloud2"
    assert topic["message_count"] == 4
    assert info["duration"]["nanoseconds"] == 3 * 500_000_000
