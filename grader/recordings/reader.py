"""Stream PointCloud2 messages out of rosbag2 folders, bare MCAP files and ROS 1 bags."""

from __future__ import annotations

import sqlite3
import struct
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

import numpy as np

from grader.recordings import RecordingError
from grader.recordings.model import DEFAULT_TOPIC, CloudMessage, Field

if TYPE_CHECKING:
    from collections.abc import Iterator

POINTCLOUD2 = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2")

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROS1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_RECORD = struct.Struct("<BQ")
_MESSAGE = struct.Struct("<HIQQ")

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_CHUNK_INDEX, _OP_STATISTICS, _OP_DATA_END = 8, 11, 15


# --------------------------------------------------------------------------- message parsing


def _malformed(where: str, why: str) -> RecordingError:
    return RecordingError(f"{where}: malformed sensor_msgs/PointCloud2: {why}")


def parse_cdr(
    buf: bytes | memoryview, start: int, end: int, index: int, where: str
) -> CloudMessage:
    """Parse a CDR-serialized ROS 2 ``sensor_msgs/msg/PointCloud2`` without copying ``data``.

    Args:
        buf: A buffer holding the serialized message at ``buf[start:end]``.
        start: Where the message (its 4-byte encapsulation header) starts.
        end: Where it ends.
        index: The message's position on its topic.
        where: Names the message in errors (recording and frame).

    Returns:
        The message; ``data`` is a read-only view into ``buf``.

    Raises:
        RecordingError: The bytes are not a PointCloud2.
    """
    if end - start < 4 or buf[start] != 0 or buf[start + 1] not in (0, 1):
        raise _malformed(where, "no CDR encapsulation header")
    e = "<" if buf[start + 1] == 1 else ">"
    base = start + 4
    pos = base
    try:

        def u32() -> int:
            nonlocal pos
            pos += (-(pos - base)) % 4
            (v,) = struct.unpack_from(e + "I", buf, pos)
            pos += 4
            return v

        def string() -> str:
            nonlocal pos
            n = u32()
            if n == 0 or pos + n > end:
                raise _malformed(where, "string runs past the message")
            raw = bytes(buf[pos : pos + n - 1])
            pos += n
            return raw.decode("utf-8", "replace")

        sec = struct.unpack_from(e + "i", buf, pos)[0]
        pos += 4
        nanosec = u32()
        frame_id = string()
        height, width, nfields = u32(), u32(), u32()
        if nfields > 1024:
            raise _malformed(where, f"{nfields} fields")
        fields = []
        for _ in range(nfields):
            name = string()
            offset = u32()
            datatype = buf[pos]
            pos += 1
            count = u32()
            fields.append(Field(name, offset, datatype, count))
        is_bigendian = bool(buf[pos])
        pos += 1
        point_step, row_step, n = u32(), u32(), u32()
        if pos + n > end:
            raise _malformed(where, f"data of {n} bytes runs past the message")
        data = np.frombuffer(buf, dtype=np.uint8, count=n, offset=pos)
        pos += n
        is_dense = bool(buf[pos]) if pos < end else False
    except (struct.error, IndexError) as exc:
        raise _malformed(where, "truncated") from exc
    return CloudMessage(
        stamp_ns=sec * 1_000_000_000 + nanosec,
        frame_id=frame_id,
        height=height,
        width=width,
        fields=fields,
        is_bigendian=is_bigendian,
        point_step=point_step,
        row_step=row_step,
        data=data,
        is_dense=is_dense,
        index=index,
    )


