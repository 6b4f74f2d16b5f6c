"""rclpy.context.Context: the single process-wide context, state kept in the harness."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy import _harness


class Context:
    """rclpy's init/shutdown state."""

    def __init__(self) -> None:
        self._callbacks: list[Callable[[], None]] = []

    def init(self, args: Any = None, *, initialize_logging: bool = True,
             domain_id: int | None = None) -> None:
        """Raises: RuntimeError: called twice without shutdown, as rclpy does."""
        st = _harness._state
        if st["init"] and st["by_harness"]:
            st["by_harness"] = False  # the driver initialized first (_harness.ensure_init)
            return
        if st["init"]:
            raise RuntimeError("Context.init() must only be called once")
        st.update(init=True, shutdown=False, stopped=False, by_harness=False)

    def ok(self) -> bool:
        st = _harness._state
        return st["init"] and not st["shutdown"] and not st["stopped"]

    def shutdown(self) -> None:
        """Shut down; like ``rclpy.shutdown``, a fresh default context takes this one's place.

        Raises:
            RuntimeError: Not initialized (also the second ``rclpy.shutdown()``, as in
                Humble, where the first one replaced the default context).
        """
        st = _harness._state
        if not st["init"]:
            raise RuntimeError("Context must be initialized before it can be shutdown")
        st.update(init=False, shutdown=True, by_harness=False)
        for cb in self._callbacks:
            cb()

    def try_shutdown(self) -> None:
        if _harness._state["init"]:
            self.shutdown()

    def on_shutdown(self, callback: Callable[[], None]) -> None:
        self._callbacks.append(callback)

    def get_domain_id(self) -> int:
        return 0

    def __enter__(self) -> Context:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.try_shutdown()


_default_context = Context()


def get_default_context() -> Context:
    return _default_context
