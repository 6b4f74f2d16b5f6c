"""rclpy.logging: named loggers and severities."""

from __future__ import annotations

from enum import IntEnum
from typing import Any

from rclpy.impl.rcutils_logger import RcutilsLogger


class LoggingSeverity(IntEnum):
    UNSET = 0
    DEBUG = 10
    INFO = 20
    WARN = 30
    ERROR = 40
    FATAL = 50


_levels: dict[str, int] = {}


def get_logger(name: str) -> RcutilsLogger:
    """Return the logger called ``name``."""
    if not name:
        raise ValueError("Logger name must not be empty.")
    return RcutilsLogger(name)


def set_logger_level(name: str, level: Any, detailed_error: bool = False) -> None:
    _levels[name] = int(LoggingSeverity(level))


def get_logger_effective_level(name: str) -> LoggingSeverity:
    """Return the nearest set level of ``name`` or its dotted ancestors, else INFO."""
    parts = name.split(".")
    while parts:
        lvl = _levels.get(".".join(parts))
        if lvl:
            return LoggingSeverity(lvl)
        parts.pop()
    return LoggingSeverity(_levels.get("", LoggingSeverity.INFO) or LoggingSeverity.INFO)


def get_logger_level(name: str) -> LoggingSeverity:
    return LoggingSeverity(_levels.get(name, 0))


def initialize() -> None:
    """Nothing to set up."""


def clear_config() -> None:
    _levels.clear()


def get_logging_directory() -> str:
    return "."


def get_logging_severity_from_string(log_severity: str) -> LoggingSeverity:
    return LoggingSeverity[log_severity.upper()]
