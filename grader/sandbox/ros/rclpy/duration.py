"""rclpy.duration.Duration (ROS 2 Humble's API)."""

from __future__ import annotations

from typing import Any

from rclpy.constants import S_TO_NS


class Duration:
    """A span of time in integer nanoseconds."""

    def __init__(self, *, seconds: float = 0, nanoseconds: int = 0) -> None:
        total = int(seconds * S_TO_NS) + int(nanoseconds)
        if not (-(2**63) <= total < 2**63):
            raise OverflowError("Total nanoseconds value is too large to store in C duration.")
        self._nanoseconds = total

    @property
    def nanoseconds(self) -> int:
        return self._nanoseconds

    def __repr__(self) -> str:
        return f"Duration(nanoseconds={self._nanoseconds})"

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Duration):
            return self._nanoseconds == other._nanoseconds
        raise TypeError(f"Can't compare duration with object of type: {type(other)}")

    def __ne__(self, other: object) -> bool:
        return not self.__eq__(other)

    def _cmp(self, other: Any) -> int:
        if not isinstance(other, Duration):
            raise TypeError("Can't compare duration with object of type: ", type(other))
        return other._nanoseconds

    def __lt__(self, other: Any) -> bool:
        return self._nanoseconds < self._cmp(other)

    def __le__(self, other: Any) -> bool:
        return self._nanoseconds <= self._cmp(other)

    def __gt__(self, other: Any) -> bool:
        return self._nanoseconds > self._cmp(other)

    def __ge__(self, other: Any) -> bool:
        return self._nanoseconds >= self._cmp(other)

    def __hash__(self) -> int:
        return hash(self._nanoseconds)

    def to_msg(self) -> Any:
        """Return a ``builtin_interfaces.msg.Duration``."""
        from builtin_interfaces.msg import Duration as DurationMsg

        sec, nsec = divmod(self._nanoseconds, S_TO_NS)
        return DurationMsg(sec=sec, nanosec=nsec)

    @classmethod
    def from_msg(cls, msg: Any) -> Duration:
        """Build from a ``builtin_interfaces.msg.Duration``."""
        return cls(seconds=msg.sec, nanoseconds=msg.nanosec)
