"""rclpy.timer: Timer (fired by the driver, e.g. ``_harness.fire_due_timers``) and Rate."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy import _harness


class Timer:
    """A periodic timer; ``last_fired_ns`` starts at the creation time."""

    def __init__(self, callback: Callable, period_ns: int, clock: Any = None) -> None:
        self.callback = callback
        self.period_ns = int(period_ns)
        self.last_fired_ns = _harness.now_ns()
        self.canceled = False
        self.destroyed = False
        self.clock = clock

    @property
    def timer_period_ns(self) -> int:
        return self.period_ns

    @timer_period_ns.setter
    def timer_period_ns(self, value: int) -> None:
        self.period_ns = int(value)
        self.reset()

    @property
    def handle(self) -> Any:
        return self

    def is_ready(self) -> bool:
        return not self.canceled and _harness.now_ns() - self.last_fired_ns >= self.period_ns

    def is_canceled(self) -> bool:
        return self.canceled

    def cancel(self) -> None:
        self.canceled = True

    def reset(self) -> None:
        self.canceled = False
        self.last_fired_ns = _harness.now_ns()

    def time_since_last_call(self) -> int:
        return _harness.now_ns() - self.last_fired_ns

    def time_until_next_call(self) -> int | None:
        if self.canceled:
            return None
        return self.last_fired_ns + self.period_ns - _harness.now_ns()

    def destroy(self) -> None:
        self.destroyed = True


class Rate:
    """``sleep()`` returns at once: nothing blocks in the sandbox."""

    def __init__(self, timer: Timer, *, context: Any = None) -> None:
        self._timer = timer

    def sleep(self) -> None:
        """Return at once."""

    def destroy(self) -> None:
        self._timer.destroy()
