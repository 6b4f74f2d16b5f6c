"""Worker side: import the student's module, build the node, time its calls, then feed and probe."""

from __future__ import annotations

import importlib
import inspect
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable
from typing import Any

from grader.sandbox.encode import ArrayStore, config_json
from grader.sandbox.feed import Feeder
from grader.sandbox.guards import Guards, Seeder, SimClock
from grader.sandbox.host import CallResult
from grader.sandbox.probing import Prober
from grader.sandbox.protocol import (
    MAX_LOGS_PER_FRAME,
    MAX_STR,
    own_speed_limit,
)

HOLD_POLL = 0.05  # seconds between looks at hold.flag while held
_sleep = time.sleep  # taken before student code can replace it


class CallbackTimeout(BaseException):
    """Raised by the worker's SIGALRM handler inside a student call that ran too long."""


class _SpinReached(BaseException):
    pass


class Driver:
    """Runs one worker attempt's share of the job and writes its events.

    Args:
        job: The parsed ``job.json``.
        resume: Where to start: ``{"task", "frame", "probe"}``.
        attempt: The worker attempt (0 for the first).
        guards: The installed guards.
        clock: The simulated clock.
        seeder: The seeder.
        store: Where arrays go.
        emit: Writes one event.
    """

    def __init__(self, job: dict[str, Any], resume: dict[str, int], attempt: int, guards: Guards,
                 clock: SimClock, seeder: Seeder, store: ArrayStore,
                 emit: Callable[[dict[str, Any]], None]) -> None:
        self.job = job
        self.resume = resume
        self.attempt = attempt
        self.g = guards
        self.clock = clock
        self.seeder = seeder
        self.store = store
        self.emit = emit
        self.limit = float(job["limits"]["callback_seconds"])
        floor = job["limits"].get("hang_floor_seconds")
        self.floor = None if floor is None else float(floor)
        # The wall seconds of the job's slowest frame that finished, this worker's and its
        # predecessors' (the runner says theirs in resume.json): a frame's calls are stopped
        # as the parent stops them (own_speed_limit).
        slowest = resume.get("slowest")
        self.slowest = None if slowest is None else float(slowest)
        self.armed_limit = self.limit  # the limit of the call running now
        self.module: Any = None
        self.node: Any = None
        self.harness: Any = None
        self._armed = False
        self.run_delay = 0.0  # runnable-but-not-running seconds of the last call (or -1)
        self.answered = False  # whether the node has published on any frame of this worker
        self.exit: Callable[[int], None] = os._exit  # the real one, set before the guards
        self.feeder = Feeder(self)
        self.prober = Prober(self)

    # -- timing ---------------------------------------------------------------------------
    def _on_alarm(self, signum: int, frame: Any) -> None:
        if self._armed:
            raise CallbackTimeout(f"did not finish within {self.armed_limit:g} s")

    def call_frame(self, fn: Callable[..., Any], *args: Any
                   ) -> CallResult:
        """Call a frame's callback or timer under the frame's limit (:func:`own_speed_limit`);
        returns what :meth:`call` does."""
        self.armed_limit = own_speed_limit(self.slowest, self.floor, self.limit)
        try:
            return self.call(fn, *args)
        finally:
            self.armed_limit = self.limit

    def call(self, fn: Callable[..., Any], *args: Any, **kwargs: Any
             ) -> CallResult:
        """Call student code under the per-call limit (``armed_limit``).

        The CPU seconds are the whole process's (every thread); ``self.run_delay`` is left
        holding the seconds the calling thread waited to be scheduled (another process had
        the CPU, or a cgroup quota held it back), or -1 when the kernel does not say.

        Returns:
            (ok, value, exception, wall seconds, cpu seconds), measured on the real clocks.
        """
        c = self.clock
        with self.g.harness():
            d0 = _run_delay()
        t0, p0 = c.real_perf(), c.real_process_time()
        self._armed = True
        with self.g.harness():
            # Re-raise every second after the first expiry, for code that swallows it once.
            signal.setitimer(signal.ITIMER_REAL, self.armed_limit, 1.0)
        try:
            value = fn(*args, **kwargs)
            ok, exc = True, None
        except BaseException as e:  # noqa: BLE001 - everything the student does is evidence
            value, ok, exc = None, False, e
        finally:
            self._armed = False
            with self.g.harness():
                signal.setitimer(signal.ITIMER_REAL, 0)
        wall, cpu = c.real_perf() - t0, c.real_process_time() - p0
        with self.g.harness():
            d1 = _run_delay()
        self.run_delay = d1 - d0 if d0 >= 0 and d1 >= 0 else -1.0
        return ok, value, exc, wall, cpu

    def wait_hold(self) -> None:
        """Wait, between two frames, while another grade of a batch is timed (the runner
        says so in ``hold.flag``): its CPU times are then taken beside no frame of this one."""
        fd = self.job.get("hold_fd")
        if fd is None:
            return
        with self.g.harness():
            try:
                if os.pread(fd, 1, 0) != b"1":
                    return
                self.emit({"ev": "held"})
                while os.pread(fd, 1, 0) == b"1":
                    _sleep(HOLD_POLL)
            except OSError:
                return

    # -- errors ---------------------------------------------------------------------------
    def error(self, exc: BaseException) -> dict[str, Any]:
        """A StudentError dict for ``exc`` (:func:`error_event`)."""
        return error_event(exc, self.g)

    def begin(self, phase: str, **kw: Any) -> None:
        if phase != "timer":
            self.store.reset()
        self.emit({"ev": "begin", "phase": phase, **kw})

    # -- import and construction -----------------------------------------------------------
    def import_module(self) -> bool:
        """Import the student's module; emits ``import``."""
        self.harness = harness_module(self.job)
        self.begin("import")
        name = self.job["module_name"]
        ok, mod, exc, wall, _ = self.call(importlib.import_module, name)
        note = ""
        if not ok and getattr(exc, "grader_banned", False):
            # A banned import at module level would cost every check; import again with
            # stand-ins that fail only where the library is used (the deduction is separate).
            self.g.poison = True
            for key in [k for k, m in sys.modules.items()
                        if self.g.is_student_file(getattr(m, "__file__", None) or "")]:
                del sys.modules[key]
            ok, mod, exc, wall2, _ = self.call(importlib.import_module, name)
            wall += wall2
            note = ("a banned library was imported at module level; the module was imported "
                    "again with stand-ins for it that fail where it is used")
        if ok:
            self.module = mod
        self.emit({"ev": "import", "ok": ok, "error": None if ok else self.error(exc),
                   "seconds": wall, "note": note})
        return ok

    def module_classes(self, mod: Any) -> list[type]:
        """The classes ``mod`` defines (not those it imports)."""
        return [v for v in vars(mod).values()
                if inspect.isclass(v) and getattr(v, "__module__", None) == mod.__name__]

    def _find_node_class(self) -> type | None:
        from rclpy.node import Node

        name = self.job.get("node_class")
        if name:
            cls = getattr(self.module, name, None)
            return cls if inspect.isclass(cls) else None
        found = [c for c in self.module_classes(self.module) if issubclass(c, Node)]
        return found[-1] if found else None

    def construct(self) -> bool:
        """Build the node (``rclpy.init()`` first); emits ``construct``."""
        import rclpy

        h = self.harness
        self.begin("construct")
        cls = self._find_node_class()
        with self.g.harness():
            h.set_time_ns(0)
            if cls is not None:  # a main() calls rclpy.init() itself
                try:
                    rclpy.init()
                except Exception:  # noqa: BLE001 - the module may have initialised it already
                    pass
        note = ""
        exc: BaseException | None = None
        if cls is not None:
            ok, node, exc, _, _ = self.call(cls)
            note = f"constructed {cls.__name__}()"
        elif self.job.get("node_class"):
            ok, node = False, None
            exc = AttributeError(f"module has no class {self.job['node_class']}")
        elif callable(getattr(self.module, "main", None)):
            ok, node, exc, note = self._construct_by_main()
        else:
            ok, node, exc = False, None, LookupError("no rclpy Node subclass and no main()")
        self._constructed(ok, node, exc, note)
        return self.node is not None

    def _constructed(self, ok: bool, node: Any, exc: BaseException | None, note: str) -> None:
        h = self.harness
        if ok and node is None and h.nodes:
            node = h.nodes[-1]
        self.node = node if ok else None
        ev: dict[str, Any] = {"ev": "construct", "ok": bool(ok and node is not None),
                              "error": None if ok else self.error(exc), "note": note,
                              "node_class": type(node).__name__ if node is not None else None}
        if ok and node is None:
            ev["error"] = {"kind": "exception", "message": "no node was constructed",
                           "traceback": []}
        pcls = self.prober.pipeline_object()
        ev["pipeline_class"] = type(pcls).__name__ if pcls is not None else (
            self.job.get("pipeline_class"))
        ev["config"] = self._config()
        if self.node is not None:
            ev.update(self._interfaces(self.node))
        self.drain_logs()
        h.drain()
        self.emit(ev)

    def run_rest(self) -> None:
        """Feed every frame task from the resume point, run the probes, emit ``done``."""
        tasks = self.job.get("frame_tasks", [])
        t0, f0 = int(self.resume.get("task", 0)), int(self.resume.get("frame", 0))
        for ti in range(t0, len(tasks)):
            self.feeder.run_task(ti, tasks[ti], f0 if ti == t0 else 0)
        p0 = int(self.resume.get("probe", 0)) if t0 >= len(tasks) else 0
        for pi in range(p0, len(self.job.get("probes", []))):
            self.prober.run(pi, self.job["probes"][pi])
        self.emit({"ev": "done"})

    def _construct_by_main(self) -> tuple[bool, Any, BaseException | None, str]:
        """A functional-style node: run ``main()``; its first spin runs the whole feed.

        The feed runs inside the student's ``spin`` (so a ``finally: destroy_node()`` has not
        happened yet) and the worker leaves from there; ``main()`` never gets control back.
        """
        h = self.harness

        def on_spin(once: bool) -> None:
            self._armed = False
            with self.g.harness():
                signal.setitimer(signal.ITIMER_REAL, 0)
            h.on_spin = None
            self._constructed(True, h.nodes[-1] if h.nodes else None, None,
                              "main() ran until it spun")
            self.run_rest()
            self.exit(0)

        h.on_spin = on_spin
        ok, _, exc, _, _ = self.call(self.module.main)
        h.on_spin = None
        if ok:
            return True, h.nodes[-1] if h.nodes else None, None, "main() returned without spinning"
        return False, None, exc, "main() raised"

    def _interfaces(self, node: Any) -> dict[str, Any]:
        h = self.harness
        subs = [{"topic": str(s.topic), "type": str(s.type_name), "depth": _int(s.depth)}
                for s in h.subscriptions(node)]
        pubs = [{"topic": str(p.topic), "type": str(p.type_name), "depth": _int(p.depth)}
                for p in h.publishers(node)]
        timers = [{"period": t.period_ns / 1e9} for t in h.timers(node)]
        return {"subscriptions": subs, "publishers": pubs, "timers": timers}

    def _config(self) -> dict[str, Any]:
        cands = []
        n = self.node
        if n is not None:
            cands += [getattr(n, "cfg", None), getattr(getattr(n, "pipeline", None), "cfg", None),
                      getattr(n, "config", None)]
        for c in cands:
            if c is not None and not isinstance(c, (int, float, str, bool)):
                ok, cfg, _, _, _ = self.call(config_json, c)
                if ok and cfg:
                    return cfg
        pc = getattr(self.module, "PipelineConfig", None) if self.module else None
        if inspect.isclass(pc):
            ok, obj, _, _, _ = self.call(pc)
            if ok:
                ok, cfg, _, _, _ = self.call(config_json, obj)
                if ok:
                    return cfg
        return {}

    # -- frames ---------------------------------------------------------------------------
    def drain_logs(self) -> list[str]:
        logs = self.harness.logs
        out = [f"[{lvl}] {text}"[:MAX_STR] for lvl, _, text in logs[:MAX_LOGS_PER_FRAME]]
        if len(logs) > MAX_LOGS_PER_FRAME:
            out.append(f"[grader] {len(logs) - MAX_LOGS_PER_FRAME} more log lines not kept")
        logs.clear()
        return out


