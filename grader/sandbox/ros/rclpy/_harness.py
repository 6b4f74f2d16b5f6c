"""The driver's side of the rclpy stand-in: what nodes created and published, and the clock.

Module attributes (the driver reads and sets them):

- ``nodes``: every ``Node`` constructed, in construction order (destroyed ones stay).
- ``published``: ``(topic, type_name, msg)`` appended by every ``Publisher.publish``; ``msg``
  is a snapshot taken at publish time (``copy_on_publish``), so later mutation by the
  student does not change it.
- ``logs``: ``(level, logger_name, text)`` from loggers, level one of DEBUG INFO WARN ERROR
  FATAL; at most ``LOG_CAP`` entries (``logs_dropped`` counts the rest), texts cut to
  ``LOG_TEXT_CAP`` characters.
- ``on_spin``: ``None`` or ``callable(once: bool)``, called by ``rclpy.spin`` (once=False) and
  ``spin_once`` (once=True) and the executors' equivalents, so a driver can run the feed
  loop inside a student's ``main()``. Without it spinning returns at once.
- ``external_subscribers`` (default 1: RViz is listening) is added to
  ``get_subscription_count``/``count_subscribers``; ``external_publishers`` maps a resolved
  topic to a count added to ``count_publishers`` (e.g. ``{"/oakd/points": 1}``).
- ``parameter_overrides``: ``{name: value}`` applied to every node, like ``--ros-args -p``.
- ``echo_logs``: also print log lines to stderr in rclpy's format.
"""

from __future__ import annotations

import array
import sys
from collections.abc import Callable
from typing import Any

LOG_CAP = 10_000
LOG_TEXT_CAP = 10_000

nodes: list[Any] = []
published: list[tuple[str, str, Any]] = []
logs: list[tuple[str, str, str]] = []
logs_dropped = 0
on_spin: Callable[[bool], None] | None = None
external_subscribers = 1
external_publishers: dict[str, int] = {}
parameter_overrides: dict[str, Any] = {}
echo_logs = False
copy_on_publish = True

_time_ns = 0
_state = {"init": False, "shutdown": False, "stopped": False, "by_harness": False}


def drain() -> list[tuple[str, str, Any]]:
    """Return everything published since the last drain and clear ``published``."""
    out = list(published)
    published.clear()
    return out


def set_time_ns(ns: int) -> None:
    """Set the simulated time every clock's ``now()`` reads.

    Raises:
        ValueError: ``ns`` is negative.
    """
    global _time_ns
    if int(ns) < 0:
        raise ValueError("time must be non-negative")
    _time_ns = int(ns)


def now_ns() -> int:
    """Return the simulated time in nanoseconds."""
    return _time_ns


def subscriptions(node: Any) -> list[Any]:
    """Return the node's live subscriptions (``Subscription`` objects) in creation order.

    Each has ``.topic`` (resolved), ``.topic_given``, ``.msg_type``, ``.type_name``,
    ``.callback``, ``.depth``, ``.qos_profile``, ``.raw``.
    """
    return [s for s in node._Node__subscriptions if not s.destroyed]


def publishers(node: Any) -> list[Any]:
    """Return the node's live publishers (``.topic``, ``.topic_given``, ``.type_name``, ``.depth``)."""
    return [p for p in node._Node__publishers if not p.destroyed]


def timers(node: Any) -> list[Any]:
    """Return the node's live timers (``.period_ns``, ``.callback``, ``.last_fired_ns``, ``.canceled``)."""
    return [t for t in node._Node__timers if not t.destroyed]


def fire_due_timers() -> int:
    """Call every live, uncanceled timer whose period has elapsed at ``now_ns()``, once each.

    A timer that is several periods late fires once and is rescheduled on its period grid,
    as rcl does. Exceptions from callbacks propagate.

    Returns:
        How many callbacks ran.
    """
    n = 0
    for node in list(nodes):
        for t in timers(node):
            if not t.canceled and t.period_ns > 0 and _time_ns - t.last_fired_ns >= t.period_ns:
                late = (_time_ns - t.last_fired_ns) % t.period_ns
                t.last_fired_ns = _time_ns - late
                n += 1
                t.callback()
    return n


def ensure_init() -> None:
    """Initialize rclpy for the driver; the student's own first ``rclpy.init()`` then passes.

    A second ``rclpy.init()`` by the student still raises RuntimeError, as in Humble.
    """
    if not _state["init"]:
        _state.update(init=True, shutdown=False, stopped=False, by_harness=True)


def stop() -> None:
    """Make ``rclpy.ok()`` False (ends ``while rclpy.ok()`` loops); ``shutdown()`` still works."""
    _state["stopped"] = True


def load_uint8(path: str) -> array.array:
    """Read a 1-D uint8 ``.npy`` file straight into an ``array.array('B')`` (one read, no copy).

    ``msg.data = load_uint8(p)`` then gives exactly rclpy's storage without copying.

    Raises:
        ValueError: The file is not a 1-D uint8 array in C order.
    """
    import numpy as np  # only the driver needs it; keeps `import rclpy` light

    with open(path, "rb") as f:
        version = np.lib.format.read_magic(f)
        read = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                else np.lib.format.read_array_header_2_0)
        shape, fortran, dtype = read(f)
        if dtype != np.uint8 or len(shape) != 1 or fortran:
            raise ValueError(f"{path}: expected a 1-D uint8 array, got {dtype} {shape}")
        buf = array.array("B", bytes(1)) * shape[0] if shape[0] else array.array("B")
        if shape[0] and f.readinto(buf) != shape[0]:
            raise ValueError(f"{path}: truncated")
    return buf


def record_log(level: str, name: str, text: str) -> None:
    """Append one log line (the stand-in's loggers call this)."""
    global logs_dropped
    if echo_logs:
        print(f"[{level}] [{_time_ns / 1e9:.9f}] [{name}]: {text}", file=sys.stderr)
    if len(logs) >= LOG_CAP:
        logs_dropped += 1
        return
    logs.append((level, name, text[:LOG_TEXT_CAP]))


def reset() -> None:
    """Forget every node, publication, log and override; un-init rclpy; time back to 0."""
    global _time_ns, logs_dropped, on_spin, external_subscribers, echo_logs, copy_on_publish
    nodes.clear()
    published.clear()
    logs.clear()
    logs_dropped = 0
    on_spin = None
    external_subscribers = 1
    external_publishers.clear()
    parameter_overrides.clear()
    echo_logs = False
    copy_on_publish = True
    _time_ns = 0
    _state.update(init=False, shutdown=False, stopped=False, by_harness=False)
    from rclpy import logging as _logging

    _logging._levels.clear()


def _spin(once: bool) -> None:
    if on_spin is not None:
        on_spin(once)
