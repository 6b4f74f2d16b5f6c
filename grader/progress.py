"""Progress lines for long steps, drawn by ``rich``: shown on a terminal, silent when not one."""

from __future__ import annotations

import sys
import time
from typing import TextIO

from rich.console import Console
from rich.progress import BarColumn, TextColumn
from rich.progress import Progress as Bars


def terminal_console(stream: TextIO) -> Console:
    """A rich console drawing on ``stream`` as a terminal (the caller decided it is one).

    Args:
        stream: Where to draw.

    Returns:
        The console: no markup, no highlighting, so a student's file name is printed as is.
    """
    return Console(file=stream, force_terminal=True, highlight=False, markup=False,
                   soft_wrap=True)


def is_terminal(stream: TextIO) -> bool:
    """Whether ``stream`` is a terminal (a closed or odd stream is not)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class Progress:
    """Reports steps and frame counts; a no-op unless enabled (by default: on a terminal)."""

    def __init__(self, stream: TextIO | None = None, enabled: bool | None = None):
        self.stream = stream or sys.stderr
        self.enabled = is_terminal(self.stream) if enabled is None else enabled
        self._console = terminal_console(self.stream) if self.enabled else None
        self._bars: Bars | None = None
        self._bar_id = None
        self._last = 0.0
        self._task = ""
        self.prefix = ""

    @classmethod
    def for_stream(cls, stream: TextIO) -> Progress:
        """A progress reporter that is on only when ``stream`` is a terminal."""
        return cls(stream, is_terminal(stream))

    @classmethod
    def quiet(cls) -> Progress:
        return cls(sys.stderr, False)

    def step(self, what: str, detail: str = "") -> None:
        """Announce a step (one line, above a frame counter still drawn)."""
        if self._console is not None:
            self._console.print(f"{self.prefix}{what}: {detail}")

    def frame(self, task: str, done: int, total: int) -> None:
        """Update a frames-done counter in place (at most ten times a second)."""
        if self._console is None:
            return
        now = time.monotonic()
        finished = total > 0 and done >= total
        if task != self._task:
            self._close_bar()
        elif not finished and now - self._last < 0.1:
            return
        self._last, self._task = now, task
        count = f"{done}/{total}" if total > 0 else f"{done}"
        text = f"{self.prefix}  {task}: frame {count}"
        if self._bars is None:
            self._bars = Bars(TextColumn("{task.description}"), BarColumn(),
                              console=self._console, auto_refresh=False,
                              redirect_stdout=False, redirect_stderr=False)
            self._bars.start()
            self._bar_id = self._bars.add_task(text, total=total if total > 0 else None)
        self._bars.update(self._bar_id, description=text, completed=done)
        self._bars.refresh()
        if finished:
            self._close_bar()

    def _close_bar(self) -> None:
        if self._bars is not None:
            self._bars.stop()  # the last state stays on screen, as a line
            self._bars = None
            self._task = ""
