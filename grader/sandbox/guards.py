"""In-process guards of the worker: audit hook, banned imports, simulated clock, seeding.

Audit hooks are evidence-grade, not a security boundary: code that uses ctypes can step around
them. The OS-level limits (rlimits, network namespace, uid) are in ``limits.py``.
"""

from __future__ import annotations

import builtins
import os
import sys
import threading
import time
import types
from collections.abc import Callable
from typing import Any

from grader.sandbox import hooks
from grader.sandbox.hooks import FLOOD, fd_path

_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND
_MAX_GUARD_EVENTS = 200

_BLOCK_ALWAYS = {
    "subprocess.Popen": "subprocess",
    "os.system": "subprocess",
    "os.exec": "subprocess",
    "os.posix_spawn": "subprocess",
    "os.spawn": "subprocess",
    "os.fork": "subprocess",
    "os.forkpty": "subprocess",
    "os.startfile": "subprocess",
    "socket.__new__": "socket",
    "socket.connect": "socket",
    "socket.bind": "socket",
    "socket.sendto": "socket",
    "socket.sendmsg": "socket",
    "socket.getaddrinfo": "socket",
    "socket.gethostbyname": "socket",
    "socket.gethostbyaddr": "socket",
    "ctypes.dlopen": "dlopen",
}
_WRITE_EVENTS = {
    "os.rename": (0, 1),
    "os.remove": (0,),
    "os.rmdir": (0,),
    "os.mkdir": (0,),
    "os.chmod": (0,),
    "os.chown": (0,),
    "os.link": (0, 1),
    "os.symlink": (1,),
    "os.truncate": (0,),
    "os.utime": (0,),
    "os.chflags": (0,),
    "os.lchown": (0,),
    "os.lchmod": (0,),
    "os.setxattr": (0,),
    "os.removexattr": (0,),
    "shutil.rmtree": (0,),
    "shutil.move": (1,),
}
_MAX_VIEW_EVENTS = 20  # reads and listings outside the allowlist root, recorded per worker
_LIST_EVENTS = {"os.listdir", "os.scandir", "os.walk", "os.fwalk", "glob.glob", "glob.glob/2",
                "pathlib.Path.glob", "pathlib.Path.rglob"}


