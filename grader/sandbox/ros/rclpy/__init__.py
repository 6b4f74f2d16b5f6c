"""ROS 2 Humble ``rclpy`` stand-in for the grader's sandbox (see ``rclpy._harness``)."""

from __future__ import annotations

from typing import Any

from rclpy import (  # noqa: F401  (rclpy.node etc. are reachable after `import rclpy`)
    _harness,
    callback_groups,
    clock,
    duration,
    exceptions,
    executors,
    logging,
    node,
    parameter,
    qos,
    task,
    time,
    timer,
)
from rclpy.context import Context, get_default_context
from rclpy.parameter import Parameter  # noqa: F401
from rclpy.task import Future  # noqa: F401
from rclpy.utilities import ok, remove_ros_args  # noqa: F401

_global_executor: executors.Executor | None = None


def init(*, args: Any = None, context: Context | None = None, domain_id: int | None = None,
         signal_handler_options: Any = None) -> None:
    """Initialize rclpy (``args`` are accepted and ignored).

    Raises:
        RuntimeError: Called again before ``shutdown``.
    """
    (context or get_default_context()).init(args, domain_id=domain_id)


def shutdown(*, context: Context | None = None, uninstall_handlers: bool | None = None) -> None:
    """Shut rclpy down. Raises RCLError when already shut down, like rclpy."""
    (context or get_default_context()).shutdown()


def try_shutdown(*, context: Context | None = None, uninstall_handlers: bool | None = None) -> None:
    (context or get_default_context()).try_shutdown()


def get_global_executor() -> executors.Executor:
    global _global_executor
    if _global_executor is None:
        _global_executor = executors.SingleThreadedExecutor()
    return _global_executor


def create_node(node_name: str, **kwargs: Any) -> node.Node:
    return node.Node(node_name, **kwargs)


def spin(node: node.Node, executor: executors.Executor | None = None) -> None:
    """Return at once, after ``_harness.on_spin(False)`` if set."""
    ex = get_global_executor() if executor is None else executor
    ex.add_node(node)
    try:
        ex.spin()
    finally:
        ex.remove_node(node)


def spin_once(node: node.Node, *, executor: executors.Executor | None = None,
              timeout_sec: float | None = None) -> None:
    """Return at once, after ``_harness.on_spin(True)`` if set."""
    ex = get_global_executor() if executor is None else executor
    ex.add_node(node)
    try:
        ex.spin_once(timeout_sec=timeout_sec)
    finally:
        ex.remove_node(node)


def spin_until_future_complete(node: node.Node, future: Future,
                               executor: executors.Executor | None = None,
                               timeout_sec: float | None = None) -> None:
    ex = get_global_executor() if executor is None else executor
    ex.add_node(node)
    try:
        ex.spin_until_future_complete(future, timeout_sec)
    finally:
        ex.remove_node(node)
