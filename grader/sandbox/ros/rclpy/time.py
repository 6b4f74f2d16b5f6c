"""rclpy.time.Time (ROS 2 Humble's API)."""

from __future__ import annotations

from typing import Any

from rclpy.clock import ClockType
from rclpy.constants import S_TO_NS
from rclpy.duration import Duration


class Time:
    """A point in time of one clock type, in integer nanoseconds."""

    def __init__(self, *, seconds: float = 0, nanoseconds: int = 0,
                 clock_type: ClockType = ClockType.SYSTEM_TIME) -> None:
        if not isinstance(clock_type, ClockType):
            raise TypeError("Clock type must be a ClockType enum")
        if seconds < 0:
            raise ValueError("Seconds value must not be negative")
        if nanoseconds < 0:
            raise ValueError("Nanoseconds value must not be negative")
        total = int(seconds * S_TO_NS) + int(nanoseconds)
        if total >= 2**63:
            raise OverflowError("Total nanoseconds value is too large to store in C time point.")
        self._nanoseconds = total
        self._clock_type = clock_type

    @property
    def nanoseconds(self) -> int:
        return self._nanoseconds

    @property
    def clock_type(self) -> ClockType:
        return self._clock_type

    def seconds_nanoseconds(self) -> tuple[int, int]:
        """Return ``(seconds, nanoseconds)`` with 0 <= nanoseconds < 1e9."""
        return divmod(self._nanoseconds, S_TO_NS)

    def __repr__(self) -> str:
        return f"<Time(nanoseconds={self._nanoseconds}, clock_type={self._clock_type.name})>"

    def __str__(self) -> str:
        return self.__repr__()

    def __add__(self, other: Any) -> Time:
        if isinstance(other, Duration):
            return Time(nanoseconds=self._nanoseconds + other.nanoseconds,
                        clock_type=self._clock_type)
        return NotImplemented

    def __radd__(self, other: Any) -> Time:
        return self.__add__(other)

    def __sub__(self, other: Any) -> Any:
        if isinstance(other, Time):
            if other._clock_type != self._clock_type:
                raise TypeError("Can't subtract times with different clock types")
            return Duration(nanoseconds=self._nanoseconds - other._nanoseconds)
        if isinstance(other, Duration):
            ns = self._nanoseconds - other.nanoseconds
            if ns < 0:
                raise ValueError("Time cannot be negative")
            return Time(nanoseconds=ns, clock_type=self._clock_type)
        return NotImplemented

    def _cmp(self, other: Any) -> int:
        if not isinstance(other, Time):
            raise TypeError("Can't compare time with object of type: ", type(other))
        if other._clock_type != self._clock_type:
            raise TypeError("Can't compare times with different clock types")
        return other._nanoseconds

    def __eq__(self, other: object) -> bool:
        return self._nanoseconds == self._cmp(other)

    def __ne__(self, other: object) -> bool:
        return not self.__eq__(other)

    def __lt__(self, other: Any) -> bool:
        return self._nanoseconds < self._cmp(other)

    def __le__(self, other: Any) -> bool:
        return self._nanoseconds <= self._cmp(other)

    def __gt__(self, other: Any) -> bool:
        return self._nanoseconds > self._cmp(other)

    def __ge__(self, other: Any) -> bool:
        return self._nanoseconds >= self._cmp(other)

    def __hash__(self) -> int:
        return hash((self._nanoseconds, self._clock_type))

    def to_msg(self) -> Any:
        """Return a ``builtin_interfaces.msg.Time``."""
        from builtin_interfaces.msg import Time as TimeMsg

        sec, nsec = self.seconds_nanoseconds()
        return TimeMsg(sec=sec, nanosec=nsec)

    @classmethod
    def from_msg(cls, msg: Any, clock_type: ClockType = ClockType.ROS_TIME) -> Time:
        """Build from a ``builtin_interfaces.msg.Time``.

        Raises:
            TypeError: ``msg`` is not a Time message.
        """
        from builtin_interfaces.msg import Time as TimeMsg

        if not isinstance(msg, TimeMsg):
            raise TypeError("Must pass a builtin_interfaces.msg.Time object")
        return cls(seconds=msg.sec, nanoseconds=msg.nanosec, clock_type=clock_type)