class Guards:
    """The worker's guard state: who the student is, where it may write, what it may not read.

    Args:
        workspace: The submission's working copy.
        student_roots: Folders whose files count as student code (workspace, import roots).
        scratch: The job's own writable scratch folder.
        forbidden: Paths never readable or listable.
        banned: Banned module names (top-level or dotted).
        emit: Writes one event dict to the events file.
        view: With the allowlist root, every path the worker can see: a read or a listing
            elsewhere finds nothing, and is recorded for the TA (a search for truth).
    """

    def __init__(
        self,
        workspace: str,
        student_roots: list[str],
        scratch: str,
        forbidden: list[str],
        banned: list[str],
        emit: Callable[[dict[str, Any]], None],
        view: list[str] | None = None,
    ) -> None:
        self.workspace = os.path.realpath(workspace)
        self.roots = [os.path.realpath(r) for r in student_roots]
        self.scratch = os.path.realpath(scratch)
        self.forbidden = [os.path.realpath(p) for p in forbidden]
        self.banned = [b.strip() for b in banned if b.strip()]
        # After a module-level banned import stopped the import, the driver imports again
        # with stand-ins, so only the code that uses the library fails.
        self.poison = False
        self.emit = emit
        self.pid = os.getpid()
        self.main_thread = threading.get_ident()
        self._harness = 0  # >0 while the worker itself does file work
        self._inside = False
        self._count = 0
        self._student_cache: dict[str, bool] = {}
        self._orig_import = builtins.__import__
        self._temp_root: str | None = None
        self._temp_own: set[str] = set()
        self.view = None if view is None else [os.path.realpath(v) for v in view]
        self._view_seen = 0
        self._flooded = False

    # -- who is calling -------------------------------------------------------------------
    def is_student_file(self, filename: str) -> bool:
        """Whether a code object's file belongs to the submission."""
        hit = self._student_cache.get(filename)
        if hit is None:
            real = os.path.realpath(filename) if filename and not filename.startswith("<") else ""
            hit = any(_within(real, r) for r in self.roots) if real else False
            self._student_cache[filename] = hit
        return hit

    def student_location(self, depth: int = 1) -> tuple[str | None, int | None]:
        """The innermost student frame on the current stack, as (relative file, line)."""
        f = sys._getframe(depth)
        while f is not None:
            if self.is_student_file(f.f_code.co_filename):
                return self.relname(f.f_code.co_filename), f.f_lineno
            f = f.f_back
        return None, None

    def relname(self, filename: str) -> str:
        """A student file name relative to the workspace (or to its import root)."""
        real = os.path.realpath(filename)
        for r in [self.workspace, *self.roots]:
            if _within(real, r):
                return os.path.relpath(real, r)
        return os.path.basename(filename)

    # -- harness mode ---------------------------------------------------------------------
    def harness(self) -> _HarnessMode:
        """Context manager: the worker's own file work (reading frames, writing arrays)."""
        return _HarnessMode(self)

    def privileged(self) -> bool:
        """Whether the worker itself (harness mode, main thread) is calling."""
        return self._harness > 0 and threading.get_ident() == self.main_thread

    # -- recording ------------------------------------------------------------------------
    def record(self, what: str, detail: str, blocked: bool = True, depth: int = 2) -> None:
        """Write a guard event (capped per worker) with the student's file and line."""
        self._count += 1
        if self._count > _MAX_GUARD_EVENTS:
            return
        file, line = self.student_location(depth)
        if self._count == _MAX_GUARD_EVENTS:
            detail = f"{detail} (further guard events of this run not recorded)"
        self.emit({"ev": "guard", "what": what, "detail": detail[:500], "file": file,
                   "line": line, "blocked": blocked})

    # -- the audit hook -------------------------------------------------------------------
    def audit(self, event: str, args: tuple[Any, ...]) -> None:
        """The audit hook: raise PermissionError for what is not allowed, and record it."""
        if self._inside or self.privileged():
            return
        what = _BLOCK_ALWAYS.get(event)
        reason = None
        if what is not None:
            reason = f"{event}{_short_args(args)}"
        elif event == "open":
            what, reason = self._check_open(args)
        elif event in _WRITE_EVENTS:
            for i in _WRITE_EVENTS[event]:
                path = args[i] if i < len(args) else None
                if self._outside(path):
                    what, reason = "write-outside", f"{event} {path!r}"
                    break
        elif event in _LIST_EVENTS:
            path = args[0] if args else None
            if self._forbidden(path):
                what, reason = "read-forbidden", f"{event} {path!r}"
        elif event in ("os.kill", "os.killpg"):
            pid = args[0] if args else None
            if pid not in (0, self.pid):
                what, reason = "signal", f"{event}{_short_args(args)}"
        if reason is None:
            if self.view is not None and (event == "open" or event in _LIST_EVENTS):
                self._outside_view(event, args)
            return
        self._inside = True
        try:
            self.record(what or "blocked", reason, True, depth=3)
        finally:
            self._inside = False
        raise PermissionError(f"blocked by the grader: {reason}")

    def _check_open(self, args: tuple[Any, ...]) -> tuple[str | None, str | None]:
        path = args[0] if args else None
        if path is None or isinstance(path, int):
            return None, None
        mode = args[1] if len(args) > 1 else "r"
        flags = args[2] if len(args) > 2 else 0
        writing = (isinstance(mode, str) and any(c in mode for c in "wax+")) or (
            isinstance(flags, int) and flags & _WRITE_FLAGS
        )
        if writing and self._outside(path):
            return "write-outside", f"open {path!r} for writing"
        if self._forbidden(path):
            return "read-forbidden", f"open {path!r}"
        return None, None

    def _outside_view(self, event: str, args: tuple[Any, ...]) -> None:
        path = args[0] if args else None
        if path is None or isinstance(path, int) or self._view_seen >= _MAX_VIEW_EVENTS:
            return
        real = self._real(path)
        if real is None or any(_within(real, v) for v in self.view or []):
            return
        self._view_seen += 1
        self._inside = True
        try:
            self.record("outside-view", f"{event} {path!r}: not in the worker's view"
                        + (" (further ones not recorded)" if
                           self._view_seen == _MAX_VIEW_EVENTS else ""), False, depth=4)
        finally:
            self._inside = False

    def _real(self, path: Any) -> str | None:
        try:
            p = os.fsdecode(os.fspath(path))
        except TypeError:
            return None
        return os.path.realpath(p)

    def _outside(self, path: Any) -> bool:
        if path is None or isinstance(path, int):
            return False
        real = self._real(path)
        if real is None:
            return False
        if real in ("/dev/null",):
            return False
        return not (_within(real, self.workspace) or _within(real, self.scratch))

    def fence_temp(self, root: str, own: set[str]) -> None:
        """Forbid the grader's other folders in its temporary folder ROOT (``grader-*``: other
        submissions' working copies and jobs in a batch); OWN are this run's names there."""
        self._temp_root = os.path.realpath(root)
        self._temp_own = set(own)

    def _forbidden(self, path: Any) -> bool:
        if path is None:
            return False
        if isinstance(path, int):  # os.listdir(fd) / os.scandir(fd)
            path = fd_path(path)
            if path is None:
                return False
        real = self._real(path)
        if real is None:
            return False
        if _within(real, self.workspace):
            return False
        root = self._temp_root
        if root and real != root and _within(real, root):
            top = real[len(root):].lstrip("/").split("/", 1)[0]
            if top.startswith("grader-") and top not in self._temp_own:
                return True
        if any(_within(real, f) for f in self.forbidden):
            return True
        # Another process's memory, environment and files (the grader's among them).
        if real.startswith("/proc/"):
            part = real[6:].split("/", 1)[0]
            if part.isdigit() and int(part) != self.pid:
                return True
        return False

    # -- banned imports -------------------------------------------------------------------
    def banned_name(self, name: str) -> str | None:
        """The banned entry that ``name`` falls under, if any."""
        for b in self.banned:
            if name == b or name.startswith(b + "."):
                return b
        return None

    def guarded_import(self, name: str, globals: Any = None, locals: Any = None,
                       fromlist: Any = (), level: int = 0) -> Any:
        """``builtins.__import__`` replacement: student import statements of banned modules."""
        if level == 0 and self.banned and not self.privileged():
            caller = sys._getframe(1)
            if self.is_student_file(caller.f_code.co_filename):
                names = [name]
                if fromlist:
                    names += [f"{name}.{f}" for f in fromlist if isinstance(f, str) and f != "*"]
                for n in names:
                    if self.banned_name(n):
                        stand_in = self.refuse(n)
                        # ``import a.b`` binds ``a``; ``from a.b import c`` reads c off a.b.
                        return stand_in if fromlist else BannedModule(name.split(".")[0])
        return self._orig_import(name, globals, locals, fromlist, level)

    def refuse(self, name: str) -> Any:
        """Record a banned import; raise, or in stand-in mode return a poisoned module."""
        self.record("import-banned", f"import of {name} (banned in this assignment)", True,
                    depth=3)
        if self.poison:
            return BannedModule(name)
        err = ModuleNotFoundError(f"No module named '{name}' (banned in this assignment)")
        err.name = name
        err.grader_banned = True  # type: ignore[attr-defined]
        raise err

    def install(self) -> None:
        """Install the audit hook, the import guards and the hooks on what raises no audit
        event (:mod:`grader.sandbox.hooks`), once."""
        sys.addaudithook(self.audit)
        builtins.__import__ = self.guarded_import
        sys.meta_path.insert(0, _BannedFinder(self))
        hooks.install(self)

    def flooded(self, stream: str) -> None:
        """Say once, with the line, who flooded stdout or stderr (only 64 kB are kept)."""
        if not self._flooded:
            self._flooded = True
            self.record("output", f"the node wrote more than {FLOOD >> 20} MB to "
                        f"{stream}; only the last 64 kB are kept", False, depth=3)


