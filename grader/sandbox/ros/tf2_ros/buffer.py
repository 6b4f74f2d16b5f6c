"""tf2_ros.buffer.Buffer: direct lookups of transforms set on it (no chaining), identity."""

from __future__ import annotations

from typing import Any

from tf2_ros.errors import LookupException


class Buffer:
    """Stores the latest transform per (parent, child) pair it was given."""

    def __init__(self, cache_time: Any = None, node: Any = None) -> None:
        self._tf: dict[tuple[str, str], Any] = {}

    def set_transform(self, transform: Any, authority: str) -> bool:
        self._tf[(transform.header.frame_id, transform.child_frame_id)] = transform
        return True

    def set_transform_static(self, transform: Any, authority: str) -> bool:
        return self.set_transform(transform, authority)

    def lookup_transform(self, target_frame: str, source_frame: str, time: Any,
                         timeout: Any = None) -> Any:
        """Return the transform from ``source_frame`` to ``target_frame``.

        Raises:
            LookupException: Neither the identity nor a transform set on this buffer.
        """
        from geometry_msgs.msg import TransformStamped

        if target_frame == source_frame:
            t = TransformStamped()
            t.header.frame_id = target_frame
            t.child_frame_id = source_frame
            return t
        t = self._tf.get((target_frame, source_frame))
        if t is None:
            raise LookupException(
                f'"{target_frame}" passed to lookupTransform argument target_frame does not '
                "exist. ")
        return t

    def lookup_transform_full(self, target_frame: str, target_time: Any, source_frame: str,
                              source_time: Any, fixed_frame: str, timeout: Any = None) -> Any:
        return self.lookup_transform(target_frame, source_frame, target_time)

    def can_transform(self, target_frame: str, source_frame: str, time: Any,
                      timeout: Any = None, return_debug_tuple: bool = False) -> Any:
        ok = target_frame == source_frame or (target_frame, source_frame) in self._tf
        return (ok, "" if ok else "no transform") if return_debug_tuple else ok

    def lookup_transform_async(self, target_frame: str, source_frame: str, time: Any) -> Any:
        from rclpy.task import Future

        f = Future()
        try:
            f.set_result(self.lookup_transform(target_frame, source_frame, time))
        except LookupException as e:
            f.set_exception(e)
        return f

    def all_frames_as_string(self) -> str:
        return "".join(f"Frame {c} exists with parent {p}.\n" for p, c in self._tf)

    def clear(self) -> None:
        self._tf.clear()
