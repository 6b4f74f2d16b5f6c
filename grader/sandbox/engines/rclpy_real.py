"""The driver's interface to real rclpy (ROS 2 Jazzy): the stand-in's ``rclpy._harness``, again.

Worker side only. ``preload`` imports real rclpy, the message packages and the stand-in's
``sensor_msgs_py`` (not packaged for pip) before the guards; ``start`` initialises the ROS
context inside the sandbox (after the namespaces and the privilege drop, before the guards) and
hooks the few places where the driver needs to see or steer the node:

- ``Node.__init__``: every node is recorded in ``nodes`` and its ROS clock reads the
  simulated time (``set_time_ns``) instead of the wall clock.
- ``Publisher.publish``: the message is serialized once, published as those bytes (so the
  real publisher and its type checks run), and deserialized into ``published``: the snapshot
  is exactly what a subscriber such as RViz receives.
- ``RcutilsLogger.log``: lines that rclpy logs are recorded in ``logs``.
- ``rclpy.spin``/``spin_once``/executors: call ``on_spin`` and return (the driver runs the
  loop), as in the stand-in; ``rclpy.ok()`` turns False after ``stop()``.
- ``get_subscription_count``/``count_subscribers`` add ``external_subscribers`` (RViz), so a
  node that publishes only when someone listens behaves as under ``ros2 bag play`` + RViz.

Everything else is real rclpy: message classes and their setters, QoS, topic-name
validation, parameters, timers' objects, exceptions.
"""

from __future__ import annotations

import array
import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

LOG_CAP = 10_000
LOG_TEXT_CAP = 10_000
MESSAGE_PACKAGES = ("builtin_interfaces.msg", "std_msgs.msg", "geometry_msgs.msg",
                    "sensor_msgs.msg", "visualization_msgs.msg")

nodes: list[Any] = []
published: list[tuple[str, str, Any]] = []
logs: list[tuple[str, str, str]] = []
logs_dropped = 0
on_spin: Callable[[bool], None] | None = None
external_subscribers = 1
_time_ns = 0
_state = {"stopped": False, "student_init": False}
_load_uint8: Callable[[str], array.array] | None = None
# Per node, the publishers rclpy itself made in Node.__init__ (/parameter_events): not the
# student's, and the stand-in has none.
_builtin_publishers: dict[int, set[int]] = {}


def preload(standin: Path) -> None:
    """Import real rclpy, the message packages and the stand-in's ``sensor_msgs_py``.

    Args:
        standin: The stand-in's folder (``grader/sandbox/ros``).

    Raises:
        ImportError: Real rclpy or a message package cannot be imported.
    """
    global _load_uint8
    import rclpy
    import rclpy.executors
    import rclpy.node
    import rclpy.qos
    import rclpy.serialization  # noqa: F401

    for name in MESSAGE_PACKAGES:
        mod = importlib.import_module(name)
        for cls in vars(mod).values():
            # Type support is a compiled module loaded on first use; load it now, not
            # under the guards in the middle of the student's first publish.
            if isinstance(cls, type) and hasattr(type(cls), "__import_type_support__"):
                type(cls).__import_type_support__()
    _load_standin("sensor_msgs_py", standin / "sensor_msgs_py" / "__init__.py")
    _load_standin("sensor_msgs_py.point_cloud2", standin / "sensor_msgs_py" / "point_cloud2.py")
    # The stand-in's frame loader has no rclpy in it; one copy serves both engines.
    harness = _load_standin("grader_standin_harness", standin / "rclpy" / "_harness.py")
    _load_uint8 = harness.load_uint8
    _ = rclpy  # imported for its side effect of loading the extension


def _load_standin(name: str, path: Path) -> Any:
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    if "." in name:
        parent, _, child = name.rpartition(".")
        setattr(sys.modules[parent], child, mod)
    return mod