def parse_ros1(buf: bytes | memoryview, index: int, where: str) -> CloudMessage:
    """Parse a ROS 1 serialized ``sensor_msgs/PointCloud2`` without copying ``data``.

    Args:
        buf: The serialized message.
        index: The message's position on its topic.
        where: Names the message in errors.

    Returns:
        The message; ``data`` is a read-only view into ``buf``.

    Raises:
        RecordingError: The bytes are not a PointCloud2.
    """
    end = len(buf)
    pos = 0
    try:

        def u32() -> int:
            nonlocal pos
            (v,) = _U32.unpack_from(buf, pos)
            pos += 4
            return v

        def string() -> str:
            nonlocal pos
            n = u32()
            if pos + n > end:
                raise _malformed(where, "string runs past the message")
            raw = bytes(buf[pos : pos + n])
            pos += n
            return raw.decode("utf-8", "replace")

        _seq, sec, nsec = u32(), u32(), u32()
        frame_id = string()
        height, width, nfields = u32(), u32(), u32()
        if nfields > 1024:
            raise _malformed(where, f"{nfields} fields")
        fields = []
        for _ in range(nfields):
            name = string()
            offset = u32()
            datatype = buf[pos]
            pos += 1
            fields.append(Field(name, offset, datatype, u32()))
        is_bigendian = bool(buf[pos])
        pos += 1
        point_step, row_step, n = u32(), u32(), u32()
        if pos + n > end:
            raise _malformed(where, f"data of {n} bytes runs past the message")
        data = np.frombuffer(buf, dtype=np.uint8, count=n, offset=pos)
        pos += n
        is_dense = bool(buf[pos]) if pos < end else False
    except (struct.error, IndexError) as exc:
        raise _malformed(where, "truncated") from exc
    return CloudMessage(
        stamp_ns=sec * 1_000_000_000 + nsec,
        frame_id=frame_id,
        height=height,
        width=width,
        fields=fields,
        is_bigendian=is_bigendian,
        point_step=point_step,
        row_step=row_step,
        data=data,
        is_dense=is_dense,
        index=index,
    )


# --------------------------------------------------------------------------- MCAP


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    return bytes(buf[pos : pos + n]).decode("utf-8", "replace"), pos + n


