"""Worker side: turn student values and published messages into JSON + .npy files."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from grader.sandbox.protocol import (
    MAX_ARRAY_BYTES,
    MAX_CLOUD_BYTES,
    MAX_DEPTH,
    MAX_ITEMS,
    MAX_MARKERS_PER_FRAME,
    MAX_STR,
)


class ArrayStore:
    """Writes arrays under ``out/arrays`` with unique names and a total byte budget.

    Args:
        out_dir: The job's ``out`` folder.
        prefix: Name prefix (the worker attempt), so a restarted worker never overwrites.
        budget: Bytes one frame or probe may write (``reset`` starts the next one's).
    """

    def __init__(self, out_dir: str, prefix: str, budget: int) -> None:
        self.folder = os.path.join(out_dir, "arrays")
        os.makedirs(self.folder, exist_ok=True)
        self.prefix = prefix
        self.budget = budget
        self.used = 0
        self.n = 0
        self.harness: Any = None  # the guards' harness-mode context factory, once installed

    def reset(self) -> None:
        """Start a new item's budget (the parent deletes the files it has read)."""
        self.used = 0

    def save(self, arr: np.ndarray, cap: int = MAX_ARRAY_BYTES) -> tuple[str | None, str | None]:
        """Save one array; returns (relative name, None) or (None, why not)."""
        if arr.dtype.hasobject or arr.dtype.fields is not None:
            return None, f"array of dtype {arr.dtype} not saved"
        if arr.nbytes > cap:
            return None, f"array of {arr.nbytes} bytes exceeds the {cap}-byte cap"
        if self.used + arr.nbytes > self.budget:
            return None, "output budget of this frame/probe exhausted"
        name = f"{self.prefix}_{self.n:05d}.npy"
        self.n += 1
        path = os.path.join(self.folder, name)
        if self.harness is not None:
            with self.harness():
                np.save(path, np.ascontiguousarray(arr), allow_pickle=False)
        else:
            np.save(path, np.ascontiguousarray(arr), allow_pickle=False)
        self.used += arr.nbytes
        return f"arrays/{name}", None


def _s(v: Any, cap: int = MAX_STR) -> str:
    try:
        text = v if isinstance(v, str) else str(v)
    except Exception as exc:  # noqa: BLE001 - student __str__
        text = f"<str() failed: {type(exc).__name__}>"
    return text if len(text) <= cap else text[:cap] + "..."


def _num(v: Any) -> float | None:
    try:
        return float(v)
    except Exception:  # noqa: BLE001 - student values of any type
        return None


def encode_value(v: Any, store: ArrayStore, depth: int = 0, budget: list[int] | None = None
                 ) -> Any:
    """Encode a return value (docs/architecture.md): ``__npy__``, ``__tuple__``, ``__object__``.

    Dicts with non-string keys become ``{"__dict__": [[key, value], ...]}``.

    Args:
        v: The value.
        store: Where arrays go.
        depth: Current nesting.
        budget: Remaining item count (shared through the recursion).

    Returns:
        A JSON-able value.
    """
    if budget is None:
        budget = [MAX_ITEMS]
    budget[0] -= 1
    if budget[0] < 0 or depth > MAX_DEPTH:
        return {"__object__": type(v).__name__, "repr": "<not encoded: too large or too deep>"}
    if v is None or isinstance(v, (bool, str, int)) and not isinstance(v, np.generic):
        if isinstance(v, str):
            return _s(v)
        if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 2**63:
            return float(v)
        return v
    if isinstance(v, float):
        return float(v)
    if isinstance(v, np.generic):
        if isinstance(v, np.bool_):
            return bool(v)
        if isinstance(v, np.integer):
            return int(v)
        if isinstance(v, np.floating):
            return float(v)
        return {"__object__": type(v).__name__, "repr": _s(repr(v))}
    if isinstance(v, np.ndarray):
        if v.dtype.hasobject:
            if v.size <= 1000:
                return {"__object__": "ndarray[object]", "repr": _s(repr(v)),
                        "list": [encode_value(x, store, depth + 1, budget) for x in v.ravel()],
                        "shape": list(v.shape)}
            return {"__object__": "ndarray[object]", "repr": _s(repr(v)[:200])}
        name, why = store.save(v)
        if name is None:
            return {"__object__": "ndarray", "repr": f"shape {v.shape} {v.dtype}: {why}"}
        return {"__npy__": name, "shape": list(v.shape), "dtype": str(v.dtype)}
    if isinstance(v, tuple):
        return {"__tuple__": [encode_value(x, store, depth + 1, budget) for x in v[:MAX_ITEMS]]}
    if isinstance(v, (list, set, frozenset)):
        items = list(v)[:MAX_ITEMS]
        return [encode_value(x, store, depth + 1, budget) for x in items]
    if isinstance(v, Mapping):
        items = list(v.items())[:MAX_ITEMS]
        if all(isinstance(k, str) and not k.startswith("__") for k, _ in items):
            return {k: encode_value(x, store, depth + 1, budget) for k, x in items}
        return {"__dict__": [[encode_value(k, store, depth + 1, budget),
                              encode_value(x, store, depth + 1, budget)] for k, x in items]}
    out: dict[str, Any] = {"__object__": type(v).__name__}
    try:
        out["repr"] = _s(repr(v))
    except Exception as exc:  # noqa: BLE001 - student __repr__
        out["repr"] = f"<repr() failed: {type(exc).__name__}>"
    attrs = public_attrs(v)
    if attrs:
        out["attrs"] = {k: encode_value(x, store, depth + 1, budget) for k, x in attrs.items()}
    return out


def public_attrs(obj: Any, limit: int = 50) -> dict[str, Any]:
    """Public, non-callable instance attributes of an object (``__dict__`` or slots)."""
    names: list[str] = []
    d = getattr(obj, "__dict__", None)
    getter = getattr(type(obj), "get_fields_and_field_types", None)
    if getter is not None:  # a ROS message: its fields, not its slots
        try:
            names = [str(k) for k in getter()]
        except Exception:  # noqa: BLE001
            names = []
    elif isinstance(d, dict):
        names = [k for k in d if isinstance(k, str)]
    else:
        for cls in type(obj).__mro__:
            slots = cls.__dict__.get("__slots__", ())
            names += [slots] if isinstance(slots, str) else list(slots)
    out = {}
    for k in names:
        if k.startswith("_") or len(out) >= limit:
            continue
        try:
            val = getattr(obj, k)
        except Exception:  # noqa: BLE001 - student properties
            continue
        if not callable(val):
            out[k] = val
    return out


def config_json(obj: Any) -> dict[str, Any]:
    """A config object's public attributes as JSON: numbers, strings, bools, lists."""
    out: dict[str, Any] = {}
    for k, v in public_attrs(obj, 200).items():
        j = _jsonable(v, 0)
        if j is not _SKIP:
            out[k] = j
    return out


_SKIP = object()


def _jsonable(v: Any, depth: int) -> Any:
    if depth > 4:
        return _SKIP
    if v is None or isinstance(v, (bool, str)):
        return _s(v) if isinstance(v, str) else v
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.ndarray) and v.size <= 1000 and v.dtype.kind in "biuf":
        return v.tolist()
    if isinstance(v, (list, tuple)) and len(v) <= 1000:
        items = [_jsonable(x, depth + 1) for x in v]
        return _SKIP if any(x is _SKIP for x in items) else items
    if isinstance(v, dict) and len(v) <= 200:
        d = {str(k): _jsonable(x, depth + 1) for k, x in v.items()}
        return {k: x for k, x in d.items() if x is not _SKIP}
    return _SKIP


