"""Progress lines for long steps: shown on a terminal, silent when output is not one."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Reports steps and frame counts; a no-op unless the stream is a terminal."""

    def __init__(self, stream: TextIO | None = None, enabled: bool | None = None):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self._last = 0.0
        self._task = ""
        self.prefix = ""

    @classmethod
    def for_stream(cls, stream: TextIO) -> Progress:
        """A progress reporter that is on only when ``stream`` is a terminal."""
        try:
            tty = stream.isatty()
        except (AttributeError, ValueError):
            tty = False
        return cls(stream, tty)

    @classmethod
    def quiet(cls) -> Progress:
        return cls(sys.stderr, False)

    def step(self, what: str, detail: str = "") -> None:
        """Announce a step (one line)."""
        if self.enabled:
            self.stream.write(f"\r\033[K{self.prefix}{what}: {detail}\n")
            self.stream.flush()

    def frame(self, task: str, done: int, total: int) -> None:
        """Update a frames-done counter in place (at most ten times a second)."""
        if not self.enabled:
            return
        now = time.monotonic()
        finished = total > 0 and done >= total
        if not finished and task == self._task and now - self._last < 0.1:
            return
        self._last, self._task = now, task
        count = f"{done}/{total}" if total > 0 else f"{done}"
        self.stream.write(f"\r\033[K{self.prefix}  {task}: frame {count}")
        if finished:
            self.stream.write("\n")
        self.stream.flush()
