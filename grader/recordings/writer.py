"""Write clouds as real recordings: rosbag2 folders (MCAP or sqlite3), bare MCAP, ROS 1 bags."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

from grader.recordings import RecordingError
from grader.recordings.model import DEFAULT_TOPIC

if TYPE_CHECKING:
    from collections.abc import Iterable

    from grader.recordings.model import CloudMessage

MSGTYPE = "sensor_msgs/msg/PointCloud2"
LIBRARY = "grader-recordings-writer"

# What `ros2 bag record` stores for a default reliable, volatile, keep-last publisher (Humble).
QOS_YAML = (
    "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n"
    "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  liveliness: 1\n"
    "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  avoid_ros_namespace_conventions: false"
)

# `ros2 bag record -s mcap` closes a chunk past about 768 KiB; clouds are larger, so in
# practice every cloud gets a chunk of its own, which is what the reader is tuned for.
CHUNK_SIZE = 768 * 1024

_COMPRESSIONS = ("zstd", "lz4", None)


def _msgdef() -> str:
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    text, _ = store.generate_msgdef(MSGTYPE, ros_version=2)
    return text


def _pad(buf: bytearray, align: int) -> None:
    # CDR aligns relative to the end of the 4-byte encapsulation header.
    rem = (len(buf) - 4) % align
    if rem:
        buf.extend(b"\0" * (align - rem))


def _cdr_string(buf: bytearray, text: str) -> None:
    raw = text.encode()
    _pad(buf, 4)
    buf.extend(struct.pack("<I", len(raw) + 1))
    buf.extend(raw)
    buf.append(0)


def serialize_cdr(msg: CloudMessage) -> tuple[bytes, bytes]:
    """Serialize a cloud as little-endian CDR, split around the payload.

    Args:
        msg: The cloud.

    Returns:
        ``(head, tail)``; the serialized message is ``head + msg.data + tail``, so a caller can
        avoid one copy of the payload.
    """
    sec, nanosec = divmod(int(msg.stamp_ns), 1_000_000_000)
    buf = bytearray(b"\x00\x01\x00\x00")
    buf.extend(struct.pack("<iI", sec, nanosec))
    _cdr_string(buf, msg.frame_id)
    _pad(buf, 4)
    buf.extend(struct.pack("<III", msg.height, msg.width, len(msg.fields)))
    for f in msg.fields:
        _cdr_string(buf, f.name)
        _pad(buf, 4)
        buf.extend(struct.pack("<IB", f.offset, f.datatype))
        _pad(buf, 4)
        buf.extend(struct.pack("<I", f.count))
    buf.append(1 if msg.is_bigendian else 0)
    _pad(buf, 4)
    buf.extend(struct.pack("<III", msg.point_step, msg.row_step, int(msg.data.nbytes)))
    return bytes(buf), bytes([1 if msg.is_dense else 0])


def serialize_ros1(msg: CloudMessage, seq: int = 0) -> tuple[bytes, bytes]:
    """Serialize a cloud in ROS 1 wire format, split around the payload.

    Args:
        msg: The cloud.
        seq: ``header.seq``.

    Returns:
        ``(head, tail)`` as for :func:`serialize_cdr`.
    """
    sec, nanosec = divmod(int(msg.stamp_ns), 1_000_000_000)
    frame = msg.frame_id.encode()
    buf = bytearray(struct.pack("<III", seq, sec, nanosec))
    buf.extend(struct.pack("<I", len(frame)) + frame)
    buf.extend(struct.pack("<III", msg.height, msg.width, len(msg.fields)))
    for f in msg.fields:
        name = f.name.encode()
        buf.extend(struct.pack("<I", len(name)) + name)
        buf.extend(struct.pack("<IBI", f.offset, f.datatype, f.count))
    buf.append(1 if msg.is_bigendian else 0)
    buf.extend(struct.pack("<III", msg.point_step, msg.row_step, int(msg.data.nbytes)))
    return bytes(buf), bytes([1 if msg.is_dense else 0])


def _payload(msg: CloudMessage) -> bytes:
    return msg.data.reshape(-1).view("u1").tobytes()


def _check_compression(compression: str | None) -> None:
    if compression not in _COMPRESSIONS:
        raise RecordingError(f"unknown compression {compression!r}; use zstd, lz4 or None")


class _McapCounter:
    """Counts what went into a file, for metadata.yaml."""

    def __init__(self) -> None:
        self.count = 0
        self.start = 0
        self.end = 0

    def add(self, t: int) -> None:
        self.start = t if self.count == 0 else min(self.start, t)
        self.end = max(self.end, t)
        self.count += 1


def _write_mcap_stream(
    stream: BinaryIO, messages: Iterable[CloudMessage], topic: str, compression: str | None
) -> _McapCounter:
    from mcap.writer import CompressionType, Writer

    kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, None: CompressionType.NONE}
    writer = Writer(stream, chunk_size=CHUNK_SIZE, compression=kind[compression])
    writer.start(profile="ros2", library=LIBRARY)
    schema = writer.register_schema(MSGTYPE, "ros2msg", _msgdef().encode())
    channel = writer.register_channel(
        topic, "cdr", schema, metadata={"offered_qos_profiles": QOS_YAML}
    )
    counter = _McapCounter()
    for seq, msg in enumerate(messages):
        head, tail = serialize_cdr(msg)
        t = int(msg.stamp_ns)
        # Recorded time = header stamp: synthetic clouds have no transport delay.
        writer.add_message(
            channel, log_time=t, data=head + _payload(msg) + tail, publish_time=t, sequence=seq
        )
        counter.add(t)
    writer.finish()
    return counter


def write_mcap(
    path: Path | str,
    messages: Iterable[CloudMessage],
    topic: str = DEFAULT_TOPIC,
    compression: str | None = "zstd",
) -> Path:
    """Write a bare ``.mcap`` file (profile ros2, chunked) with no metadata.yaml.

    Args:
        path: The file to create; an existing file is replaced.
        messages: The clouds, in order.
        topic: Their topic.
        compression: Chunk compression: ``"zstd"``, ``"lz4"`` or None.

    Returns:
        The file's path.

    Raises:
        RecordingError: Unknown compression.
    """
    _check_compression(compression)
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    try:
        with tmp.open("wb") as stream:
            _write_mcap_stream(stream, messages, topic, compression)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(path)
    return path


def _metadata_yaml(storage: str, files: list[str], topic: str, counter: _McapCounter) -> str:
    # The Humble layout (version 5), written by hand so the bytes never depend on a YAML
    # library's version.
    duration = max(0, counter.end - counter.start)
    qos = QOS_YAML.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    lines = [
        "rosbag2_bagfile_information:",
        "  version: 5",
        f"  storage_identifier: {storage}",
        "  duration:",
        f"    nanoseconds: {duration}",
        "  starting_time:",
        f"    nanoseconds_since_epoch: {counter.start}",
        f"  message_count: {counter.count}",
        "  topics_with_message_count:",
        "    - topic_metadata:",
        f"        name: {topic}",
        f"        type: {MSGTYPE}",
        "        serialization_format: cdr",
        f'        offered_qos_profiles: "{qos}"',
        f"      message_count: {counter.count}",
        '  compression_format: ""',
        '  compression_mode: ""',
        "  relative_file_paths:",
        *[f"    - {name}" for name in files],
        "  files:",
    ]
    for name in files:
        lines += [
            f"    - path: {name}",
            "      starting_time:",
            f"        nanoseconds_since_epoch: {counter.start}",
            "      duration:",
            f"        nanoseconds: {duration}",
            f"      message_count: {counter.count}",
        ]
    return "\n".join(lines) + "\n"


def _write_sqlite3(db: Path, messages: Iterable[CloudMessage], topic: str) -> _McapCounter:
    import sqlite3

    counter = _McapCounter()
    con = sqlite3.connect(db)
    try:
        # The schema of rosbag2_storage_default_plugins on Humble.
        con.executescript(
            "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY,ros_distro TEXT NOT NULL);"
            "INSERT INTO schema VALUES(3,'humble');"
            "CREATE TABLE metadata(id INTEGER PRIMARY KEY,metadata_version INTEGER NOT NULL,"
            "metadata TEXT NOT NULL);"
            "CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,type TEXT NOT NULL,"
            "serialization_format TEXT NOT NULL,offered_qos_profiles TEXT NOT NULL);"
            "CREATE TABLE messages(id INTEGER PRIMARY KEY,topic_id INTEGER NOT NULL,"
            "timestamp INTEGER NOT NULL,data BLOB NOT NULL);"
            "CREATE INDEX timestamp_idx ON messages (timestamp ASC);"
        )
        con.execute("INSERT INTO topics VALUES(1,?,?,'cdr',?)", (topic, MSGTYPE, QOS_YAML))
        for msg in messages:
            head, tail = serialize_cdr(msg)
            t = int(msg.stamp_ns)
            con.execute(
                "INSERT INTO messages(topic_id,timestamp,data) VALUES(1,?,?)",
                (t, head + _payload(msg) + tail),
            )
            counter.add(t)
        con.commit()
    finally:
        con.close()
    return counter


def write_rosbag2(
    path: Path | str,
    messages: Iterable[CloudMessage],
    topic: str = DEFAULT_TOPIC,
    storage: str = "mcap",
    compression: str | None = "zstd",
) -> Path:
    """Write a rosbag2 folder ``path/`` holding ``metadata.yaml`` and ``NAME_0.mcap`` or ``.db3``.

    MCAP storage is chunk-compressed as ``ros2 bag record -s mcap`` writes it (profile ros2,
    schema ros2msg, channel cdr with offered_qos_profiles). The output is deterministic: the
    same messages give the same bytes (for sqlite3 as far as SQLite's file format is).

    Args:
        path: The folder to create; an existing folder is replaced.
        messages: The clouds (``sensor_msgs/msg/PointCloud2``, Humble), in order.
        topic: Their topic.
        storage: ``"mcap"`` or ``"sqlite3"``.
        compression: MCAP chunk compression, ``"zstd"``, ``"lz4"`` or None; ignored for sqlite3.

    Returns:
        The folder's path.

    Raises:
        RecordingError: Unknown storage or compression.
    """
    if storage not in ("mcap", "sqlite3"):
        raise RecordingError(f"unknown rosbag2 storage {storage!r}; use mcap or sqlite3")
    _check_compression(compression)
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    name = f"{path.name}_0.{'mcap' if storage == 'mcap' else 'db3'}"
    try:
        if storage == "mcap":
            with (tmp / name).open("wb") as stream:
                counter = _write_mcap_stream(stream, messages, topic, compression)
        else:
            counter = _write_sqlite3(tmp / name, messages, topic)
        (tmp / "metadata.yaml").write_text(_metadata_yaml(storage, [name], topic, counter))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if path.exists():
        shutil.rmtree(path)
    tmp.rename(path)
    return path


def write_rosbag1(
    path: Path | str, messages: Iterable[CloudMessage], topic: str = DEFAULT_TOPIC
) -> Path:
    """Write a ROS 1 ``.bag`` (uncompressed chunks) with ``sensor_msgs/PointCloud2``.

    Args:
        path: The file to create; an existing file is replaced.
        messages: The clouds, in order.
        topic: Their topic.

    Returns:
        The file's path.
    """
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    path = Path(path)
    tmp = path.with_name(path.name + ".part.bag")
    tmp.unlink(missing_ok=True)
    try:
        with Writer(tmp) as writer:
            conn = writer.add_connection(topic, "sensor_msgs/msg/PointCloud2", typestore=store)
            for seq, msg in enumerate(messages):
                head, tail = serialize_ros1(msg, seq)
                writer.write(conn, int(msg.stamp_ns), head + _payload(msg) + tail)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(path)
    return path