def _header(msg: Any) -> tuple[str, int | None]:
    h = getattr(msg, "header", None)
    frame_id = _s(getattr(h, "frame_id", ""), 256) if h is not None else ""
    stamp = None
    st = getattr(h, "stamp", None) if h is not None else None
    if st is not None:
        try:
            stamp = int(st.sec) * 1_000_000_000 + int(st.nanosec)
        except Exception:  # noqa: BLE001
            stamp = None
    return frame_id, stamp


def _as_bytes(data: Any) -> tuple[np.ndarray | None, str | None]:
    if isinstance(data, np.ndarray):
        if data.dtype == np.uint8 or data.dtype.kind in "biuf":
            try:
                arr = np.ascontiguousarray(data).reshape(-1)
                return (arr if arr.dtype == np.uint8 else arr.view(np.uint8)), None
            except Exception as exc:  # noqa: BLE001
                return None, f"data array not usable: {exc}"
        return None, f"data is an array of dtype {data.dtype}"
    try:
        mv = memoryview(data)
        if mv.nbytes > MAX_CLOUD_BYTES:
            return None, f"data of {mv.nbytes} bytes exceeds the cap"
        return np.frombuffer(mv.cast("B") if mv.format != "B" else mv, dtype=np.uint8), None
    except TypeError:
        pass
    if isinstance(data, (list, tuple)):
        if len(data) > MAX_CLOUD_BYTES:
            return None, f"data of {len(data)} items exceeds the cap"
        try:
            arr = np.asarray(data)
        except Exception as exc:  # noqa: BLE001
            return None, f"data list not numeric: {exc}"
        if arr.ndim != 1 or arr.dtype.kind not in "iu" or (arr.size and (arr.min() < 0 or arr.max() > 255)):
            return None, "data list is not a list of bytes"
        return arr.astype(np.uint8), None
    return None, f"data of type {type(data).__name__}"