def error_event(exc: BaseException, g: Guards) -> dict[str, Any]:
    """A StudentError dict: kind, one-line message, the student's frames only."""
    if isinstance(exc, CallbackTimeout):
        kind = "timeout"
    elif isinstance(exc, MemoryError):
        kind = "memory"
    elif isinstance(exc, SystemExit):
        kind = "exit"
    else:
        kind = "exception"
    try:
        text = str(exc)
    except Exception:  # noqa: BLE001 - a student __str__
        text = "<unprintable>"
    name = type(exc).__name__
    message = f"{name}: {text}" if text else name
    if kind == "timeout":
        message = f"timed out: the call {text}"
    message = " ".join(message.split())[:MAX_STR]
    frames = []
    for fs in traceback.extract_tb(exc.__traceback__):
        if g.is_student_file(fs.filename):
            frames.append({"file": g.relname(fs.filename), "line": fs.lineno,
                           "func": fs.name, "text": (fs.line or "")[:500]})
    if isinstance(exc, SyntaxError) and exc.filename and g.is_student_file(exc.filename):
        frames.append({"file": g.relname(exc.filename), "line": exc.lineno,
                       "func": "<module>", "text": (exc.text or "").strip()[:500]})
    frames = frames[-30:]
    last = frames[-1] if frames else {}
    return {"kind": kind, "message": message, "file": last.get("file"),
            "line": last.get("line"), "text": last.get("text"), "traceback": frames}


def harness_module(job: dict[str, Any]) -> Any:
    """The engine's driver interface: the stand-in's ``rclpy._harness`` or real rclpy's adapter."""
    if job.get("engine", "standin") == "rclpy":
        from grader.sandbox.engines import rclpy_real

        return rclpy_real
    import rclpy._harness

    return rclpy._harness


def _run_delay() -> float:
    """Seconds this thread has waited runnable for a CPU (``/proc/thread-self/schedstat``,
    which counts a cgroup quota's throttling too), or -1 when unreadable."""
    try:
        with open("/proc/thread-self/schedstat", "rb") as f:
            return int(f.read().split()[1]) / 1e9
    except (OSError, ValueError, IndexError):
        return -1.0


def _int(v: Any) -> int | None:
    try:
        return int(v)
    except Exception:  # noqa: BLE001
        return None
