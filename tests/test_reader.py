"""Reading every recording layout, bags written by rosbags itself, errors and memory."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from grader.recordings import RecordingError
from grader.recordings.catalog import find_recordings
from grader.recordings.cloud import decode_cloud, encode_cloud
from grader.recordings.model import FLOAT32, UINT32, CloudMessage
from grader.recordings.reader import count_clouds, list_topics, read_clouds
from grader.recordings.writer import write_mcap, write_rosbag1, write_rosbag2

STORE = get_typestore(Stores.ROS2_HUMBLE)
STORE1 = get_typestore(Stores.ROS1_NOETIC)
T0 = 1_700_000_000_000_000_000
PC2 = "sensor_msgs/msg/PointCloud2"


def clouds(n: int = 3, h: int = 6, w: int = 8, seed: int = 1) -> list[CloudMessage]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        xyz = rng.normal(size=(h * w, 3)).astype(np.float32)
        xyz[rng.random(h * w) < 0.3] = np.nan
        rgb = rng.integers(0, 256, size=(h * w, 3), dtype=np.uint8)
        out.append(
            encode_cloud(
                xyz, rgb, height=h, width=w, stamp_ns=T0 + i * 500_000_123, frame_id="cam", index=i
            )
        )
    return out


def assert_same(got: list[CloudMessage], want: list[CloudMessage]) -> None:
    assert [m.index for m in got] == list(range(len(want)))
    for g, w in zip(got, want, strict=True):
        assert g.stamp_ns == w.stamp_ns
        assert g.frame_id == w.frame_id
        assert (g.height, g.width, g.point_step, g.row_step) == (
            w.height,
            w.width,
            w.point_step,
            w.row_step,
        )
        assert g.fields == w.fields
        assert (g.is_bigendian, g.is_dense) == (w.is_bigendian, w.is_dense)
        assert g.data.dtype == np.uint8 and g.data.ndim == 1
        assert g.data.tobytes() == w.data.tobytes()


def make(kind: str, tmp_path: Path, msgs: list[CloudMessage]) -> Path:
    if kind == "rosbag2-mcap-zstd":
        return write_rosbag2(tmp_path / "bag", msgs)
    if kind == "rosbag2-mcap-lz4":
        return write_rosbag2(tmp_path / "bag", msgs, compression="lz4")
    if kind == "rosbag2-mcap-none":
        return write_rosbag2(tmp_path / "bag", msgs, compression=None)
    if kind == "rosbag2-sqlite3":
        return write_rosbag2(tmp_path / "bag", msgs, storage="sqlite3")
    if kind == "bare-db3":
        return write_rosbag2(tmp_path / "bag", msgs, storage="sqlite3") / "bag_0.db3"
    if kind == "bare-mcap":
        return write_mcap(tmp_path / "bare.mcap", msgs)
    if kind == "bare-mcap-none":
        return write_mcap(tmp_path / "bare.mcap", msgs, compression=None)
    if kind == "ros1":
        return write_rosbag1(tmp_path / "old.bag", msgs)
    raise AssertionError(kind)


KINDS = [
    "rosbag2-mcap-zstd",
    "rosbag2-mcap-lz4",
    "rosbag2-mcap-none",
    "rosbag2-sqlite3",
    "bare-db3",
    "bare-mcap",
    "bare-mcap-none",
    "ros1",
]


@pytest.mark.parametrize("kind", KINDS)
def test_every_layout_round_trips(tmp_path: Path, kind: str):
    msgs = clouds()
    path = make(kind, tmp_path, msgs)
    assert list_topics(path) == {"/oakd/points": PC2}
    assert count_clouds(path) == 3
    got = list(read_clouds(path))
    assert_same(got, msgs)
    for g, w in zip(got, msgs, strict=True):
        a, b = decode_cloud(g), decode_cloud(w)
        assert np.array_equal(a.xyz, b.xyz, equal_nan=True)
        assert np.array_equal(a.rgb, b.rgb)


@pytest.mark.parametrize("kind", ["rosbag2-mcap-zstd", "rosbag2-mcap-none", "rosbag2-sqlite3"])
def test_data_is_a_view_not_a_copy(tmp_path: Path, kind: str):
    path = make(kind, tmp_path, clouds(1))
    [msg] = read_clouds(path)
    assert not msg.data.flags.owndata
    assert msg.data.base is not None


def _pc2(msg: CloudMessage, store) -> object:
    field_cls = store.types["sensor_msgs/msg/PointField"]
    header = store.types["std_msgs/msg/Header"]
    time = store.types["builtin_interfaces/msg/Time"]
    sec, nsec = divmod(msg.stamp_ns, 1_000_000_000)
    seq = {"seq": 0} if store is STORE1 else {}
    return store.types[PC2](
        header=header(stamp=time(sec=sec, nanosec=nsec), frame_id=msg.frame_id, **seq),
        height=msg.height,
        width=msg.width,
        fields=[
            field_cls(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
            for f in msg.fields
        ],
        is_bigendian=False,
        point_step=msg.point_step,
        row_step=msg.row_step,
        data=msg.data.copy(),
        is_dense=msg.is_dense,
    )


def odd_clouds(n: int) -> list[CloudMessage]:
    """Fields in an unusual order and a uint32 rgb, so nothing is guessed by position."""
    from grader.recordings.model import Field

    fields = [
        Field("rgb", 0, UINT32),
        Field("z", 4, FLOAT32),
        Field("y", 8, FLOAT32),
        Field("x", 12, FLOAT32),
    ]
    rng = np.random.default_rng(3)
    return [
        encode_cloud(
            rng.normal(size=(12, 3)),
            rng.integers(0, 256, (12, 3)),
            height=3,
            stamp_ns=T0 + i,
            frame_id="oakd",
            fields=fields,
            point_step=16,
            index=i,
        )
        for i in range(n)
    ]


def test_bag_written_by_rosbags_itself(tmp_path: Path):
    """Independence: a rosbag2 MCAP with zstd chunks from rosbags' Writer and serializer."""
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

    msgs = odd_clouds(4)
    string = STORE.types["std_msgs/msg/String"]
    path = tmp_path / "rb"
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        cam = writer.add_connection("/oakd/points", PC2, typestore=STORE)
        img = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=STORE)
        for m in msgs:
            writer.write(cam, m.stamp_ns, STORE.serialize_cdr(_pc2(m, STORE), PC2))
            # Over 1 MiB of other messages, so some chunks hold no cloud at all.
            for k in range(3):
                data = STORE.serialize_cdr(string(data="x" * 600_000), "std_msgs/msg/String")
                writer.write(img, m.stamp_ns + k + 1, data)
    assert list_topics(path) == {"/oakd/points": PC2, "/chatter": "std_msgs/msg/String"}
    assert count_clouds(path) == 4
    got = list(read_clouds(path))
    assert_same(got, msgs)
    for g, w in zip(got, msgs, strict=True):
        assert np.allclose(decode_cloud(g).xyz, decode_cloud(w).xyz)
        assert np.array_equal(decode_cloud(g).rgb, decode_cloud(w).rgb)
    # The bare .mcap inside the folder reads the same without metadata.yaml.
    [inner] = path.glob("*.mcap")
    from mcap.reader import make_reader

    with inner.open("rb") as f:
        summary = make_reader(f).get_summary()
    cloud_channel = next(c.id for c in summary.channels.values() if c.topic == "/oakd/points")
    # The layout really has chunks the reader can skip without decompressing them.
    assert any(cloud_channel not in c.message_index_offsets for c in summary.chunk_indexes)
    assert_same(list(read_clouds(inner)), msgs)


