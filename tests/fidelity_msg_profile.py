"""Print, as JSON, how the message classes students use behave on whichever ROS is importable.

Run as ``python tests/fidelity_msg_profile.py`` with either the stand-in first on ``sys.path``
or real rclpy installed; ``tests/test_engine_fidelity_msgs.py`` runs it on both and compares.
"""

from __future__ import annotations

import array
import importlib
import json
import sys
from typing import Any

import numpy as np

CLASSES = [
    ("sensor_msgs.msg", "PointCloud2"), ("sensor_msgs.msg", "PointField"),
    ("visualization_msgs.msg", "Marker"), ("visualization_msgs.msg", "MarkerArray"),
    ("std_msgs.msg", "Header"), ("std_msgs.msg", "ColorRGBA"),
    ("geometry_msgs.msg", "Point"), ("geometry_msgs.msg", "Pose"),
    ("geometry_msgs.msg", "Quaternion"), ("geometry_msgs.msg", "Vector3"),
    ("builtin_interfaces.msg", "Duration"), ("builtin_interfaces.msg", "Time"),
]


def _values() -> list[tuple[str, Any]]:
    from geometry_msgs.msg import Point
    from std_msgs.msg import Header

    return [
        ("int0", 0), ("int1", 1), ("int-1", -1), ("int300", 300), ("int2**40", 2 ** 40),
        ("float", 1.5), ("nan", float("nan")), ("bool", True), ("str", "x"), ("none", None),
        ("list-empty", []), ("list-int", [1, 2]), ("list-float", [1.5, 2.5]),
        ("tuple-float", (1.0,)), ("np.float64", np.float64(1.5)), ("np.float32", np.float32(1.5)),
        ("np.int64", np.int64(3)), ("np.uint8-array", np.array([1, 2], dtype=np.uint8)),
        ("array-B", array.array("B", [1, 2])), ("array-d", array.array("d", [1.0])),
        ("bytes", bytes([1, 2])), ("Header", Header()), ("Point", Point()),
        ("list-Point", [Point()]),
    ]


def _err(exc: BaseException) -> list[str]:
    return [type(exc).__name__, str(exc)[:300]]


def _show(v: Any) -> list[str]:
    if isinstance(v, array.array):
        return ["array", v.typecode, repr(v.tolist()[:4])]
    if isinstance(v, np.ndarray):
        return ["ndarray", str(v.dtype), repr(v.tolist()[:4])]
    return [type(v).__name__, repr(v)[:200]]


def profile_class(mod_name: str, cls_name: str) -> dict[str, Any]:
    """One class's constructor, defaults, setters, equality, repr and field types."""
    cls = getattr(importlib.import_module(mod_name), cls_name)
    fields = cls.get_fields_and_field_types()
    out: dict[str, Any] = {"fields": fields, "repr": repr(cls())[:2000],
                           "constants": {k: v for k, v in sorted(vars(cls).items())
                                         if k.isupper() and isinstance(v, (int, float, str))}}
    try:
        cls(no_such_field=1)
        out["bad_kwarg"] = None
    except BaseException as exc:  # noqa: BLE001 - the error is what is compared
        out["bad_kwarg"] = _err(exc)
    a, b = cls(), cls()
    out["eq"] = {"same": a == b, "int": a == 1, "other": a == _other(cls)()}
    setters: dict[str, Any] = {}
    for name in fields:
        row = {"default": _show(getattr(cls(), name))}
        for label, value in _values():
            m = cls()
            try:
                setattr(m, name, value)
                # Equality after the change: does __eq__ see this field?
                row[label] = ["ok", *_show(getattr(m, name)), f"eq={_safe_eq(m, cls())}"]
            except BaseException as exc:  # noqa: BLE001
                row[label] = _err(exc)
        setters[name] = row
    out["setters"] = setters
    return out


def _safe_eq(a: Any, b: Any) -> str:
    try:
        return str(bool(a == b))
    except BaseException as exc:  # noqa: BLE001
        return type(exc).__name__


def _other(cls: type) -> type:
    from std_msgs.msg import ColorRGBA, Header

    return Header if cls is not Header else ColorRGBA


def main() -> None:
    """Print the profile of every class in ``CLASSES``."""
    doc = {f"{m}/{c}": profile_class(m, c) for m, c in CLASSES}
    json.dump(doc, sys.stdout, indent=1, sort_keys=True, default=repr)


if __name__ == "__main__":
    main()
