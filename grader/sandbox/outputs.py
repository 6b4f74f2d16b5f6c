"""The worker's output read as untrusted data: fields, errors, arrays, clouds, values, markers."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from grader import spill
from grader.evidence import MarkerData, ObjectValue, PublishedCloud, StudentError
from grader.recordings import RecordingError
from grader.recordings.cloud import decode_cloud
from grader.recordings.model import CloudMessage, Field
from grader.sandbox.protocol import MAX_ARRAY_BYTES, MAX_CLOUD_BYTES, MAX_DEPTH, MAX_ITEMS, MAX_STR
from grader.sandbox.sources import Sources

_KINDS = {"exception", "timeout", "memory", "crash", "exit", "killed", "missing", "not-run"}
_ARRAY_NAME = re.compile(r"^arrays/a\d{1,3}_\d{5,8}\.npy$")


class Malformed(Exception):
    """Malformed worker output (recorded against the student, never raised)."""


class OutputReader:
    """Reads what the worker wrote under its ``out/`` folder, checking every part of it."""

    def __init__(self, out: Path, sources: Sources) -> None:
        """Args:
            out: The job's output folder (``events.jsonl``, ``arrays/``).
            sources: The submission's files, to name the loop a timed-out call was in.
        """
        self.out = out
        self.sources = sources

    def probe_value(self, v: Any) -> Any:
        """A probe's encoded return value, decoded within the item cap.

        Raises:
            Malformed: The value is too large, too deep or not a value the worker writes.
        """
        return self.value(v, 0, [MAX_ITEMS])

    def error(self, e: Any) -> StudentError:
        """A student error from the worker's encoding; a timeout names the loop it was in."""
        if not isinstance(e, dict):
            return StudentError("exception", "failed (no error details)")
        kind = e.get("kind") if e.get("kind") in _KINDS else "exception"
        tb = []
        for f in list_of(e.get("traceback"))[:30]:
            if isinstance(f, dict):
                tb.append({"file": opt_text(f.get("file"), 500), "line": opt_int(f.get("line")),
                           "func": text_of(f.get("func"), 200), "text": text_of(f.get("text"), 500)})
        err = StudentError(kind=kind, message=text_of(e.get("message")) or "failed",
                           file=opt_text(e.get("file"), 500), line=opt_int(e.get("line")),
                           text=opt_text(e.get("text"), 500), traceback=tb)
        if kind == "timeout":
            self.sources.at_loop(err)
        return err

    def array(self, ref: Any, cap: int) -> np.ndarray:
        """The array file ``ref`` names (read once, then removed).

        Raises:
            Malformed: A bad name, a missing, oversized or unreadable file.
        """
        if not isinstance(ref, str) or not _ARRAY_NAME.match(ref):
            raise Malformed("bad array reference")
        path = self.out / ref
        try:
            size = path.stat().st_size
        except OSError as exc:
            raise Malformed("array file missing") from exc
        if size > cap + 4096:
            raise Malformed("array file too large")
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            raise Malformed(f"array file unreadable: {exc}") from exc
        finally:
            # Read once: the disk holds only what the parent has not consumed yet.
            path.unlink(missing_ok=True)
        if not isinstance(arr, np.ndarray):
            raise Malformed("not an array")
        return arr

    def cloud(self, c: Any) -> PublishedCloud | None:
        """A published cloud, decoded; what cannot be read is its ``problem``, not raised."""
        if not isinstance(c, dict):
            return None
        fields = []
        problem = opt_text(c.get("problem"), 500)
        for f in list_of(c.get("fields"))[:64]:
            if isinstance(f, dict):
                fields.append({"name": text_of(f.get("name"), 64), "offset": int_of(f.get("offset")),
                               "datatype": int_of(f.get("datatype")), "count": int_of(f.get("count"))})
        pc = PublishedCloud(topic=text_of(c.get("topic"), 300), frame_id=text_of(c.get("frame_id"), 300),
                            height=int_of(c.get("height")), width=int_of(c.get("width")),
                            point_step=int_of(c.get("point_step")), row_step=int_of(c.get("row_step")),
                            data_len=int_of(c.get("data_len")), fields=fields, cloud=None,
                            problem=problem)
        if problem or "data" not in c:
            pc.problem = problem or "no data"
            return pc
        try:
            data = self.array(c["data"], MAX_CLOUD_BYTES)
        except Malformed as exc:
            pc.problem = str(exc)
            return pc
        if data.dtype != np.uint8 or data.ndim != 1 or data.size != pc.data_len:
            pc.problem = "data array does not match its header"
            return pc
        msg = CloudMessage(
            stamp_ns=int_of(c.get("stamp_ns")), frame_id=pc.frame_id, height=pc.height,
            width=pc.width,
            fields=[Field(f["name"], f["offset"], f["datatype"], f["count"]) for f in fields],
            is_bigendian=c.get("is_bigendian") is True, point_step=pc.point_step,
            row_step=pc.row_step, data=data, is_dense=c.get("is_dense") is True)
        try:
            # Kept in the grade's spill files, not the heap: every frame's clouds are read
            # again by the checks and the report, long after this frame.
            pc.cloud = spill.keep(decode_cloud(msg))
        except RecordingError as exc:
            pc.problem = str(exc)[:MAX_STR]
        return pc

    def value(self, v: Any, depth: int, budget: list[int]) -> Any:
        """An encoded value; ``budget`` (one item) counts down the entries left.

        Raises:
            Malformed: Too large, too deep, or not an encoding the worker writes.
        """
        budget[0] -= 1
        if budget[0] < 0 or depth > MAX_DEPTH + 2:
            raise Malformed("value too large or too deep")
        if v is None or isinstance(v, (bool, int, float)):
            return v
        if isinstance(v, str):
            return v[: MAX_STR * 4]
        if isinstance(v, list):
            return [self.value(x, depth + 1, budget) for x in v]
        if not isinstance(v, dict):
            raise Malformed("unexpected value")
        if "__npy__" in v:
            arr = self.array(v["__npy__"], MAX_ARRAY_BYTES)
            shape = v.get("shape")
            if not isinstance(shape, list) or tuple(shape) != arr.shape:
                raise Malformed("array shape does not match")
            if str(arr.dtype) != v.get("dtype"):
                raise Malformed("array dtype does not match")
            return arr
        if "__tuple__" in v:
            return tuple(self.value(x, depth + 1, budget) for x in list_of(v["__tuple__"]))
        if "__dict__" in v:
            out = {}
            for pair in list_of(v["__dict__"]):
                if not isinstance(pair, list) or len(pair) != 2:
                    raise Malformed("bad dict entry")
                k = self.value(pair[0], depth + 1, budget)
                out[_hashable(k)] = self.value(pair[1], depth + 1, budget)
            return out
        if "__object__" in v:
            attrs = v.get("attrs")
            return ObjectValue(type=text_of(v.get("__object__"), 200), repr=text_of(v.get("repr")),
                               attrs={str(k)[:200]: self.value(x, depth + 1, budget)
                                      for k, x in attrs.items()} if isinstance(attrs, dict)
                               else {})
        return {str(k)[:200]: self.value(x, depth + 1, budget) for k, x in v.items()}


