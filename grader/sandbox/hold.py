"""Grades run side by side (a batch) hold their workers' frames while one of them is timed."""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from collections.abc import Iterator
from pathlib import Path

HOLD_ENV = "GRADER_HOLD_DIR"
# How long a timing phase waits for the other grades' workers to finish the frame they are
# in (a slow node's frame takes seconds); past it, timing starts beside what still runs.
SETTLE_SECONDS = 30.0
POLL = 0.05


class Hold:
    """One grade's part in a batch's hold folder.

    A grade timing its node (:meth:`timing`) leaves ``timing-PID`` there; every other grade's
    sandbox runner sees it (:meth:`requested`), tells its worker to wait before its next frame
    and, once it waits, leaves ``held-PID`` (:meth:`held`). A runner whose worker is feeding
    frames leaves ``worker-PID`` (:meth:`working`), so the timing grade knows whom to wait
    for. Timing phases take turns on ``timing.lock`` (``turn-PID`` while waiting for it).
    Markers of a grade that died (a batch kills one past its time) are ignored by its PID;
    :func:`waiting` tells the batch which of its grades wait on another's timing.

    Args:
        directory: The batch's hold folder (it exists).
    """

    def __init__(self, directory: Path) -> None:
        self.dir = Path(directory)
        self.pid = os.getpid()

    @classmethod
    def from_env(cls) -> Hold | None:
        """The hold of the batch this grade runs in, or None outside a batch."""
        d = os.environ.get(HOLD_ENV)
        return cls(Path(d)) if d and Path(d).is_dir() else None

    def _pids(self, prefix: str) -> set[int]:
        out = set()
        for p in self.dir.glob(f"{prefix}-*"):
            try:
                pid = int(p.name.split("-", 1)[1])
            except ValueError:
                continue
            if pid != self.pid and _alive(pid):
                out.add(pid)
        return out

    def _mark(self, prefix: str, on: bool) -> None:
        p = _marker(self.dir, prefix, self.pid)
        try:
            if on:
                p.touch()
            else:
                p.unlink(missing_ok=True)
        except OSError:
            pass  # the batch removed its folder: nothing to hold for any more

    def requested(self) -> bool:
        """Whether another grade is timing its node now."""
        return bool(self._pids("timing"))

    def held(self, on: bool) -> None:
        """Say that this grade's worker waits (or no longer waits) before its next frame."""
        self._mark("held", on)

    def working(self, on: bool) -> None:
        """Say that this grade has a worker feeding frames (or no longer)."""
        self._mark("worker", on)

    @contextlib.contextmanager
    def timing(self, settle: float = SETTLE_SECONDS) -> Iterator[float]:
        """Time this grade's node with the other grades' workers waiting.

        Waits its turn, asks the others to hold, and waits up to ``settle`` seconds for every
        grade with a worker feeding frames to hold.

        Yields:
            The seconds spent waiting for the turn and for the others to hold.
        """
        t0 = time.monotonic()
        with open(self.dir / "timing.lock", "a") as lock:
            self._mark("turn", True)  # waiting for the turn: not this grade's own time either
            try:
                fcntl.flock(lock, fcntl.LOCK_EX)
            finally:
                self._mark("turn", False)
            self._mark("timing", True)
            try:
                end = time.monotonic() + settle
                while time.monotonic() < end and self._pids("worker") - self._pids("held"):
                    time.sleep(POLL)
                yield time.monotonic() - t0
            finally:
                self._mark("timing", False)
                fcntl.flock(lock, fcntl.LOCK_UN)


def waiting(directory: Path, pid: int) -> bool:
    """Whether grade ``pid`` waits on another grade's timing now (its worker held, or its
    own timing waiting for the turn): time that is not its own.

    Args:
        directory: The batch's hold folder.
        pid: The grade's process.
    """
    return any(_marker(Path(directory), what, pid).exists() for what in ("held", "turn"))


def _marker(directory: Path, prefix: str, pid: int) -> Path:
    return directory / f"{prefix}-{pid}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
