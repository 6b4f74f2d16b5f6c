"""Worker side: import the student's module, build the node, feed frames, run probes."""

from __future__ import annotations

import importlib
import inspect
import json
import linecache
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from grader.sandbox.encode import ArrayStore, config_json, encode_published, encode_value
from grader.sandbox.guards import Guards, Seeder, SimClock
from grader.sandbox.protocol import (
    MAX_LOGS_PER_FRAME,
    MAX_PUBLISHES_PER_FRAME,
    MAX_STR,
    own_speed_limit,
)

DEFAULT_TOPIC = "/oakd/points"
HOLD_POLL = 0.05  # seconds between looks at hold.flag while held
_sleep = time.sleep  # taken before student code can replace it
MAX_TIMER_CALLS = 20  # per timer between two frames
# Simulated seconds between the end of a task and each retry of a frame the node answered with
# nothing: longer than any throttle a node would use at 0.5x, so a node that skipped the frame
# for time answers it now, and one that has nothing to say for this cloud stays silent.
RETRY_PAUSE = 30.0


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
        self._built: dict[str, tuple[Any, str]] = {}
        self.exit: Callable[[int], None] = os._exit  # the real one, set before the guards

    # -- timing ---------------------------------------------------------------------------
    def _on_alarm(self, signum: int, frame: Any) -> None:
        if self._armed:
            raise CallbackTimeout(f"did not finish within {self.armed_limit:g} s")

    def call_frame(self, fn: Callable[..., Any], *args: Any
                   ) -> tuple[bool, Any, BaseException | None, float, float]:
        """Call a frame's callback or timer under the frame's limit (:func:`own_speed_limit`);
        returns what :meth:`call` does."""
        self.armed_limit = own_speed_limit(self.slowest, self.floor, self.limit)
        try:
            return self.call(fn, *args)
        finally:
            self.armed_limit = self.limit

    def call(self, fn: Callable[..., Any], *args: Any, **kwargs: Any
             ) -> tuple[bool, Any, BaseException | None, float, float]:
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
            if self.g.is_student_file(fs.filename):
                frames.append({"file": self.g.relname(fs.filename), "line": fs.lineno,
                               "func": fs.name, "text": (fs.line or "")[:500]})
        if isinstance(exc, SyntaxError) and exc.filename and self.g.is_student_file(exc.filename):
            frames.append({"file": self.g.relname(exc.filename), "line": exc.lineno,
                           "func": "<module>", "text": (exc.text or "").strip()[:500]})
        frames = frames[-30:]
        last = frames[-1] if frames else {}
        return {"kind": kind, "message": message, "file": last.get("file"),
                "line": last.get("line"), "text": last.get("text"), "traceback": frames}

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

    def _module_classes(self, mod: Any) -> list[type]:
        return [v for v in vars(mod).values()
                if inspect.isclass(v) and getattr(v, "__module__", None) == mod.__name__]

    def _find_node_class(self) -> type | None:
        from rclpy.node import Node

        name = self.job.get("node_class")
        if name:
            cls = getattr(self.module, name, None)
            return cls if inspect.isclass(cls) else None
        found = [c for c in self._module_classes(self.module) if issubclass(c, Node)]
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
        pcls = self._pipeline_object()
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
            self.run_task(ti, tasks[ti], f0 if ti == t0 else 0)
        p0 = int(self.resume.get("probe", 0)) if t0 >= len(tasks) else 0
        for pi in range(p0, len(self.job.get("probes", []))):
            self.run_probe(pi, self.job["probes"][pi])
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

    def _pick_subscription(self) -> tuple[Any, str]:
        subs = [s for s in self.harness.subscriptions(self.node)
                if str(s.type_name).rsplit("/", 1)[-1] == "PointCloud2"]
        if not subs:
            return None, "the node has no PointCloud2 subscription"
        for s in subs:
            if str(s.topic).lstrip("/") == DEFAULT_TOPIC.lstrip("/"):
                return s, ""
        return subs[0], f"[grader] fed {DEFAULT_TOPIC} frames to the subscription on {subs[0].topic}"

    def _frame_list(self, task: dict[str, Any]) -> list[tuple[str, str]]:
        from grader.sandbox.protocol import frame_files

        folder = task["frames_dir"]
        with self.g.harness():
            files = [(str(p), str(p.with_suffix(".npy"))) for p in frame_files(Path(folder))]
        if task.get("max_frames") is not None:
            files = files[: int(task["max_frames"])]
        if task.get("frames") is not None:  # a sample: these frame positions only, in order
            files = [files[k] for k in task["frames"] if 0 <= k < len(files)]
        return files

    def _make_msg(self, head: dict[str, Any], npy: str) -> Any:
        from builtin_interfaces.msg import Time
        from sensor_msgs.msg import PointCloud2, PointField
        from std_msgs.msg import Header

        stamp = int(head["stamp_ns"])
        msg = PointCloud2()
        msg.header = Header(stamp=Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000),
                            frame_id=str(head["frame_id"]))
        msg.height, msg.width = int(head["height"]), int(head["width"])
        msg.fields = [PointField(name=str(f["name"]), offset=int(f["offset"]),
                                 datatype=int(f["datatype"]), count=int(f["count"]))
                      for f in head["fields"]]
        msg.is_bigendian = bool(head["is_bigendian"])
        msg.point_step, msg.row_step = int(head["point_step"]), int(head["row_step"])
        msg.is_dense = bool(head["is_dense"])
        buf = self.harness.load_uint8(npy)
        adopt = getattr(self.harness, "adopt_buffer", None)
        if adopt is not None:
            adopt(msg, "data", buf)
        else:
            msg._adopt_buffer("data", buf)
        return msg

    def run_task(self, ti: int, task: dict[str, Any], start: int) -> None:
        """Feed one frame task from frame ``start``; emits ``task``, ``begin`` and ``frame``."""
        frames = self._frame_list(task)
        sub, problem = ((None, "not run: the node could not be constructed") if self.node is None
                        else self._pick_subscription())
        self.emit({"ev": "task", "task": task["name"], "frames_total": len(frames),
                   "problem": problem if sub is None else None})
        if sub is None or not frames:
            return
        note = problem
        rate = float(task.get("rate") or 0.5)
        with self.g.harness():
            heads = []
            for j, _ in frames:
                with open(j, encoding="utf-8") as f:
                    heads.append(json.load(f))
        stamp0 = int(heads[0]["stamp_ns"])
        arrivals = [max(0.0, (int(h["stamp_ns"]) - stamp0) / 1e9 / rate) for h in heads]
        timers = self.harness.timers(self.node) if task.get("timers", True) else []
        next_due = {id(t): t.period_ns / 1e9 for t in timers if t.period_ns > 0}
        self.clock.begin_task()
        # Timers due before the resumed frame have already run in an earlier attempt.
        for t in timers:
            if id(t) in next_due and start > 0:
                per = t.period_ns / 1e9
                k = int(arrivals[start] // per) + 1
                next_due[id(t)] = k * per
        if start > 0:
            note = (note + "; " if note else "") + "[grader] fresh node after a worker restart"
        silent: list[int] = []  # frames the callback returned from without publishing
        for i in range(start, len(frames)):
            self.wait_hold()
            self.begin("frame", task=task["name"], index=i)
            head = heads[i]
            with self.g.harness():
                msg = self._make_msg(head, frames[i][1])
            self.seeder.seed(int(self.job["seed"]), ti, i)
            self.clock.arrive(arrivals[i])
            # The node's ROS clock is wall time under `ros2 bag play` (no --clock): it moves
            # with the arrivals, i.e. 1/rate faster than the stamps; anchored at the first stamp.
            self.harness.set_time_ns(stamp0 + int(arrivals[i] * 1e9))
            self.ros_costs()  # what came before this callback is not its own
            ok, _, exc, wall, cpu = self.call_frame(sub.callback, msg)
            delay = self.run_delay
            err = None if ok else self.error(exc)
            del msg
            # Timers that fall before the next frame's arrival run after this callback.
            horizon = arrivals[i + 1] if i + 1 < len(frames) else arrivals[i] + 1.0 / rate
            extra_logs = []
            for t in timers:
                if id(t) not in next_due:
                    continue
                per = t.period_ns / 1e9
                calls = 0
                while next_due[id(t)] < horizon and not getattr(t, "canceled", False):
                    due = next_due[id(t)]
                    next_due[id(t)] = due + per
                    if calls >= MAX_TIMER_CALLS:
                        continue
                    calls += 1
                    self.begin("timer", task=task["name"], index=i)
                    self.clock.arrive(due)
                    self.harness.set_time_ns(stamp0 + int(due * 1e9))
                    try:
                        t.last_fired_ns = self.harness.now_ns()
                    except Exception:  # noqa: BLE001 - a stand-in without the attribute
                        pass
                    tok, _, texc, tw, tc = self.call_frame(t.callback)
                    wall += tw
                    cpu += tc
                    known = delay >= 0 and self.run_delay >= 0
                    delay = delay + self.run_delay if known else -1.0
                    if not tok and err is None:
                        ok = False
                        err = self.error(texc)
                        err["message"] = f"in a timer callback: {err['message']}"[:MAX_STR]
                if calls >= MAX_TIMER_CALLS:
                    extra_logs.append(f"[grader] timer of {per:g} s fired {MAX_TIMER_CALLS} "
                                      "times before the next frame; further calls skipped")
            frame = {"ev": "frame", "task": task["name"], "index": i,
                     "stamp_ns": int(head["stamp_ns"]), "ok": ok, "seconds": wall,
                     "cpu_seconds": cpu, "run_delay": delay, "error": err, "clouds": [],
                     "markers": [], "publishes": []}
            frame["ros_seconds"], frame["ros_checked"] = self.ros_costs()
            self._collect(frame)
            logs = self.drain_logs() + extra_logs
            if note:
                logs.insert(0, note)
                note = ""
            frame["logs"] = logs
            if frame["clouds"] or frame["markers"] or frame["publishes"]:
                self.answered = True
            elif ok:
                silent.append(i)
            if ok:
                self.slowest = wall if self.slowest is None else max(self.slowest, wall)
            self.emit(frame)
        self.retry_silent(ti, task, frames, heads, silent, stamp0, arrivals[-1])

    def retry_silent(self, ti: int, task: dict[str, Any], frames: list[tuple[str, str]],
                     heads: list[dict[str, Any]], silent: list[int], stamp0: int,
                     last: float) -> None:
        """Feed again, after a long pause, each frame the callback returned from publishing
        nothing; emits ``begin`` (phase retry) and ``retry`` with whether it answered now.

        A node that skips clouds to keep up (it throttles on its clock) answers a cloud that
        comes long after the last one; one with nothing to say for this cloud does not. What a
        retry publishes is not kept: the frame is judged by its first feed only.
        """
        if not silent or not self.answered:  # a node that never answers is not asked twice
            return
        sub, _ = self._pick_subscription()
        for k, i in enumerate(silent):
            self.begin("retry", task=task["name"], index=i)
            with self.g.harness():
                msg = self._make_msg(heads[i], frames[i][1])
            due = last + RETRY_PAUSE * (k + 1)
            self.seeder.seed(int(self.job["seed"]), ti, i)
            self.clock.arrive(due)
            self.harness.set_time_ns(stamp0 + int(due * 1e9))
            ok, _, _, _, _ = self.call_frame(sub.callback, msg)
            del msg
            answered = bool(self.harness.drain())
            self.drain_logs()
            self.ros_costs()
            self.emit({"ev": "retry", "task": task["name"], "index": i, "ok": ok,
                       "answered": answered})

    def ros_costs(self) -> tuple[dict[str, float], dict[str, int]]:
        """Seconds the stand-in's setters, ``publish`` and ``point_cloud2`` took since the last
        call (``_ros_msg.SECONDS``), and the elements its setters checked for Humble's
        per-element loop (``_ros_msg.CHECKED``), both then cleared; the parent validates what
        comes back.

        Returns:
            ``(seconds, checked)``, by part; empty on real rclpy.
        """
        mod = sys.modules.get("_ros_msg")
        seconds: dict[str, float] = {}
        checked: dict[str, int] = {}
        try:
            with self.g.harness():
                for k, v in list(dict(mod.SECONDS).items())[:8] if mod else []:
                    seconds[str(k)[:40]] = float(v)
                for k, v in list(dict(getattr(mod, "CHECKED", {})).items())[:8] if mod else []:
                    checked[str(k)[:40]] = int(v)
                if mod:
                    mod.SECONDS.clear()
                    getattr(mod, "CHECKED", {}).clear()
        except Exception:  # noqa: BLE001 - the student's process may have replaced it
            return {}, {}
        return seconds, checked

    def _collect(self, frame: dict[str, Any]) -> None:
        pubs = self.harness.drain()
        with self.g.harness():
            for k, (topic, type_name, msg) in enumerate(pubs):
                if k >= MAX_PUBLISHES_PER_FRAME:
                    frame["publishes"].append({"topic": "", "type": "",
                                               "summary": {"dropped": len(pubs) - k}})
                    break
                try:
                    encode_published(str(topic), str(type_name), msg, self.store, frame)
                except Exception as exc:  # noqa: BLE001 - a message the student built oddly
                    frame["publishes"].append({"topic": str(topic), "type": str(type_name),
                                               "summary": {"problem": f"not encodable: {exc}"}})

    # -- probes ---------------------------------------------------------------------------
    def _pipeline_object(self) -> Any:
        n = self.node
        pname = self.job.get("pipeline_class")
        if n is not None:
            p = getattr(n, "pipeline", None)
            if p is not None and (not pname or type(p).__name__ == pname):
                return p
            if pname:
                for v in list(vars(n).values()) if hasattr(n, "__dict__") else []:
                    if type(v).__name__ == pname:
                        return v
            if p is not None:
                return p
        return None

    def _pipeline_module(self) -> Any:
        name = self.job.get("pipeline_module")
        if name and self.module is not None and name != self.module.__name__:
            ok, mod, _, _, _ = self.call(importlib.import_module, name)
            return mod if ok else None
        return self.module

    def _build_pipeline(self, methods: list[str]) -> tuple[Any, str]:
        mod = self._pipeline_module()
        if mod is None:
            return None, "no module"
        pname = self.job.get("pipeline_class")
        if pname:
            cands = [getattr(mod, pname, None)]
        else:
            classes = [c for c in self._module_classes(mod) if "config" not in c.__name__.lower()]
            named = [c for c in classes if "pipeline" in c.__name__.lower()]
            having = [c for c in classes if any(callable(getattr(c, m, None)) for m in methods)]
            cands = [c for c in named if c in having] or having or named
        cls = cands[0] if cands else None
        if not inspect.isclass(cls):
            return None, "no pipeline class"
        if cls.__name__ in self._built:
            return self._built[cls.__name__]
        cfgc = getattr(mod, "PipelineConfig", None) or getattr(self.module, "PipelineConfig", None)
        result: tuple[Any, str] = (None, f"{cls.__name__} could not be constructed")
        if inspect.isclass(cfgc):
            ok, cfg, _, _, _ = self.call(cfgc)
            if ok:
                ok, obj, _, _, _ = self.call(cls, cfg)
                if ok:
                    result = (obj, f"{cls.__name__}(PipelineConfig())")
        if result[0] is None:
            ok, obj, _, _, _ = self.call(cls)
            if ok:
                result = (obj, f"{cls.__name__}()")
        self._built[cls.__name__] = result
        return result

    def _targets(self, kind: str, methods: list[str]) -> list[tuple[Any, str]]:
        out: list[tuple[Any, str]] = []
        if kind == "pipeline":
            p = self._pipeline_object()
            if p is not None:
                out.append((p, "the node's pipeline"))
            else:
                built = self._build_pipeline(methods)
                if built[0] is not None:
                    out.append(built)
            if self.node is not None:
                out.append((self.node, "the node"))
            if self.module is not None:
                out.append((self.module, "module function"))
        elif kind == "node":
            if self.node is not None:
                out.append((self.node, "the node"))
        elif kind == "module":
            if self.module is not None:
                out.append((self.module, "module function"))
            pm = self._pipeline_module()
            if pm is not None and pm is not self.module:
                out.append((pm, "pipeline-module function"))
        if kind in ("module", "pipeline"):
            out += self._helper_targets([t for t, _ in out])
        return out

    def _helper_targets(self, seen: list[Any]) -> list[tuple[Any, str]]:
        """The sibling modules the node imports that define the skeleton's helpers."""
        out = []
        for name in self.job.get("helper_modules") or []:
            mod = sys.modules.get(name)
            if mod is None:
                ok, mod, _, _, _ = self.call(importlib.import_module, name)
                mod = mod if ok else None
            if mod is not None and all(mod is not s for s in seen):
                out.append((mod, f"module function of {name}"))
        return out


    def _decode_arg(self, v: Any) -> Any:
        if isinstance(v, dict):
            if "__npy__" in v:
                with self.g.harness():
                    path = os.path.join(self.job["jobdir"], "probes", os.path.basename(v["__npy__"]))
                    return np.load(path, allow_pickle=False)
            if "__array__" in v:  # a small array sent inline (protocol.encode_probe_args)
                return np.asarray(v["__array__"], dtype=np.dtype(str(v.get("dtype", "float64"))))
            if "__tuple__" in v:
                return tuple(self._decode_arg(x) for x in v["__tuple__"])
            return {k: self._decode_arg(x) for k, x in v.items()}
        if isinstance(v, list):
            return [self._decode_arg(x) for x in v]
        return v

    def run_probe(self, pi: int, spec: dict[str, Any]) -> None:
        """Run one probe; emits ``begin`` and ``probe``."""
        self.begin("probe", probe=spec["name"], index=pi)
        ev: dict[str, Any] = {"ev": "probe", "name": spec["name"], "index": pi, "method": "",
                              "ok": False, "value": None, "error": None, "seconds": 0.0,
                              "note": ""}
        fn, how = None, ""
        for target, where in self._targets(spec.get("target", "pipeline"), spec["methods"]):
            for m in spec["methods"]:
                cand = getattr(target, m, None) if not isinstance(target, type(sys)) else (
                    vars(target).get(m))
                if callable(cand):
                    fn, how, ev["method"] = cand, _where(target, cand, where), m
                    break
            if fn is not None:
                break
        if fn is None:
            ev["error"] = {"kind": "missing", "message": "none of "
                           f"{', '.join(spec['methods'])} found on the {spec.get('target')}",
                           "traceback": []}
            ev["note"] = "not called"
            self.emit(ev)
            return
        args = [self._decode_arg(a) for a in spec.get("args", [])]
        kwargs = {k: self._decode_arg(v) for k, v in spec.get("kwargs", {}).items()}
        self.seeder.seed(int(spec.get("seed", 0)))
        failures: list[BaseException] = []
        if spec.get("calls") is not None:
            # Many calls in one probe (e.g. 1,000 scalar rgb_to_hsv calls): one failed call
            # gives None in its place instead of failing the whole probe.
            calls = [[self._decode_arg(a) for a in c] for c in spec["calls"]]

            def many() -> list[Any]:
                out: list[Any] = []
                for c in calls:
                    try:
                        out.append(fn(*c, **kwargs))
                    except Exception as e:  # noqa: BLE001 - the student's error, recorded
                        failures.append(e)
                        out.append(None)
                return out

            ok, value, exc, wall, _ = self.call(many)
        else:
            ok, value, exc, wall, _ = self.call(fn, *args, **kwargs)
        ev["seconds"] = wall
        ev["note"] = f"called {ev['method']} on {how}"
        if failures:
            first = failures[0]
            ev["note"] += (f"; {len(failures)} of {len(spec['calls'])} calls raised, first: "
                           f"{type(first).__name__}: {str(first)[:200]}")
        if ok:
            eok, enc, eexc, _, _ = self.call(encode_value, value, self.store)
            if eok:
                ev["ok"], ev["value"] = True, enc
            else:
                ev["error"] = self.error(eexc)
                ev["error"]["message"] = f"return value not encodable: {ev['error']['message']}"
        else:
            ev["error"] = self.error(exc)
        self.drain_logs()
        self.harness.drain()
        self.emit(ev)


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


def source_line(filename: str, line: int) -> str:
    """The text of one source line (for faulthandler locations)."""
    return linecache.getline(filename, line).strip()


def _where(target: Any, fn: Any, where: str) -> str:
    """Where a probed function was found, naming its own module when another one imported it
    (``from .pipeline import rgb_to_hsv`` puts pipeline's function in the node's module)."""
    if not isinstance(target, type(sys)):
        return where
    own = getattr(fn, "__module__", None)  # a plain function's; a str or it is not believed
    if isinstance(own, str) and own and own != target.__name__:
        return f"module function of {own[:200]}, imported by {target.__name__}"
    return where