def text_of(v: Any, cap: int = MAX_STR) -> str:
    if not isinstance(v, str):
        return ""
    return v if len(v) <= cap else v[:cap] + "..."


def opt_text(v: Any, cap: int = MAX_STR) -> str | None:
    return text_of(v, cap) if isinstance(v, str) else None


def int_of(v: Any) -> int:
    return v if isinstance(v, int) and not isinstance(v, bool) and abs(v) < 2**63 else 0


def opt_int(v: Any) -> int | None:
    return v if isinstance(v, int) and not isinstance(v, bool) and abs(v) < 2**63 else None


def nonneg(v: Any) -> float:
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0:
        return float(v)
    return 0.0


def list_of(v: Any) -> list[Any]:
    return v if isinstance(v, list) else []


def field_of(d: Any, k: str) -> Any:
    return d.get(k) if isinstance(d, dict) else None


def _hashable(k: Any) -> Any:
    if isinstance(k, list):
        return tuple(_hashable(x) for x in k)
    if isinstance(k, (np.ndarray, dict, ObjectValue)):
        return repr(k)[:200]
    return k


def plain_json(v: Any, depth: int = 0) -> Any:
    if depth > 6:
        return None
    if v is None or isinstance(v, (bool, int, float)):
        return v
    if isinstance(v, str):
        return v[:MAX_STR]
    if isinstance(v, list):
        return [plain_json(x, depth + 1) for x in v[:1000]]
    if isinstance(v, dict):
        return {str(k)[:200]: plain_json(x, depth + 1) for k, x in list(v.items())[:500]}
    return None


def _floats(v: Any, n: int) -> tuple[float, ...] | None:
    if not isinstance(v, list) or len(v) != n:
        return None
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        return None
    return tuple(float(x) for x in v)


def read_marker(m: Any) -> tuple[MarkerData | None, str]:
    if not isinstance(m, dict):
        return None, "not a marker"
    pos, ori = _floats(m.get("position"), 3), _floats(m.get("orientation"), 4)
    scale, color = _floats(m.get("scale"), 3), _floats(m.get("color"), 4)
    nums = [m.get(k) for k in ("id", "type", "action")]
    if None in (pos, ori, scale, color) or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
            for x in nums):
        return None, "marker fields are not numbers"
    return MarkerData(topic=text_of(m.get("topic"), 300), ns=text_of(m.get("ns"), 300), id=int(nums[0]),
                      type=int(nums[1]), action=int(nums[2]), frame_id=text_of(m.get("frame_id"), 300),
                      position=pos, orientation=ori, scale=scale, color=color,
                      text=text_of(m.get("text"))), ""
