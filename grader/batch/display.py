"""The batch's progress: one live ``rich`` display on a terminal, a plain line a grade otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO

from rich.progress import BarColumn, MofNCompleteColumn, TextColumn
from rich.progress import Progress as Bars

from grader.batch.gradebook import GRADED
from grader.progress import is_terminal, terminal_console

REFRESH = 1.0  # seconds between redraws when nothing finished (the elapsed time moves)


def clock(seconds: float) -> str:
    """``seconds`` as ``H:MM:SS`` or ``M:SS``."""
    s = max(0, int(round(seconds)))
    h, rest = divmod(s, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"


class BatchDisplay:
    """Done / total, running now, failures, elapsed and an estimate of what is left.

    The estimate is the batch's own rate so far (wall seconds per grade finished, side by side
    included) times the grades left: it needs one grade done, and it moves as they finish.

    Args:
        stream: Where to draw (default stderr). On a terminal, one live display; otherwise a
            plain line per grade finished.
        total: Grades to run.
        live: Force the live display on or off (default: whether ``stream`` is a terminal).
    """

    def __init__(self, stream: TextIO | None, total: int, live: bool | None = None) -> None:
        self.stream = stream or sys.stderr
        self.live = is_terminal(self.stream) if live is None else live
        self.total = total
        self.done = 0
        self.failures = 0
        self.running: list[str] = []
        self.t0 = time.monotonic()
        self._drawn = 0.0
        self._bars: Bars | None = None
        if self.live and total:
            self._bars = Bars(TextColumn("grading"), BarColumn(), MofNCompleteColumn(),
                              TextColumn("{task.fields[line]}"),
                              console=terminal_console(self.stream), auto_refresh=False,
                              redirect_stdout=False, redirect_stderr=False)
            self._bars.start()
            self._id = self._bars.add_task("grading", total=total, line=self.line())

    def eta(self) -> float | None:
        """Seconds left at the rate so far (None before the first grade finishes)."""
        if not self.done:
            return None
        return (time.monotonic() - self.t0) / self.done * (self.total - self.done)

    def line(self) -> str:
        """The state in words: running now, failures, elapsed, estimate."""
        cur = ", ".join(self.running[:3]) + (" …" if len(self.running) > 3 else "")
        left = self.eta()
        return (f"running: {cur or '-'}  failures: {self.failures}  "
                f"elapsed {clock(time.monotonic() - self.t0)}  "
                f"left {'?' if left is None else '~' + clock(left)}")

    def show(self, running: list[str]) -> None:
        """Redraw with what runs now (at most once a second unless it changed)."""
        changed = running != self.running
        self.running = list(running)
        if self._bars is None or (not changed and time.monotonic() - self._drawn < REFRESH):
            return
        self._draw()

    def finished(self, key: str, status: str, seconds: float) -> None:
        """One grade is done: a line for it (a failure is named on a terminal too)."""
        self.done += 1
        self.running = [k for k in self.running if k != key]
        if status != GRADED:
            self.failures += 1
        if self._bars is not None:
            if status != GRADED:
                self._bars.console.print(f"  {key}: {status}")
            self._draw()
        else:
            self.stream.write(f"[{self.done}/{self.total}] {key}: {status} ({seconds:.0f} s); "
                              f"{self.line()}\n")
            self.stream.flush()

    def _draw(self) -> None:
        self._drawn = time.monotonic()
        self._bars.update(self._id, completed=self.done, line=self.line())
        self._bars.refresh()

    def close(self) -> None:
        """Leave the last state on screen."""
        if self._bars is not None:
            self._draw()
            self._bars.stop()
            self._bars = None