def test_sqlite3_bag_written_by_rosbags(tmp_path: Path):
    from rosbags.rosbag2 import Writer

    msgs = odd_clouds(2)
    with Writer(tmp_path / "rb", version=8) as writer:
        conn = writer.add_connection("/oakd/points", PC2, typestore=STORE)
        for m in msgs:
            writer.write(conn, m.stamp_ns, STORE.serialize_cdr(_pc2(m, STORE), PC2))
    assert_same(list(read_clouds(tmp_path / "rb")), msgs)


def test_ros1_bag_written_by_rosbags_with_compression(tmp_path: Path):
    from rosbags.rosbag1 import Writer

    msgs = odd_clouds(3)
    writer = Writer(tmp_path / "x.bag")
    writer.set_compression(Writer.CompressionFormat.LZ4)
    with writer:
        conn = writer.add_connection("/oakd/points", PC2, typestore=STORE1)
        for m in msgs:
            writer.write(conn, m.stamp_ns, STORE1.serialize_ros1(_pc2(m, STORE1), PC2))
    assert list_topics(tmp_path / "x.bag") == {"/oakd/points": PC2}
    assert count_clouds(tmp_path / "x.bag") == 3
    assert_same(list(read_clouds(tmp_path / "x.bag")), msgs)


def test_message_compressed_rosbag2_goes_through_rosbags(tmp_path: Path):
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    msgs = clouds(2)
    writer = Writer(tmp_path / "rb", version=8)
    writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection("/oakd/points", PC2, typestore=STORE)
        for m in msgs:
            writer.write(conn, m.stamp_ns, STORE.serialize_cdr(_pc2(m, STORE), PC2))
    assert count_clouds(tmp_path / "rb") == 2
    assert_same(list(read_clouds(tmp_path / "rb")), msgs)


