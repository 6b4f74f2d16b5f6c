"""rclpy.clock: every clock reads the harness's simulated time (``_harness.set_time_ns``)."""

from __future__ import annotations

from enum import IntEnum
from typing import Any

from rclpy import _harness


class ClockType(IntEnum):
    UNINITIALIZED = 0
    ROS_TIME = 1
    SYSTEM_TIME = 2
    STEADY_TIME = 3


class ClockChange(IntEnum):
    ROS_TIME_NO_CHANGE = 1
    ROS_TIME_ACTIVATED = 2
    ROS_TIME_DEACTIVATED = 3
    SYSTEM_TIME_NO_CHANGE = 4


class JumpThreshold:
    def __init__(self, *, min_forward: Any, min_backward: Any, on_clock_change: bool = True) -> None:
        self.min_forward, self.min_backward = min_forward, min_backward
        self.on_clock_change = on_clock_change


class JumpHandle:
    def unregister(self) -> None:
        """Nothing to undo: the stand-in's time never jumps on its own."""


class Clock:
    """A clock of any type; ``now()`` is the harness's simulated time."""

    def __init__(self, *, clock_type: ClockType = ClockType.SYSTEM_TIME) -> None:
        if not isinstance(clock_type, ClockType):
            raise TypeError("Clock type must be a ClockType enum")
        self._clock_type = clock_type

    @property
    def clock_type(self) -> ClockType:
        return self._clock_type

    def __repr__(self) -> str:
        return f"Clock(clock_type={self._clock_type.name})"

    def now(self) -> Any:
        """Return the simulated time as an ``rclpy.time.Time`` of this clock's type."""
        from rclpy.time import Time

        return Time(nanoseconds=_harness.now_ns(), clock_type=self._clock_type)

    def create_jump_callback(self, threshold: Any, *, pre_callback: Any = None,
                             post_callback: Any = None) -> JumpHandle:
        return JumpHandle()

    def sleep_until(self, until: Any, context: Any = None) -> bool:
        """Return at once (never blocks in the sandbox)."""
        return True

    def sleep_for(self, rel_time: Any, context: Any = None) -> bool:
        """Return at once (never blocks in the sandbox)."""
        return True


class ROSClock(Clock):
    """The node clock (ROS_TIME)."""

    def __init__(self) -> None:
        super().__init__(clock_type=ClockType.ROS_TIME)
        self._active = False

    @property
    def ros_time_is_active(self) -> bool:
        return self._active

    def _set_ros_time_is_active(self, enabled: bool) -> None:
        self._active = bool(enabled)
