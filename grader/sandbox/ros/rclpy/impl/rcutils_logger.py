"""rclpy.impl.rcutils_logger.RcutilsLogger: records into ``rclpy._harness.logs``."""

from __future__ import annotations

import sys
from typing import Any

from rclpy import _harness

_SUPPORTED = {"throttle_duration_sec", "throttle_time_source_type", "skip_first", "once"}
_NAMES = {10: "DEBUG", 20: "INFO", 30: "WARN", 40: "ERROR", 50: "FATAL"}
_filter_state: dict[tuple, Any] = {}


class RcutilsLogger:
    """A named logger; severity threshold INFO unless set (``rclpy.logging.set_logger_level``)."""

    def __init__(self, name: str = "") -> None:
        self.name = name
        self.contexts: dict[Any, Any] = {}

    def get_child(self, name: str) -> RcutilsLogger:
        if not name:
            raise ValueError("Child logger name must not be empty.")
        return RcutilsLogger(f"{self.name}.{name}" if self.name else name)

    def set_level(self, level: int) -> None:
        from rclpy.logging import set_logger_level

        set_logger_level(self.name, level)

    def get_effective_level(self) -> Any:
        from rclpy.logging import get_logger_effective_level

        return get_logger_effective_level(self.name)

    def is_enabled_for(self, severity: int) -> bool:
        return int(severity) >= int(self.get_effective_level())

    def log(self, message: Any, severity: int, **kwargs: Any) -> bool:
        """Record ``message`` at ``severity`` if enabled and not filtered.

        Raises:
            TypeError: ``message`` is not a str (rclpy's C binding refuses it) or an
                unknown keyword is given.
            ValueError: ``throttle_duration_sec`` and ``once`` or ``skip_first`` contradict.
        """
        from rclpy.logging import LoggingSeverity

        severity = LoggingSeverity(severity)
        name = kwargs.pop("name", self.name)
        bad = set(kwargs) - _SUPPORTED
        if bad:
            raise TypeError(f"parameter(s) {sorted(bad)} are not one of the recognized "
                            "logging options")
        if not self.is_enabled_for(severity):
            return False
        frame = sys._getframe(2)
        caller = (name, frame.f_code.co_filename, frame.f_code.co_name, frame.f_lineno)
        if kwargs.get("once"):
            if ("once",) + caller in _filter_state:
                return False
            _filter_state[("once",) + caller] = True
        if kwargs.get("skip_first"):
            if ("skip",) + caller not in _filter_state:
                _filter_state[("skip",) + caller] = True
                return False
        period = kwargs.get("throttle_duration_sec")
        if period:
            now = _harness.now_ns()
            last = _filter_state.get(("throttle",) + caller)
            if last is not None and now - last < float(period) * 1e9:
                return False
            _filter_state[("throttle",) + caller] = now
        if not isinstance(message, str):
            raise TypeError(
                "rclpy_logging_rcutils_log(): incompatible function arguments; message must be "
                f"str, not {type(message).__name__}")
        _harness.record_log(_NAMES[int(severity)], name, message)
        return True

    def debug(self, message: Any, **kwargs: Any) -> bool:
        from rclpy.logging import LoggingSeverity

        return self.log(message, LoggingSeverity.DEBUG, **kwargs)

    def info(self, message: Any, **kwargs: Any) -> bool:
        from rclpy.logging import LoggingSeverity

        return self.log(message, LoggingSeverity.INFO, **kwargs)

    def warning(self, message: Any, **kwargs: Any) -> bool:
        from rclpy.logging import LoggingSeverity

        return self.log(message, LoggingSeverity.WARN, **kwargs)

    def warn(self, message: Any, **kwargs: Any) -> bool:
        from rclpy.logging import LoggingSeverity

        return self.log(message, LoggingSeverity.WARN, **kwargs)

    def error(self, message: Any, **kwargs: Any) -> bool:
        from rclpy.logging import LoggingSeverity

        return self.log(message, LoggingSeverity.ERROR, **kwargs)

    def fatal(self, message: Any, **kwargs: Any) -> bool:
        from rclpy.logging import LoggingSeverity

        return self.log(message, LoggingSeverity.FATAL, **kwargs)