class _HarnessMode:
    def __init__(self, g: Guards) -> None:
        self.g = g

    def __enter__(self) -> None:
        self.g._harness += 1

    def __exit__(self, *exc: object) -> None:
        self.g._harness -= 1


class _BannedFinder:
    """A meta-path finder refusing banned modules that student code (directly) asks for."""

    def __init__(self, g: Guards) -> None:
        self.g = g

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> None:
        g = self.g
        if not g.banned or g.privileged() or not g.banned_name(fullname):
            return None
        # The importer is the innermost frame outside importlib; a library importing its own
        # submodules is allowed, unless it is a lazy-loading __getattr__ the student triggered.
        f = sys._getframe(1)
        while f is not None and f.f_code.co_filename.startswith("<frozen"):
            f = f.f_back
        while f is not None and "importlib" in f.f_code.co_filename:
            f = f.f_back
        if f is None:
            return None
        student = g.is_student_file(f.f_code.co_filename)
        if not student and f.f_code.co_name == "__getattr__" and f.f_back is not None:
            student = g.is_student_file(f.f_back.f_code.co_filename)
        if student and not g.poison:
            g.refuse(fullname)
        return None


class BannedLibraryError(ImportError):
    """Raised when student code uses a banned library that was replaced by a stand-in."""


class _Poison:
    """Any name reached through a banned module: fails, in the student's code, when used."""

    def __init__(self, name: str) -> None:
        object.__setattr__(self, "_grader_name", name)

    def _fail(self, *_a: Any, **_k: Any) -> Any:
        raise BannedLibraryError(
            f"{object.__getattribute__(self, '_grader_name')} is a banned library in this "
            "assignment; the grader does not run it"
        )

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__") and attr.endswith("__"):
            raise AttributeError(attr)
        return _Poison(f"{object.__getattribute__(self, '_grader_name')}.{attr}")

    __call__ = __iter__ = __getitem__ = __len__ = __bool__ = _fail
    __add__ = __radd__ = __mul__ = __rmul__ = __sub__ = __rsub__ = __matmul__ = _fail
    __truediv__ = __float__ = __int__ = __array__ = _fail

    def __repr__(self) -> str:
        return f"<banned {object.__getattribute__(self, '_grader_name')}>"