def encode_cloud_msg(topic: str, msg: Any, store: ArrayStore) -> dict[str, Any]:
    """A published PointCloud2: header fields as sent, data as a .npy reference."""
    frame_id, stamp = _header(msg)
    out: dict[str, Any] = {"topic": topic, "frame_id": frame_id, "stamp_ns": stamp}
    for k in ("height", "width", "point_step", "row_step"):
        try:
            out[k] = int(getattr(msg, k))
        except Exception:  # noqa: BLE001
            out[k] = None
    for k in ("is_bigendian", "is_dense"):
        out[k] = bool(getattr(msg, k, False))
    fields = []
    try:
        for f in list(getattr(msg, "fields", []))[:64]:
            fields.append({"name": _s(getattr(f, "name", ""), 64),
                           "offset": int(getattr(f, "offset", -1)),
                           "datatype": int(getattr(f, "datatype", 0)),
                           "count": int(getattr(f, "count", 1))})
    except Exception as exc:  # noqa: BLE001
        out["problem"] = f"fields not readable: {exc}"
    out["fields"] = fields
    arr, why = _as_bytes(getattr(msg, "data", b""))
    if arr is None:
        out["data_len"] = None
        out["problem"] = why
        return out
    out["data_len"] = int(arr.size)
    name, why = store.save(arr, MAX_CLOUD_BYTES)
    if name is None:
        out["problem"] = why
    else:
        out["data"] = name
    return out


def _vec(obj: Any, names: str) -> list[float | None]:
    return [_num(getattr(obj, n, None)) for n in names]


def encode_marker(topic: str, m: Any) -> dict[str, Any]:
    """One Marker as a plain dict of numbers and strings."""
    frame_id, _ = _header(m)
    pose = getattr(m, "pose", None)
    return {
        "topic": topic,
        "ns": _s(getattr(m, "ns", ""), 256),
        "id": _num(getattr(m, "id", 0)),
        "type": _num(getattr(m, "type", 0)),
        "action": _num(getattr(m, "action", 0)),
        "frame_id": frame_id,
        "position": _vec(getattr(pose, "position", None), "xyz"),
        "orientation": _vec(getattr(pose, "orientation", None), "xyzw"),
        "scale": _vec(getattr(m, "scale", None), "xyz"),
        "color": _vec(getattr(m, "color", None), "rgba"),
        "text": _s(getattr(m, "text", ""), MAX_STR),
    }


def encode_published(topic: str, type_name: str, msg: Any, store: ArrayStore,
                     frame: dict[str, Any]) -> None:
    """Add one published message to a frame event's ``clouds``/``markers``/``publishes``."""
    short = type_name.rsplit("/", 1)[-1]
    if short == "PointCloud2":
        frame["clouds"].append(encode_cloud_msg(topic, msg, store))
    elif short == "MarkerArray":
        markers = list(getattr(msg, "markers", []) or [])
        room = MAX_MARKERS_PER_FRAME - len(frame["markers"])
        for m in markers[: max(room, 0)]:
            frame["markers"].append(encode_marker(topic, m))
        frame["publishes"].append({"topic": topic, "type": type_name,
                                   "summary": {"markers": len(markers)}})
    elif short == "Marker":
        if len(frame["markers"]) < MAX_MARKERS_PER_FRAME:
            frame["markers"].append(encode_marker(topic, msg))
        frame["publishes"].append({"topic": topic, "type": type_name, "summary": {"markers": 1}})
    else:
        summary: dict[str, Any] = {}
        for k, v in list(public_attrs(msg, 20).items()):
            j = _jsonable(v, 2)
            if j is not _SKIP and len(str(j)) < 500:
                summary[k] = j
        frame["publishes"].append({"topic": topic, "type": type_name, "summary": summary})


def finite_or_none(x: float | None) -> float | None:
    """``x`` if it is a finite float, else None."""
    return x if x is not None and math.isfinite(x) else None