def test_mcap_without_summary_or_chunks(tmp_path: Path):
    """A file with no index (as an unfinished or minimal writer leaves it) is scanned."""
    from mcap.writer import CompressionType, IndexType, Writer

    from grader.recordings.writer import _msgdef, serialize_cdr

    msgs = clouds(3)
    for chunked in (True, False):
        path = tmp_path / f"plain_{chunked}.mcap"
        with path.open("wb") as f:
            w = Writer(
                f,
                compression=CompressionType.ZSTD,
                use_chunking=chunked,
                index_types=IndexType.NONE,
                repeat_channels=False,
                repeat_schemas=False,
                use_statistics=False,
                use_summary_offsets=False,
            )
            w.start(profile="ros2", library="test")
            sid = w.register_schema(PC2, "ros2msg", _msgdef().encode())
            cid = w.register_channel("/oakd/points", "cdr", sid)
            for m in msgs:
                head, tail = serialize_cdr(m)
                w.add_message(cid, m.stamp_ns, head + m.data.tobytes() + tail, m.stamp_ns)
            w.finish()
        assert list_topics(path) == {"/oakd/points": PC2}
        assert count_clouds(path) == 3
        assert_same(list(read_clouds(path)), msgs)


def test_truncated_mcap_yields_what_is_complete_then_fails(tmp_path: Path):
    path = write_mcap(tmp_path / "full.mcap", clouds(3, 150, 200), compression=None)
    raw = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: len(raw) * 2 // 3])  # no footer, the second chunk half there
    assert list_topics(cut) == {"/oakd/points": PC2}
    got = []
    with pytest.raises(RecordingError, match=r"cut\.mcap: MCAP file is truncated"):
        for m in read_clouds(cut):
            got.append(m.index)
    assert got in ([0], [0, 1])  # the complete chunks before the cut


