"""The worker's events, read into the run's evidence: what it started, finished and published."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from grader.evidence import FrameRun, GuardEvent, ProbeResult, Publish, StudentError
from grader.sandbox.ledger import Ledger
from grader.sandbox.outputs import (
    Malformed,
    OutputReader,
    field_of,
    int_of,
    list_of,
    nonneg,
    opt_int,
    opt_text,
    plain_json,
    read_marker,
    text_of,
)
from grader.sandbox.protocol import SETUP_NOTES, loads_line, own_speed_limit

MAX_GUARDS = 1000
PHASES = {"import", "construct", "frame", "timer", "probe", "retry"}
FEEDING = ("frame", "timer", "retry")  # phases that feed a frame task's clouds


class Events:
    """Reads the worker's events, one line at a time, into the ledger and the evidence.

    Between lines it says what the worker is doing (``running``: the phase begun and not yet
    ended, when it began and its time limit) and how the attempt went (``done``, ``hung``,
    ``fatal``, ``exit_call``), which the watcher and the runner act on.
    """

    def __init__(self, ledger: Ledger, reader: OutputReader, on_held: Callable[[], None]) -> None:
        """Args:
            ledger: The run's items; frames and probes are recorded there and in its evidence.
            reader: Reads the values the events refer to (arrays, clouds, errors).
            on_held: Called when the worker says it waits, held between frames.
        """
        self.ledger = ledger
        self.job = ledger.job
        self.ev = ledger.ev
        self.reader = reader
        self.on_held = on_held
        self.limit = float(self.job.limits.callback_seconds)
        self.imports = 0
        self.constructs = 0
        self.last_begin: tuple[Any, ...] | None = None
        self.new_attempt()

    def new_attempt(self) -> None:
        """Forget what the last worker was doing: a new one starts."""
        self.running: dict[str, Any] | None = None
        self.exit_call: dict[str, Any] | None = None
        self.fatal: dict[str, Any] | None = None
        self.att_import = False
        self.seen_hello = False
        self.done = False
        self.hung = False  # a call of this worker ended as a hang (restart_after_hang)

    def feed(self, line: bytes, attempt: int) -> None:
        """Read one events line of worker ``attempt``; what is malformed becomes a guard."""
        if self.hung:
            return  # the run ends at the hang: nothing after it counts, in every grade alike
        try:
            ev = loads_line(line)
        except (ValueError, RecursionError):
            self.guard("malformed-output", "an events line is not JSON")
            return
        if not isinstance(ev, dict) or not isinstance(ev.get("ev"), str):
            self.guard("malformed-output", "an events line is not an event")
            return
        kind = ev["ev"]
        try:
            handler = getattr(self, f"_on_{kind}", None)
            if handler is None:
                self.guard("malformed-output", f"unknown event {kind[:40]!r}")
                return
            handler(ev, attempt)
        except Malformed as exc:
            self.guard("malformed-output", f"{kind[:40]} event: {exc}")

    def guard(self, what: str, detail: str, file: Any = None, line: Any = None,
              blocked: bool = True) -> None:
        """Record a guard event (at most :data:`MAX_GUARDS`)."""
        if len(self.ev.guards) < MAX_GUARDS:
            self.ev.guards.append(GuardEvent(what=what, detail=detail, file=file, line=line,
                                             blocked=blocked))

    # -- the attempt's course -------------------------------------------------------------
    def _on_hello(self, ev: dict[str, Any], attempt: int) -> None:
        self.seen_hello = True

    def _on_done(self, ev: dict[str, Any], attempt: int) -> None:
        self.done = True
        self.running = None

    def _on_held(self, ev: dict[str, Any], attempt: int) -> None:
        self.on_held()

    def _on_fatal(self, ev: dict[str, Any], attempt: int) -> None:
        self.fatal = {"message": text_of(ev.get("message")),
                      "student_ran": ev.get("student_ran") is True,
                      "traceback": text_of(ev.get("traceback"), 4000)}

    def _on_exit_call(self, ev: dict[str, Any], attempt: int) -> None:
        self.exit_call = {"code": opt_int(ev.get("code")), "file": opt_text(ev.get("file")),
                          "line": opt_int(ev.get("line"))}

    def _on_guard(self, ev: dict[str, Any], attempt: int) -> None:
        what = text_of(ev.get("what"), 64)
        if attempt > 0 and what in SETUP_NOTES:
            return  # the same notes again from a restarted worker
        self.guard(what, text_of(ev.get("detail"), 500), opt_text(ev.get("file"), 500),
                   opt_int(ev.get("line")), ev.get("blocked") is not False)

    def _on_begin(self, ev: dict[str, Any], attempt: int) -> None:
        phase = ev.get("phase")
        if phase not in PHASES:
            raise Malformed("bad phase")
        now = time.monotonic()
        r: dict[str, Any] = {"phase": phase, "t": now, "t0": now, "limit": self.limit}
        if phase in FEEDING:
            r["task_i"] = self._task_index(ev.get("task"))
            r["index"] = self._index(ev.get("index"), self.ledger.counts[r["task_i"]])
            if phase == "timer" and self.running and self.running.get("index") == r["index"]:
                r["t0"] = self.running["t0"]
            # Stopped as the worker's alarm stops it: by the frames finished before it.
            r["limit"] = own_speed_limit(self.ledger.slowest(),
                                         self.job.limits.hang_floor_seconds, self.limit)
        elif phase == "probe":
            r["index"] = self._index(ev.get("index"), len(self.job.probes))
        self.running = r
        self.last_begin = (phase if phase != "timer" else "frame", r.get("task_i"), r.get("index"))

    def _expect(self, key: tuple[Any, ...]) -> None:
        # A result counts only for the item the worker said it started (a restarted worker
        # re-announces); anything else is forged or garbled output.
        if self.last_begin != key:
            raise Malformed("result for an item that was not started")

    def _task_index(self, name: Any) -> int:
        for t, task in enumerate(self.job.frame_tasks):
            if task.name == name:
                return t
        raise Malformed("unknown task")

    def _index(self, v: Any, n: int) -> int:
        if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v < n:
            raise Malformed("index out of range")
        return v

    # -- the node -------------------------------------------------------------------------
    def _on_import(self, ev: dict[str, Any], attempt: int) -> None:
        self.att_import = True
        self.imports += 1
        self.running = None
        ok = ev.get("ok") is True
        if self.imports == 1:
            self.ev.imported = ok
            self.ev.import_error = None if ok else self.reader.error(ev.get("error"))

    def _on_construct(self, ev: dict[str, Any], attempt: int) -> None:
        self.constructs += 1
        self.running = None
        if self.constructs > 1:
            return
        ok = ev.get("ok") is True
        self.ev.constructed = ok
        self.ev.construct_error = None if ok else self.reader.error(ev.get("error"))
        self.ev.node_class = opt_text(ev.get("node_class"), 200)
        self.ev.pipeline_class = opt_text(ev.get("pipeline_class"), 200)
        cfg = ev.get("config")
        self.ev.config = plain_json(cfg) if isinstance(cfg, dict) else {}
        for key, dest in (("subscriptions", self.ev.subscriptions),
                          ("publishers", self.ev.publishers)):
            for s in list_of(ev.get(key))[:100]:
                if isinstance(s, dict):
                    dest.append({"topic": text_of(s.get("topic"), 300),
                                 "type": text_of(s.get("type"), 200),
                                 "depth": opt_int(s.get("depth"))})
        for t in list_of(ev.get("timers"))[:100]:
            if isinstance(t, dict):
                self.ev.timers.append({"period": nonneg(t.get("period"))})

    # -- frames and probes ----------------------------------------------------------------
    def _on_task(self, ev: dict[str, Any], attempt: int) -> None:
        t = self._task_index(ev.get("task"))
        problem = ev.get("problem")
        rec = self.ev.recordings[self.job.frame_tasks[t].name]
        if isinstance(problem, str) and problem and rec.stopped is None:
            rec.stopped = StudentError("exception", text_of(problem))

    def _on_retry(self, ev: dict[str, Any], attempt: int) -> None:
        t = self._task_index(ev.get("task"))
        i = self._index(ev.get("index"), self.ledger.counts[t])
        self._expect(("retry", t, i))
        self.running = None
        fr = self.ledger.frames.get((t, i))
        if fr is not None and fr.ok and not fr.answered:
            fr.answered_later = ev.get("answered") is True

    def _on_frame(self, ev: dict[str, Any], attempt: int) -> None:
        t = self._task_index(ev.get("task"))
        i = self._index(ev.get("index"), self.ledger.counts[t])
        self._expect(("frame", t, i))
        self.running = None
        fr = FrameRun(index=self.ledger.picks[t][i], stamp_ns=int_of(ev.get("stamp_ns")),
                      ok=ev.get("ok") is True, seconds=nonneg(ev.get("seconds")),
                      cpu_seconds=nonneg(ev.get("cpu_seconds")))
        self._frame_costs(fr, ev)
        if not fr.ok:
            fr.error = self.reader.error(ev.get("error"))
            self.hung = fr.error.kind == "timeout" and not self.job.limits.restart_after_hang
        self._frame_output(fr, ev)
        self.ledger.frames[(t, i)] = fr
        self.ledger.progress(t)

    def _frame_costs(self, fr: FrameRun, ev: dict[str, Any]) -> None:
        delay = ev.get("run_delay")
        if isinstance(delay, (int, float)) and not isinstance(delay, bool) and delay >= 0:
            fr.run_delay = min(nonneg(delay), fr.seconds)
        ros = ev.get("ros_seconds")
        if isinstance(ros, dict):  # the stand-in's own timing: only words in the lag output
            fr.ros_seconds = {text_of(k, 40): min(nonneg(v), fr.seconds)
                              for k, v in list(ros.items())[:8]}
        checked = ev.get("ros_checked")
        if isinstance(checked, dict):  # charged at the rubric's rate by the lag check
            fr.checked = sum(max(0, int_of(v)) for v in list(checked.values())[:8])

    def _frame_output(self, fr: FrameRun, ev: dict[str, Any]) -> None:
        for c in list_of(ev.get("clouds"))[:100]:
            pc = self.reader.cloud(c)
            if pc is not None:
                fr.clouds.append(pc)
        for m in list_of(ev.get("markers"))[:5000]:
            md, problem = read_marker(m)
            if md is not None:
                fr.markers.append(md)
            else:
                fr.publishes.append(Publish(topic=text_of(field_of(m, "topic"), 300),
                                            type="visualization_msgs/msg/Marker",
                                            summary={"problem": problem}))
        for p in list_of(ev.get("publishes"))[:1000]:
            if isinstance(p, dict):
                summ = p.get("summary")
                fr.publishes.append(Publish(topic=text_of(p.get("topic"), 300),
                                            type=text_of(p.get("type"), 200),
                                            summary=plain_json(summ) if isinstance(summ, dict)
                                            else {}))
        fr.logs = [text_of(x) for x in list_of(ev.get("logs"))[:500]]

    def _on_probe(self, ev: dict[str, Any], attempt: int) -> None:
        i = self._index(ev.get("index"), len(self.job.probes))
        self._expect(("probe", None, i))
        self.running = None
        spec = self.job.probes[i]
        ok = ev.get("ok") is True
        res = ProbeResult(name=spec.name, method=text_of(ev.get("method"), 200), ok=ok,
                          seconds=nonneg(ev.get("seconds")), note=text_of(ev.get("note"), 500))
        if ok:
            try:
                res.value = self.reader.probe_value(ev.get("value"))
            except Malformed as exc:
                res.ok = False
                res.error = StudentError("exception", f"return value unreadable: {exc}")
        else:
            res.error = self.reader.error(ev.get("error"))
        self.ev.probes[spec.name] = res
        self.ledger.progress(None)
