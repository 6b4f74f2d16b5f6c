"""The worker's driver as its parts (feeding, probing) see it: what they may use of it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from grader.sandbox.encode import ArrayStore
from grader.sandbox.guards import Guards, Seeder, SimClock

# What a timed call returns: (ok, value, exception, wall seconds, cpu seconds).
CallResult = tuple[bool, Any, "BaseException | None", float, float]


class DriverHost(Protocol):
    """One worker attempt's state and its timed calls (``grader.sandbox.driver.Driver``)."""

    job: dict[str, Any]
    g: Guards
    clock: SimClock
    seeder: Seeder
    store: ArrayStore
    emit: Callable[[dict[str, Any]], None]
    module: Any  # the student's module
    node: Any  # the node built from it
    harness: Any  # the engine's driver interface
    slowest: float | None  # the slowest finished frame's wall seconds, for the hang limit
    run_delay: float  # seconds the last call waited runnable (or -1)
    answered: bool  # whether the node has published on any frame of this worker

    def call(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> CallResult:
        """Call student code under the per-call limit."""
        ...

    def call_frame(self, fn: Callable[..., Any], *args: Any) -> CallResult:
        """Call a frame's callback or timer under the frame's limit."""
        ...

    def error(self, exc: BaseException) -> dict[str, Any]:
        """A StudentError dict for ``exc``."""
        ...

    def begin(self, phase: str, **kw: Any) -> None:
        """Say a phase begins (the parent starts its clock on it)."""
        ...

    def wait_hold(self) -> None:
        """Wait while another grade of a batch is timed."""
        ...

    def drain_logs(self) -> list[str]:
        """The node's log lines since the last drain."""
        ...

    def module_classes(self, mod: Any) -> list[type]:
        """The classes ``mod`` defines."""
        ...