def test_several_storage_files_continue_the_index(tmp_path: Path):
    import yaml

    msgs = clouds(4)
    a = write_rosbag2(tmp_path / "a", msgs[:2])
    b = write_rosbag2(tmp_path / "b", msgs[2:])
    (a / "a_0.mcap").rename(tmp_path / "a_0.mcap")
    bag = tmp_path / "bag"
    bag.mkdir()
    (tmp_path / "a_0.mcap").rename(bag / "bag_0.mcap")
    (b / "b_0.mcap").rename(bag / "bag_1.mcap")
    meta = yaml.safe_load((a / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["relative_file_paths"] = ["bag_0.mcap", "bag_1.mcap"]
    meta["rosbag2_bagfile_information"].pop("files")
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    assert count_clouds(bag) == 4
    assert [m.index for m in read_clouds(bag)] == [0, 1, 2, 3]
    assert_same(list(read_clouds(bag)), msgs)


@pytest.mark.parametrize("kind", ["rosbag2-mcap-zstd", "rosbag2-sqlite3", "bare-mcap", "ros1"])
def test_missing_topic_lists_the_topics(tmp_path: Path, kind: str):
    path = make(kind, tmp_path, clouds(1))
    with pytest.raises(RecordingError, match=r"no topic /camera/depth.*/oakd/points"):
        read_clouds(path, "/camera/depth")
    with pytest.raises(RecordingError, match="no topic /camera/depth"):
        count_clouds(path, "/camera/depth")


def test_topic_of_another_type(tmp_path: Path):
    from rosbags.rosbag2 import Writer

    with Writer(tmp_path / "rb", version=8) as writer:
        conn = writer.add_connection("/oakd/points", "std_msgs/msg/String", typestore=STORE)
        string = STORE.types["std_msgs/msg/String"](data="hi")
        writer.write(conn, 1, STORE.serialize_cdr(string, "std_msgs/msg/String"))
    with pytest.raises(RecordingError, match="std_msgs/msg/String, not sensor_msgs"):
        read_clouds(tmp_path / "rb")


def test_not_a_recording(tmp_path: Path):
    text = tmp_path / "notes.mcap"
    text.write_text("just some notes\n")
    with pytest.raises(RecordingError, match=r"notes\.mcap: not a recording"):
        read_clouds(text)
    with pytest.raises(RecordingError, match=r"notes\.mcap: not a recording"):
        list_topics(text)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(RecordingError, match="empty: not a recording"):
        read_clouds(empty)
    with pytest.raises(RecordingError, match="no such recording"):
        read_clouds(tmp_path / "missing.mcap")
    bad_meta = tmp_path / "badmeta"
    bad_meta.mkdir()
    (bad_meta / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  relative_file_paths: [gone.mcap]\n"
    )
    with pytest.raises(RecordingError, match="gone.mcap, which is missing"):
        read_clouds(bad_meta)
    junk = tmp_path / "junk.db3"
    junk.write_bytes(b"SQLite format 3\x00" + b"\x00" * 100)
    with pytest.raises(RecordingError, match="junk.db3"):
        read_clouds(junk)


def test_malformed_message_names_the_frame(tmp_path: Path):
    from rosbags.rosbag2 import Writer

    from grader.recordings.writer import serialize_cdr

    good = clouds(2)
    head, tail = serialize_cdr(good[1])
    with Writer(tmp_path / "rb", version=8) as writer:
        conn = writer.add_connection("/oakd/points", PC2, typestore=STORE)
        writer.write(conn, 1, STORE.serialize_cdr(_pc2(good[0], STORE), PC2))
        # The second message's data is cut short: the declared length runs past the end.
        writer.write(conn, 2, head + good[1].data.tobytes()[:100])
    it = read_clouds(tmp_path / "rb")
    assert next(it).index == 0
    with pytest.raises(RecordingError, match=r"message #1: malformed sensor_msgs/PointCloud2"):
        next(it)


def _peak(path: Path) -> int:
    tracemalloc.start()
    try:
        total = 0
        for msg in read_clouds(path):
            total += msg.nbytes
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("kind", ["rosbag2-mcap-zstd", "rosbag2-mcap-none", "rosbag2-sqlite3"])
def test_memory_does_not_grow_with_the_bag(tmp_path: Path, kind: str):
    frame = 200 * 300 * 32  # 1.9 MB per message
    short = make(kind, tmp_path / "short", clouds(2, 200, 300))
    long = make(kind, tmp_path / "long", clouds(8, 200, 300))
    p_short, p_long = _peak(short), _peak(long)
    # Reading 8 frames costs no more than reading 2 (one message alive, plus the one the
    # caller still holds); holding them all would add 6 frames.
    assert p_long < p_short + frame // 2, (p_short, p_long)
    assert p_long < 4 * frame, p_long


def test_find_recordings(tmp_path: Path):
    msgs = clouds(1)
    write_rosbag2(tmp_path / "b_folder", msgs)
    write_mcap(tmp_path / "a_bare.mcap", msgs)
    write_rosbag1(tmp_path / "c_old.bag", msgs)
    (tmp_path / "a_bare.truth.json").write_text("{}")
    (tmp_path / "b_folder.truth.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "somedir").mkdir()
    (tmp_path / ".hidden.mcap").write_bytes(b"")
    recs = find_recordings(tmp_path)
    assert [r.name for r in recs] == ["a_bare", "b_folder", "c_old"]
    assert [r.path.name for r in recs] == ["a_bare.mcap", "b_folder", "c_old.bag"]
    assert recs[0].truth_path == tmp_path / "a_bare.truth.json"
    assert recs[1].truth_path == tmp_path / "b_folder.truth.json"
    assert recs[2].truth_path is None
    for r in recs:
        assert count_clouds(r.path) == 1
    with pytest.raises(RecordingError, match="no such folder"):
        find_recordings(tmp_path / "nope")
    write_mcap(tmp_path / "b_folder.mcap", msgs)
    with pytest.raises(RecordingError, match="two recordings are named 'b_folder'"):
        find_recordings(tmp_path)


def test_big_endian_cdr_header_is_parsed(tmp_path: Path):
    """CDR_BE encapsulation: the header is big-endian, the point bytes are as declared."""
    from rosbags.rosbag2 import Writer

    msgs = odd_clouds(2)
    with Writer(tmp_path / "rb", version=8) as writer:
        conn = writer.add_connection("/oakd/points", PC2, typestore=STORE)
        for m in msgs:
            raw = STORE.serialize_cdr(_pc2(m, STORE), PC2, little_endian=False)
            writer.write(conn, m.stamp_ns, raw)
    assert_same(list(read_clouds(tmp_path / "rb")), msgs)
