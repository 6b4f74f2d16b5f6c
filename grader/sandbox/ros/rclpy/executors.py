"""rclpy.executors: spinning never blocks; it calls ``_harness.on_spin`` if the driver set one."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy import _harness
from rclpy.context import Context, get_default_context
from rclpy.task import Task


class ExternalShutdownException(Exception):
    """The context was shut down while spinning."""


class ShutdownException(Exception):
    """The executor was shut down."""


class TimeoutException(Exception):
    """spin_once timed out."""


class ConditionReachedException(Exception):
    """A wait condition was reached."""


class Executor:
    """Holds nodes; ``spin``/``spin_once`` return at once after the driver's hook."""

    def __init__(self, *, context: Context | None = None) -> None:
        self._context = get_default_context() if context is None else context
        self._nodes: list[Any] = []
        self._is_shutdown = False

    @property
    def context(self) -> Context:
        return self._context

    def add_node(self, node: Any) -> bool:
        if node in self._nodes:
            return False
        self._nodes.append(node)
        node._executor = self
        return True

    def remove_node(self, node: Any) -> None:
        if node in self._nodes:
            self._nodes.remove(node)

    def get_nodes(self) -> list[Any]:
        return list(self._nodes)

    def wake(self) -> None:
        """Nothing waits."""

    def create_task(self, callback: Callable, *args: Any, **kwargs: Any) -> Task:
        task = Task(callback, args, kwargs, executor=self)
        task()
        return task

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        self._is_shutdown = True
        self._nodes.clear()
        return True

    def spin(self) -> None:
        _harness._spin(False)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        _harness._spin(True)

    def spin_until_future_complete(self, future: Any, timeout_sec: float | None = None) -> None:
        if not future.done():
            _harness._spin(True)

    def spin_once_until_future_complete(self, future: Any,
                                        timeout_sec: float | None = None) -> None:
        self.spin_until_future_complete(future, timeout_sec)

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.shutdown()


class SingleThreadedExecutor(Executor):
    pass


class MultiThreadedExecutor(Executor):
    def __init__(self, num_threads: int | None = None, *, context: Context | None = None) -> None:
        super().__init__(context=context)
        self._num_threads = num_threads or 2