def _decompress(path: Path, compression: str, data: memoryview, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard

        out = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    elif compression == "lz4":
        import lz4.frame

        out = lz4.frame.decompress(data)
    else:
        raise RecordingError(f"{path}: MCAP chunk compression {compression!r} is not supported")
    if len(out) != size:
        raise RecordingError(f"{path}: MCAP chunk decompressed to {len(out)} bytes, not {size}")
    return out


class _Mcap:
    """An open MCAP file: its channels, and its chunk index when the summary has one."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.file: BinaryIO = path.open("rb")
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, int, str]] = {}  # id -> (topic, schema, encoding)
        # The channels of the topic being read; grows as a linear scan meets their records.
        self._topic: str | None = None
        self._wanted: set[int] = set()
        self.chunk_indexes: list[tuple[int, int, int, frozenset[int] | None]] = []
        self.counts: dict[int, int] | None = None
        self.indexed = False
        if self.file.read(8) != MCAP_MAGIC:
            self.file.close()
            raise RecordingError(f"{path}: not an MCAP file")
        self._read_summary()

    def close(self) -> None:
        self.file.close()

    def _read_summary(self) -> None:
        f = self.file
        size = f.seek(0, 2)
        if size < 8 + 9 + 20 + 8:
            return
        f.seek(size - 8 - 29)
        tail = f.read(29 + 8)
        if tail[29:] != MCAP_MAGIC or tail[0] != _OP_FOOTER:
            return  # unfinished file (recording killed): no summary, scan it linearly
        summary_start = _U64.unpack_from(tail, 9)[0]
        if summary_start == 0 or summary_start >= size:
            return
        f.seek(summary_start)
        summary = f.read(size - 8 - 29 - summary_start)
        pos = 0
        while pos + 9 <= len(summary):
            op, n = _RECORD.unpack_from(summary, pos)
            body = pos + 9
            if op == _OP_SCHEMA:
                self._schema(summary, body)
            elif op == _OP_CHANNEL:
                self._channel(summary, body)
            elif op == _OP_CHUNK_INDEX:
                self._chunk_index(summary, body)
            elif op == _OP_STATISTICS:
                self._statistics(summary, body)
            pos = body + n
        self.indexed = bool(self.chunk_indexes)

    def _schema(self, buf: bytes, pos: int) -> None:
        (sid,) = _U16.unpack_from(buf, pos)
        name, _ = _string(buf, pos + 2)
        self.schemas[sid] = name

    def _channel(self, buf: bytes, pos: int) -> None:
        cid, sid = struct.unpack_from("<HH", buf, pos)
        topic, pos = _string(buf, pos + 4)
        encoding, _ = _string(buf, pos)
        self.channels[cid] = (topic, sid, encoding)
        if topic == self._topic:
            self._wanted.add(cid)

    def _chunk_index(self, buf: bytes, pos: int) -> None:
        start_time, _end, offset, length = struct.unpack_from("<QQQQ", buf, pos)
        (n,) = _U32.unpack_from(buf, pos + 32)
        ids = frozenset(_U16.unpack_from(buf, pos + 36 + k)[0] for k in range(0, n, 10))
        # An empty map means "not indexed", not "no messages": such a chunk must be opened.
        self.chunk_indexes.append((start_time, offset, length, ids or None))

    def _statistics(self, buf: bytes, pos: int) -> None:
        (n,) = _U32.unpack_from(buf, pos + 42)
        counts = {}
        for k in range(0, n, 10):
            cid, count = struct.unpack_from("<HQ", buf, pos + 46 + k)
            counts[cid] = count
        self.counts = counts

    def _records(self) -> Iterator[tuple[int, bytes]]:
        """Top-level records of the data section, one in memory at a time."""
        f = self.file
        f.seek(8)
        while True:
            head = f.read(9)
            if len(head) == 0:
                return
            if len(head) < 9:
                raise RecordingError(f"{self.path}: MCAP file is truncated")
            op, n = _RECORD.unpack(head)
            if op in (_OP_DATA_END, _OP_FOOTER):
                return
            body = f.read(n)
            if len(body) < n:
                raise RecordingError(f"{self.path}: MCAP file is truncated")
            yield op, body

    def scan_channels(self) -> None:
        """Learn channels from the data section (files without a summary).

        A truncated file keeps the channels met before the cut; reading its messages then
        fails where the cut is, after yielding the complete ones.
        """
        try:
            self._scan_channels()
        except RecordingError:
            if not self.channels:
                raise

    def _scan_channels(self) -> None:
        for op, body in self._records():
            if op == _OP_SCHEMA:
                self._schema(body, 0)
            elif op == _OP_CHANNEL:
                self._channel(body, 0)
            elif op == _OP_CHUNK:
                chunk, start, _ = self._open_chunk(body)
                for iop, ibody in self._inner(chunk, start):
                    if iop == _OP_SCHEMA:
                        self._schema(chunk, ibody)
                    elif iop == _OP_CHANNEL:
                        self._channel(chunk, ibody)

    def _open_chunk(self, body: bytes) -> tuple[bytes, int, int]:
        (size,) = _U64.unpack_from(body, 16)
        compression, pos = _string(body, 28)
        (n,) = _U64.unpack_from(body, pos)
        pos += 8
        if compression == "":
            # Zero-copy: the records stay in the body read from the file.
            return body, pos, pos + n
        out = _decompress(self.path, compression, memoryview(body)[pos : pos + n], size)
        return out, 0, len(out)

    @staticmethod
    def _inner(chunk: bytes, start: int, end: int | None = None) -> Iterator[tuple[int, int]]:
        end = len(chunk) if end is None else end
        pos = start
        while pos + 9 <= end:
            op, n = _RECORD.unpack_from(chunk, pos)
            yield op, pos + 9
            pos += 9 + n

    def _chunk_messages(
        self, chunk: bytes, start: int, end: int
    ) -> list[tuple[int, int, int, int]]:
        wanted = self._wanted
        found = []
        pos = start
        while pos + 9 <= end:
            op, n = _RECORD.unpack_from(chunk, pos)
            body = pos + 9
            if op == _OP_MESSAGE:
                cid, _seq, log_time, _pub = _MESSAGE.unpack_from(chunk, body)
                if cid in wanted:
                    found.append((log_time, cid, body + 22, body + n))
            elif op == _OP_SCHEMA:
                self._schema(chunk, body)
            elif op == _OP_CHANNEL:
                self._channel(chunk, body)
            pos = body + n
        # Within a chunk, play order is log time; the sort is stable for equal times.
        found.sort(key=lambda m: m[0])
        return found

    def messages(self, topic: str) -> Iterator[tuple[int, bytes, int, int]]:
        """Yield ``(channel id, buffer, start, end)`` of each message on a topic."""
        self._topic = topic
        self._wanted = wanted = {c for c, (t, _s, _e) in self.channels.items() if t == topic}
        if self.indexed:
            f = self.file
            for _t, offset, length, ids in sorted(self.chunk_indexes, key=lambda c: c[:2]):
                if ids is not None and not (ids & wanted):
                    continue  # e.g. a chunk of camera images only: never decompressed
                f.seek(offset)
                head = f.read(9)
                op, n = _RECORD.unpack(head)
                if op != _OP_CHUNK or n + 9 > length:
                    raise RecordingError(f"{self.path}: bad chunk index at offset {offset}")
                body = f.read(n)
                if len(body) < n:
                    raise RecordingError(f"{self.path}: MCAP file is truncated")
                chunk, start, end = self._open_chunk(body)
                del body
                for _lt, cid, s, e in self._chunk_messages(chunk, start, end):
                    yield cid, chunk, s, e
                # Drop this chunk before the next one is read, so at most one is alive here.
                del chunk
            return
        for op, body in self._records():
            if op == _OP_SCHEMA:
                self._schema(body, 0)
            elif op == _OP_CHANNEL:
                self._channel(body, 0)
            elif op == _OP_MESSAGE:
                (cid,) = _U16.unpack_from(body, 0)
                if cid in wanted:
                    yield cid, body, 22, len(body)
            elif op == _OP_CHUNK:
                chunk, start, end = self._open_chunk(body)
                for _lt, cid, s, e in self._chunk_messages(chunk, start, end):
                    yield cid, chunk, s, e
                del chunk

    def topics(self) -> dict[str, str]:
        if not self.channels:
            self.scan_channels()
        return {t: self.schemas.get(sid, "") for t, sid, _e in self.channels.values()}


def _mcap_channel_ids(mc: _Mcap, topic: str) -> set[int]:
    return {cid for cid, (t, _s, _e) in mc.channels.items() if t == topic}


def _mcap_messages(path: Path, topic: str, first: int) -> Iterator[CloudMessage]:
    mc = _Mcap(path)
    try:
        index = first
        for cid, buf, s, e in mc.messages(topic):
            where = f"{path}: {topic} message #{index}"
            encoding = mc.channels[cid][2]
            if encoding == "cdr":
                msg = parse_cdr(buf, s, e, index, where)
            elif encoding == "ros1":
                msg = parse_ros1(memoryview(buf)[s:e], index, where)
            else:
                raise RecordingError(f"{where}: message encoding {encoding!r} is not supported")
            del buf
            yield msg
            del msg
            index += 1
    finally:
        mc.close()


def _mcap_count(path: Path, topic: str) -> int:
    mc = _Mcap(path)
    try:
        if mc.counts is not None and mc.channels:
            return sum(mc.counts.get(c, 0) for c in _mcap_channel_ids(mc, topic))
    finally:
        mc.close()
    return sum(1 for _ in _mcap_messages(path, topic, 0))


def _mcap_topics(path: Path) -> dict[str, str]:
    mc = _Mcap(path)
    try:
        return mc.topics()
    finally:
        mc.close()


# --------------------------------------------------------------------------- sqlite3 (.db3)


def _connect(path: Path) -> sqlite3.Connection:
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro&immutable=1", uri=True)
        con.execute("SELECT id, name, type FROM topics LIMIT 1").fetchall()
    except sqlite3.DatabaseError as exc:
        raise RecordingError(f"{path}: not a rosbag2 sqlite3 file: {exc}") from exc
    return con


def _db3_topics(path: Path) -> dict[str, str]:
    con = _connect(path)
    try:
        return {name: typ for _id, name, typ in con.execute("SELECT id, name, type FROM topics")}
    finally:
        con.close()


def _db3_ids(con: sqlite3.Connection, topic: str) -> list[int]:
    return [r[0] for r in con.execute("SELECT id FROM topics WHERE name = ?", (topic,))]


def _db3_messages(path: Path, topic: str, first: int) -> Iterator[CloudMessage]:
    con = _connect(path)
    try:
        ids = _db3_ids(con, topic)
        marks = ",".join("?" * len(ids)) or "NULL"
        rows = con.execute(
            f"SELECT data FROM messages WHERE topic_id IN ({marks}) ORDER BY timestamp, id", ids
        )
        index = first
        for (data,) in rows:  # the cursor fetches row by row
            yield parse_cdr(data, 0, len(data), index, f"{path}: {topic} message #{index}")
            index += 1
    finally:
        con.close()


def _db3_count(path: Path, topic: str) -> int:
    con = _connect(path)
    try:
        ids = _db3_ids(con, topic)
        marks = ",".join("?" * len(ids)) or "NULL"
        query = f"SELECT COUNT(*) FROM messages WHERE topic_id IN ({marks})"
        (n,) = con.execute(query, ids).fetchone()
        return int(n)
    finally:
        con.close()


# --------------------------------------------------------------------------- ROS 1


def _ros1_reader(path: Path):  # noqa: ANN202 - rosbags type, imported lazily
    from rosbags.rosbag1 import Reader, ReaderError

    reader = Reader(path)
    try:
        reader.open()
    except ReaderError as exc:
        raise RecordingError(f"{path}: not a readable ROS 1 bag: {exc}") from exc
    return reader


def _ros1_topics(path: Path) -> dict[str, str]:
    reader = _ros1_reader(path)
    try:
        return {c.topic: c.msgtype for c in reader.connections}
    finally:
        reader.close()


def _ros1_messages(path: Path, topic: str, first: int) -> Iterator[CloudMessage]:
    reader = _ros1_reader(path)
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        index = first
        for _conn, _t, raw in reader.messages(connections=conns):
            yield parse_ros1(raw, index, f"{path}: {topic} message #{index}")
            index += 1
    finally:
        reader.close()


def _ros1_count(path: Path, topic: str) -> int:
    reader = _ros1_reader(path)
    try:
        return sum(c.msgcount for c in reader.connections if c.topic == topic)
    finally:
        reader.close()


# --------------------------------------------------------------------------- rosbag2 folders


def _metadata(folder: Path) -> dict | None:
    meta = folder / "metadata.yaml"
    if not meta.is_file():
        return None
    import yaml

    try:
        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
        doc = yaml.load(meta.read_text("utf-8"), Loader=loader)
        info = doc["rosbag2_bagfile_information"]
    except (yaml.YAMLError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{meta}: not a rosbag2 metadata.yaml: {exc}") from exc
    if not isinstance(info, dict):
        raise RecordingError(f"{meta}: not a rosbag2 metadata.yaml")
    return info


def _folder_files(folder: Path) -> tuple[list[Path], bool]:
    """The storage files of a rosbag2 folder, and whether rosbags must read them."""
    info = _metadata(folder)
    if info is None:
        files = sorted([*folder.glob("*.mcap"), *folder.glob("*.db3")])
        if not files:
            raise RecordingError(
                f"{folder}: not a recording (no metadata.yaml, .mcap or .db3 in the folder)"
            )
        return files, False
    names = info.get("relative_file_paths") or [f["path"] for f in info.get("files") or []]
    files = [folder / str(n) for n in names]
    for f in files:
        if not f.is_file():
            raise RecordingError(f"{folder}: metadata.yaml lists {f.name}, which is missing")
    # File or message compression is rare; leave it to the rosbags reader.
    compressed = info.get("compression_mode") not in (None, "", "none", "NONE")
    return files, compressed


def _rosbags2_topics(folder: Path) -> dict[str, str]:
    from rosbags.rosbag2 import Reader

    with Reader(folder) as reader:
        return {c.topic: c.msgtype for c in reader.connections}


def _rosbags2_messages(folder: Path, topic: str) -> Iterator[CloudMessage]:
    from rosbags.rosbag2 import Reader

    with Reader(folder) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for index, (_c, _t, raw) in enumerate(reader.messages(connections=conns)):
            yield parse_cdr(raw, 0, len(raw), index, f"{folder}: {topic} message #{index}")


# --------------------------------------------------------------------------- dispatch


def _kind(path: Path) -> str:
    if path.is_dir():
        return "folder"
    if not path.is_file():
        raise RecordingError(f"{path}: no such recording")
    with path.open("rb") as f:
        head = f.read(16)
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(ROS1_MAGIC):
        return "ros1"
    if head.startswith(SQLITE_MAGIC):
        return "db3"
    raise RecordingError(
        f"{path}: not a recording (expected a rosbag2 folder, an .mcap, a .db3 or a ROS 1 .bag)"
    )


def _file_kind(path: Path) -> str:
    kind = _kind(path)
    if kind not in ("mcap", "db3"):
        raise RecordingError(f"{path}: not an MCAP or sqlite3 storage file")
    return kind


# Low-level failures a damaged file can raise from the decompressors, struct and sqlite: each
# becomes a RecordingError naming the file, so a bad recording is a clear error, not a crash.
_DAMAGE: tuple[type[BaseException], ...] = (
    struct.error, ValueError, IndexError, KeyError, OverflowError, EOFError, UnicodeDecodeError,
    RuntimeError, sqlite3.Error, OSError, TypeError, MemoryError,
)
try:
    from zstandard import ZstdError

    _DAMAGE += (ZstdError,)
except ImportError:  # pragma: no cover - zstandard is a dependency
    pass


def _damaged(path: Path, exc: BaseException) -> RecordingError:
    return RecordingError(f"{path}: damaged or unreadable recording: {type(exc).__name__}: {exc}")


def _guarded(fn):  # noqa: ANN001, ANN202 - a plain decorator
    import functools

    @functools.wraps(fn)
    def wrapper(path: Path | str, *args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        try:
            return fn(path, *args, **kwargs)
        except RecordingError:
            raise
        except _DAMAGE as exc:
            raise _damaged(Path(path), exc) from exc

    return wrapper


def _guarded_iter(path: Path, it: Iterator[CloudMessage]) -> Iterator[CloudMessage]:
    try:
        yield from it
    except RecordingError:
        raise
    except _DAMAGE as exc:
        raise _damaged(path, exc) from exc


@_guarded
def list_topics(path: Path | str) -> dict[str, str]:
    """Return the topics of a recording and their message types.

    Args:
        path: A rosbag2 folder, a bare ``.mcap`` or ``.db3``, or a ROS 1 ``.bag``.

    Returns:
        ``{topic: msgtype}``, e.g. ``{"/oakd/points": "sensor_msgs/msg/PointCloud2"}``.

    Raises:
        RecordingError: The path is not a readable recording.
    """
    path = Path(path)
    kind = _kind(path)
    if kind == "mcap":
        return _mcap_topics(path)
    if kind == "db3":
        return _db3_topics(path)
    if kind == "ros1":
        return _ros1_topics(path)
    files, compressed = _folder_files(path)
    if compressed:
        return _rosbags2_topics(path)
    topics: dict[str, str] = {}
    for f in files:
        topics.update(_mcap_topics(f) if _file_kind(f) == "mcap" else _db3_topics(f))
    return topics


def _check_topic(path: Path, topic: str) -> None:
    topics = list_topics(path)
    if topic not in topics:
        have = ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "none"
        raise RecordingError(f"{path}: no topic {topic}; the recording has: {have}")
    if topics[topic] not in POINTCLOUD2:
        raise RecordingError(
            f"{path}: topic {topic} carries {topics[topic]}, not sensor_msgs/msg/PointCloud2"
        )


def read_clouds(path: Path | str, topic: str = DEFAULT_TOPIC) -> Iterator[CloudMessage]:
    """Yield the PointCloud2 messages of one topic in play order, one in memory at a time.

    The topic is checked before the first message is yielded. Each message's ``data`` is a
    read-only view into the chunk it came from; keeping a message keeps that chunk alive.

    Args:
        path: A rosbag2 folder (MCAP or sqlite3 storage), a bare ``.mcap`` or ``.db3``, or a
            ROS 1 ``.bag``.
        topic: The cloud topic.

    Yields:
        Messages, ``index`` counting from 0.

    Raises:
        RecordingError: Not a recording, no such topic (the message lists the topics there
            are), a topic of another type, or a malformed message (named by its index).
    """
    path = Path(path)
    _guarded(_check_topic)(path, topic)
    return _guarded_iter(path, _read(path, topic))


def _read(path: Path, topic: str) -> Iterator[CloudMessage]:
    kind = _kind(path)
    if kind == "mcap":
        yield from _mcap_messages(path, topic, 0)
    elif kind == "db3":
        yield from _db3_messages(path, topic, 0)
    elif kind == "ros1":
        yield from _ros1_messages(path, topic, 0)
    else:
        files, compressed = _folder_files(path)
        if compressed:
            yield from _rosbags2_messages(path, topic)
            return
        first = 0
        for f in files:
            read = _mcap_messages if _file_kind(f) == "mcap" else _db3_messages
            for msg in read(f, topic, first):
                yield msg
                first = msg.index + 1


@_guarded
def count_clouds(path: Path | str, topic: str = DEFAULT_TOPIC) -> int:
    """Count the messages on a topic, from the recording's index where it has one.

    Args:
        path: A recording, as for :func:`read_clouds`.
        topic: The cloud topic.

    Returns:
        The number of messages.

    Raises:
        RecordingError: As for :func:`read_clouds`.
    """
    path = Path(path)
    _check_topic(path, topic)
    kind = _kind(path)
    if kind == "mcap":
        return _mcap_count(path, topic)
    if kind == "db3":
        return _db3_count(path, topic)
    if kind == "ros1":
        return _ros1_count(path, topic)
    files, compressed = _folder_files(path)
    if compressed:
        return sum(1 for _ in _rosbags2_messages(path, topic))
    return sum(
        _mcap_count(f, topic) if _file_kind(f) == "mcap" else _db3_count(f, topic) for f in files
    )