def start() -> None:
    """Initialise rclpy's default context and install the hooks (before the guards)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    # The driver owns SIGALRM and the runner owns termination: rclpy installs no handlers.
    # Log lines go to `logs`, not to files under $HOME or to /rosout.
    rclpy.init(args=["--ros-args", "--disable-external-lib-logs", "--disable-rosout-logs"],
               signal_handler_options=SignalHandlerOptions.NO)
    _hook_init()
    _hook_node()
    _hook_publish()
    _hook_logging()
    _hook_spin()


def _hook_init() -> None:
    import rclpy

    real_init, real_ok = rclpy.init, rclpy.ok

    def init(*args: Any, **kwargs: Any) -> None:
        # The context was initialised by the grader: the student's first init() is the one
        # that would have succeeded; a second raises as in rclpy.
        if kwargs.get("context") is None and not _state["student_init"]:
            _state["student_init"] = True
            return
        real_init(*args, **kwargs)

    def ok(*args: Any, **kwargs: Any) -> bool:
        return not _state["stopped"] and real_ok(*args, **kwargs)

    rclpy.init, rclpy.ok = init, ok


def _hook_node() -> None:
    from rclpy.node import Node
    from rclpy.publisher import Publisher

    real_init = Node.__init__
    real_count_subs = Node.count_subscribers
    real_pub_count = Publisher.get_subscription_count

    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
        real_init(self, *args, **kwargs)
        _builtin_publishers[id(self)] = {id(p) for p in self.publishers}
        nodes.append(self)
        _override_clock(self)

    def count_subscribers(self: Any, topic_name: str) -> int:
        return real_count_subs(self, topic_name) + external_subscribers

    def get_subscription_count(self: Any) -> int:
        return real_pub_count(self) + external_subscribers

    Node.__init__ = __init__  # type: ignore[method-assign]
    Node.count_subscribers = count_subscribers  # type: ignore[method-assign]
    Publisher.get_subscription_count = get_subscription_count  # type: ignore[method-assign]


def _override_clock(node: Any) -> None:
    from rclpy.clock import ROSClock
    from rclpy.time import Time

    clock = node.get_clock()
    if isinstance(clock, ROSClock):
        clock._set_ros_time_is_active(True)
        clock.set_ros_time_override(Time(nanoseconds=_time_ns))


def _hook_publish() -> None:
    from rclpy.publisher import Publisher
    from rclpy.serialization import deserialize_message, serialize_message

    real_publish = Publisher.publish

    def publish(self: Any, msg: Any) -> None:
        if not isinstance(msg, self.msg_type):
            real_publish(self, msg)  # bytes, or the TypeError rclpy raises
            published.append((self.topic_name, type_name(self.msg_type), msg))
            return
        # serialize_message converts exactly as publish does (same errors); the bytes are
        # then published, so the conversion runs once.
        data = serialize_message(msg)
        real_publish(self, data)
        published.append((self.topic_name, type_name(self.msg_type),
                          deserialize_message(data, self.msg_type)))

    Publisher.publish = publish  # type: ignore[method-assign]


def _hook_logging() -> None:
    from rclpy.impl.rcutils_logger import RcutilsLogger
    from rclpy.logging import LoggingSeverity

    real_log = RcutilsLogger.log

    def log(self: Any, message: Any, severity: Any, **kwargs: Any) -> bool:
        name = kwargs.get("name", self.name)
        done = real_log(self, message, severity, **kwargs)
        if done:
            record_log(LoggingSeverity(severity).name.replace("WARNING", "WARN"), str(name),
                       str(message))
        return done

    RcutilsLogger.log = log  # type: ignore[method-assign]


def _hook_spin() -> None:
    import rclpy
    from rclpy.executors import Executor

    def spin(*args: Any, **kwargs: Any) -> None:
        _spin(False)

    def spin_once(*args: Any, **kwargs: Any) -> None:
        _spin(True)

    def spin_until_future_complete(*args: Any, **kwargs: Any) -> None:
        _spin(True)

    rclpy.spin, rclpy.spin_once = spin, spin_once
    rclpy.spin_until_future_complete = spin_until_future_complete
    Executor.spin = spin  # type: ignore[method-assign]
    Executor.spin_once = spin_once  # type: ignore[method-assign]
    Executor.spin_until_future_complete = spin_until_future_complete  # type: ignore
    Executor.spin_once_until_future_complete = spin_until_future_complete  # type: ignore


def _spin(once: bool) -> None:
    if on_spin is not None:
        on_spin(once)


def type_name(msg_type: type) -> str:
    """The ROS name of a message class, e.g. ``sensor_msgs/msg/PointCloud2``."""
    pkg = msg_type.__module__.split(".", 1)[0]
    return f"{pkg}/msg/{msg_type.__name__}"


# -- the stand-in harness's interface, as the driver uses it ---------------------------------
class _Entity:
    """A view of a real subscription, publisher or timer with the stand-in's attribute names."""

    def __init__(self, real: Any) -> None:
        self.real = real

    @property
    def topic(self) -> str:
        return str(self.real.topic_name)

    @property
    def type_name(self) -> str:
        return type_name(self.real.msg_type)

    @property
    def depth(self) -> int:
        return int(self.real.qos_profile.depth)

    @property
    def callback(self) -> Any:
        return self.real.callback

    @property
    def period_ns(self) -> int:
        return int(self.real.timer_period_ns)

    @property
    def canceled(self) -> bool:
        return bool(self.real.is_canceled())


