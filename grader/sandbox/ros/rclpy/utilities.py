"""rclpy.utilities."""

from __future__ import annotations

from typing import Any

from rclpy.context import Context, get_default_context


def ok(*, context: Context | None = None) -> bool:
    return (context or get_default_context()).ok()


def shutdown(*, context: Context | None = None) -> None:
    (context or get_default_context()).shutdown()


def try_shutdown(*, context: Context | None = None) -> None:
    (context or get_default_context()).try_shutdown()


def get_rmw_implementation_identifier() -> str:
    return "rmw_grader_standin"


def get_available_rmw_implementations() -> set[str]:
    return {"rmw_grader_standin"}


def remove_ros_args(args: Any = None) -> list[str]:
    """Drop ``--ros-args ... [--]`` from ``args`` (default ``sys.argv``)."""
    import sys

    args = list(sys.argv if args is None else args)
    out, inside = [], False
    for a in args:
        if a == "--ros-args":
            inside = True
        elif inside and a == "--":
            inside = False
        elif not inside:
            out.append(a)
    return out


def timeout_sec_to_nsec(timeout_sec: float | None) -> int:
    return -1 if timeout_sec is None or timeout_sec < 0 else int(float(timeout_sec) * 1e9)
