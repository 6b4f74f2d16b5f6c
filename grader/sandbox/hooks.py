"""The worker's hooks on what raises no audit event: fork_exec, dir_fd opens, signals, exits.

Each replaces one function of the standard library with a guarded one that asks the worker's
:class:`~grader.sandbox.guards.Guards` whether the caller is the worker itself and records a
refusal with the student's file and line.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Protocol

FLOOD = 16 << 20  # bytes written to stdout or stderr before the flood is named


class GuardsAPI(Protocol):
    """What the hooks ask of the worker's guards (``grader.sandbox.guards.Guards``)."""

    emit: Any

    def privileged(self) -> bool:
        """Whether the worker itself is calling."""
        ...

    def record(self, what: str, detail: str, blocked: bool = True, depth: int = 2) -> None:
        """Write a guard event with the student's file and line."""
        ...

    def audit(self, event: str, args: tuple[Any, ...]) -> None:
        """The audit hook's judgement of one event (raises PermissionError)."""
        ...

    def student_location(self, depth: int = 1) -> tuple[str | None, int | None]:
        """The innermost student frame on the stack."""
        ...

    def is_student_file(self, filename: str) -> bool:
        """Whether a code object's file belongs to the submission."""
        ...

    def banned_name(self, name: str) -> str | None:
        """The banned entry ``name`` falls under."""
        ...

    def refuse(self, name: str) -> Any:
        """Record a banned import; raise, or return a poisoned module."""
        ...

    def flooded(self, stream: str) -> None:
        """Say once who flooded stdout or stderr."""
        ...


def install(guards: GuardsAPI) -> None:
    """Install every hook (once, after the audit hook)."""
    _guard_import_module(guards)
    # ctypes.pythonapi is dlopen(NULL): every libc symbol (system, fork, open) without an
    # audit event. New handles need ctypes.dlopen, which the hook refuses.
    ctypes = sys.modules.get("ctypes")
    if ctypes is not None and hasattr(ctypes, "pythonapi"):
        del ctypes.pythonapi
    _guard_dir_fd(guards)
    _guard_fork_exec(guards)
    _guard_output(guards)
    _guard_signals(guards)
    _guard_exit(guards)


def _guard_import_module(guards: GuardsAPI) -> None:
    import importlib

    orig_import_module = importlib.import_module

    def import_module(name: str, package: str | None = None) -> Any:
        if not name.startswith(".") and guards.banned_name(name) and not guards.privileged():
            if guards.is_student_file(sys._getframe(1).f_code.co_filename):
                return guards.refuse(name)
        return orig_import_module(name, package)

    importlib.import_module = import_module


def _guard_output(guards: GuardsAPI) -> None:
    # Only the last 64 kB of output are kept; say once, with the line, who flooded it.
    class _Counted:
        def __init__(self, stream: Any, name: str) -> None:
            self._stream, self._name, self._bytes = stream, name, 0

        def write(self, text: Any) -> Any:
            n = self._stream.write(text)
            self._bytes += len(text) if isinstance(text, (str, bytes)) else 0
            if self._bytes > FLOOD:
                guards.flooded(self._name)
            return n

        def __getattr__(self, name: str) -> Any:
            return getattr(self._stream, name)

    sys.stdout = _Counted(sys.stdout, "stdout")
    sys.stderr = _Counted(sys.stderr, "stderr")


def _guard_fork_exec(guards: GuardsAPI) -> None:
    # subprocess.Popen raises an audit event; the C function under it does not.
    import _posixsubprocess
    import subprocess

    orig = _posixsubprocess.fork_exec

    def fork_exec(*args: Any, **kwargs: Any) -> int:
        if not guards.privileged():
            guards.record("subprocess", "_posixsubprocess.fork_exec refused", True)
            raise PermissionError("blocked by the grader: _posixsubprocess.fork_exec")
        return orig(*args, **kwargs)

    _posixsubprocess.fork_exec = fork_exec
    subprocess._fork_exec = fork_exec


def _guard_dir_fd(guards: GuardsAPI) -> None:
    # The "open" audit event leaves out dir_fd, so a relative name would be judged against
    # the cwd; resolve it against the directory the descriptor names instead.
    import posix

    orig_open = posix.open

    def open_(path: Any, flags: int, mode: int = 0o777, *, dir_fd: int | None = None) -> int:
        if dir_fd is not None and not guards.privileged():
            try:
                rel = os.fsdecode(os.fspath(path))
            except TypeError:
                rel = ""
            if rel and not rel.startswith("/"):
                base = fd_path(dir_fd)
                if base is None:
                    guards.record("read-forbidden", f"os.open({rel!r}, dir_fd=...) refused")
                    raise PermissionError("blocked by the grader: unresolvable dir_fd")
                guards.audit("open", (os.path.join(base, rel), None, flags))
        return orig_open(path, flags, mode, dir_fd=dir_fd)

    os.open = posix.open = open_


def _guard_signals(guards: GuardsAPI) -> None:
    import signal

    owned = {signal.SIGALRM, signal.SIGUSR1}
    orig_signal, orig_alarm, orig_setitimer = signal.signal, signal.alarm, signal.setitimer

    def sig(signum: Any, handler: Any) -> Any:
        if signum in owned and not guards.privileged():
            guards.record("signal", f"signal.signal({signum}) refused: the grader's timer", True)
            raise PermissionError("the grader owns this signal")
        return orig_signal(signum, handler)

    def alarm(seconds: int) -> int:
        if not guards.privileged():
            guards.record("signal", "signal.alarm refused: the grader's timer", True)
            raise PermissionError("the grader owns SIGALRM")
        return orig_alarm(seconds)

    def setitimer(which: int, seconds: float, interval: float = 0.0) -> Any:
        if which == signal.ITIMER_REAL and not guards.privileged():
            guards.record("signal", "signal.setitimer refused: the grader's timer", True)
            raise PermissionError("the grader owns ITIMER_REAL")
        return orig_setitimer(which, seconds, interval)

    signal.signal, signal.alarm, signal.setitimer = sig, alarm, setitimer


def _guard_exit(guards: GuardsAPI) -> None:
    # os._exit ends the process at once; leave a note of where, for the error report.
    orig_exit = os._exit

    def _exit(code: int) -> None:
        if not guards.privileged():
            file, line = guards.student_location(2)
            try:
                guards.emit({"ev": "exit_call", "code": int(code) if isinstance(code, int)
                             else None, "file": file, "line": line})
            except BaseException:  # noqa: BLE001 - exiting anyway
                pass
        orig_exit(code)

    os._exit = _exit


def fd_path(fd: int) -> str | None:
    """The absolute path an open descriptor names, or None."""
    try:
        target = os.readlink(f"/proc/self/fd/{int(fd)}")
    except (OSError, ValueError):
        return None
    return target if target.startswith("/") else None