def subscriptions(node: Any) -> list[Any]:
    """The node's live subscriptions (``.topic``, ``.type_name``, ``.depth``, ``.callback``)."""
    return [_Entity(s) for s in node.subscriptions]


def publishers(node: Any) -> list[Any]:
    """The node's live publishers (``.topic``, ``.type_name``, ``.depth``)."""
    own = _builtin_publishers.get(id(node), set())
    return [_Entity(p) for p in node.publishers if id(p) not in own]


def timers(node: Any) -> list[Any]:
    """The node's live timers (``.period_ns``, ``.callback``, ``.canceled``)."""
    return [_Entity(t) for t in node.timers]


def drain() -> list[tuple[str, str, Any]]:
    """Return everything published since the last drain and clear ``published``."""
    out = list(published)
    published.clear()
    return out


def set_time_ns(ns: int) -> None:
    """Set the simulated time every node's ROS clock reads.

    Raises:
        ValueError: ``ns`` is negative.
    """
    global _time_ns
    if int(ns) < 0:
        raise ValueError("time must be non-negative")
    _time_ns = int(ns)
    for node in nodes:
        try:
            _override_clock(node)
        except Exception:  # noqa: BLE001 - a destroyed node has no clock any more
            pass


def now_ns() -> int:
    """Return the simulated time in nanoseconds."""
    return _time_ns


def stop() -> None:
    """Make ``rclpy.ok()`` False (ends ``while rclpy.ok()`` loops)."""
    _state["stopped"] = True


def record_log(level: str, name: str, text: str) -> None:
    """Append one log line, up to ``LOG_CAP`` lines."""
    global logs_dropped
    if len(logs) >= LOG_CAP:
        logs_dropped += 1
        return
    logs.append((level, name, text[:LOG_TEXT_CAP]))


def load_uint8(path: str) -> array.array:
    """Read a 1-D uint8 ``.npy`` file into an ``array.array('B')`` (the stand-in's loader).

    Raises:
        RuntimeError: ``preload`` has not run.
    """
    if _load_uint8 is None:
        raise RuntimeError("rclpy_real.preload() has not run")
    return _load_uint8(path)


def adopt_buffer(msg: Any, field: str, buf: array.array) -> None:
    """Hand ``buf`` to ``msg.field`` without a copy, as a received message holds it.

    Jazzy's setter copies an ``array('B')`` unless ``ROS_PYTHON_CHECK_FIELDS`` is set; a message
    that rclpy deserializes for a subscription holds its own array, which this reproduces.
    """
    setattr(msg, f"_{field}", buf)
