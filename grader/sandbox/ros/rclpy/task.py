"""rclpy.task: Future and Task (no event loop: nothing completes by itself)."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any


class Future:
    """The result of an asynchronous operation."""

    def __init__(self, *, executor: Any = None) -> None:
        self._state = "pending"
        self._result: Any = None
        self._exception: BaseException | None = None
        self._callbacks: list[Callable[[Future], None]] = []

    def __await__(self) -> Any:
        while not self.done():
            yield
        return self.result()

    def cancel(self) -> None:
        if not self.done():
            self._state = "cancelled"
            self._run_callbacks()

    def cancelled(self) -> bool:
        return self._state == "cancelled"

    def done(self) -> bool:
        return self._state != "pending"

    def result(self) -> Any:
        if self._exception is not None:
            raise self._exception
        return self._result

    def exception(self) -> BaseException | None:
        return self._exception

    def set_result(self, result: Any) -> None:
        self._result, self._state = result, "finished"
        self._run_callbacks()

    def set_exception(self, exception: BaseException) -> None:
        self._exception, self._state = exception, "finished"
        self._run_callbacks()

    def add_done_callback(self, callback: Callable[[Future], None]) -> None:
        if self.done():
            callback(self)
        else:
            self._callbacks.append(callback)

    def _run_callbacks(self) -> None:
        cbs, self._callbacks = self._callbacks, []
        for cb in cbs:
            cb(self)


class Task(Future):
    """A callable or coroutine run once, at once, when created (there is no event loop)."""

    def __init__(self, handler: Callable, args: Any = None, kwargs: Any = None,
                 executor: Any = None) -> None:
        super().__init__(executor=executor)
        self._handler, self._args, self._kwargs = handler, args or (), kwargs or {}

    def __call__(self) -> None:
        if self.done():
            return
        try:
            out = self._handler(*self._args, **self._kwargs)
            if inspect.iscoroutine(out):
                try:
                    out.send(None)
                except StopIteration as stop:
                    self.set_result(stop.value)
                    return
                out.close()
                return
            self.set_result(out)
        except Exception as e:  # rclpy stores a task's exception on the task
            self.set_exception(e)

    def executing(self) -> bool:
        return False