class BannedModule(types.ModuleType):
    """A module stand-in for a banned import: importing works, using anything in it fails."""

    def __init__(self, name: str) -> None:
        super().__init__(name, "banned in this assignment: a stand-in that fails when used")

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__") and attr.endswith("__"):
            raise AttributeError(attr)
        return _Poison(f"{self.__name__}.{attr}")


def _within(path: str, root: str) -> bool:
    return path == root or path.startswith(root.rstrip("/") + "/")


def _short_args(args: tuple[Any, ...]) -> str:
    text = repr(args)
    return text if len(text) < 200 else text[:197] + "..."


class SimClock:
    """Student-visible clocks shifted so each callback starts at its frame's arrival time.

    One offset (seconds) is added to ``time.time``, ``time.monotonic`` and ``time.perf_counter``
    (and their ``_ns`` forms); it only ever grows, so the clocks never go backwards, and real
    time passes inside a callback. The worker keeps the real functions for its measurements.
    """

    def __init__(self) -> None:
        self.real_time = time.time
        self.real_time_ns = time.time_ns
        self.real_monotonic = time.monotonic
        self.real_monotonic_ns = time.monotonic_ns
        self.real_perf = time.perf_counter
        self.real_perf_ns = time.perf_counter_ns
        self.real_process_time = time.process_time
        self.start = self.real_monotonic()
        self.offset_ns = 0
        self.origin = 0.0  # simulated seconds at which the current task's first frame arrives

    def patch(self) -> None:
        """Replace the ``time`` module's clock functions."""
        c = self
        time.time = lambda: c.real_time() + c.offset_ns / 1e9
        time.time_ns = lambda: c.real_time_ns() + c.offset_ns
        time.monotonic = lambda: c.real_monotonic() + c.offset_ns / 1e9
        time.monotonic_ns = lambda: c.real_monotonic_ns() + c.offset_ns
        time.perf_counter = lambda: c.real_perf() + c.offset_ns / 1e9
        time.perf_counter_ns = lambda: c.real_perf_ns() + c.offset_ns

    def sim_elapsed(self) -> float:
        """Simulated seconds since the worker started."""
        return self.real_monotonic() - self.start + self.offset_ns / 1e9

    def begin_task(self) -> None:
        """Start a new task's timeline one second after the current simulated time."""
        self.origin = self.sim_elapsed() + 1.0

    def arrive(self, arrival: float) -> None:
        """Move the clocks so that now reads ``arrival`` seconds into the task (never back)."""
        target = self.origin + arrival
        want = int((target - (self.real_monotonic() - self.start)) * 1e9)
        if want > self.offset_ns:
            self.offset_ns = want


class Seeder:
    """Seeds ``random`` and numpy's legacy global state; makes unseeded ``default_rng`` fixed."""

    def __init__(self) -> None:
        import numpy as np

        self.np = np
        self.base = 0
        self.counter = 0
        self.orig_default_rng = np.random.default_rng
        seeder = self

        def default_rng(seed: Any = None) -> Any:
            if seed is None:
                seed = np.random.SeedSequence([seeder.base, seeder.counter])
                seeder.counter += 1
            return seeder.orig_default_rng(seed)

        np.random.default_rng = default_rng

    def seed(self, *parts: int) -> None:
        """Reseed everything from integers (e.g. job seed, task, frame)."""
        import random

        ss = self.np.random.SeedSequence([int(p) & 0xFFFFFFFF for p in parts])
        value = int(ss.generate_state(1)[0])
        random.seed(value)
        self.np.random.seed(value)
        self.base = value
        self.counter = 0
