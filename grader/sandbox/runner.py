"""Parent side of the sandbox: run a job's workers, one attempt after another, into evidence."""

from __future__ import annotations

import dataclasses
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from grader.evidence import ProbeResult, RunEvidence, StudentError
from grader.sandbox import SandboxError, engines
from grader.sandbox.blocklist import widen
from grader.sandbox.deaths import death_error
from grader.sandbox.events import FEEDING, Events
from grader.sandbox.ledger import Ledger, Resume
from grader.sandbox.outputs import OutputReader
from grader.sandbox.protocol import (  # noqa: F401 - FrameTask, Limits re-exported
    HANG_FACTOR,
    FrameTask,
    Limits,
    SandboxJob,
    encode_probe_args,
    job_to_json,
)
from grader.sandbox.sources import Sources
from grader.sandbox.watch import STDOUT_TAIL, Death, Watcher

__all__ = ["FrameTask", "Limits", "SandboxJob", "run_job"]

# Why the frames after a hang are not run when a hang ends the run (the timing run's).
HANG_ENDS_RUN = "not run: an earlier frame hung, and a hang ends the timing run"


def run_job(job: SandboxJob, *,
            progress: Callable[[str, int, int], None] | None = None) -> RunEvidence:
    """Run a submission in the sandboxed worker and return what it did.

    Args:
        job: The job.
        progress: Called as ``progress(task, done, total)`` after each frame (task = the
            frame task's name) and each probe (task = ``"probes"``).

    Returns:
        The validated evidence. Student failures (exceptions, time-outs, crashes, malformed
        output) are recorded in it, never raised.

    Raises:
        SandboxError: The job cannot be run (missing workspace or frames) or the grader's own
            side failed.
    """
    _check_job(job)
    job = _with_engine_binds(job)
    tmp = Path(tempfile.mkdtemp(prefix="grader-job-"))
    try:
        os.chmod(tmp, 0o755)  # the worker may run as nobody
        return _Run(job, tmp, progress).run()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _check_job(job: SandboxJob) -> None:
    ws = Path(job.workspace)
    if not ws.is_dir():
        raise SandboxError(f"{ws}: workspace is not a folder")
    if not (ws / job.module_file).is_file():
        raise SandboxError(f"{ws / job.module_file}: module file missing")
    for t in job.frame_tasks:
        if not Path(t.frames_dir).is_dir():
            raise SandboxError(f"{t.frames_dir}: frame folder missing")
        if not t.rate > 0:
            raise SandboxError(f"frame task {t.name}: rate must be positive")
    try:
        engines.check_engine(job.engine)
    except engines.EngineError as exc:
        raise SandboxError(str(exc)) from exc
    names = [t.name for t in job.frame_tasks]
    if len(set(names)) != len(names):
        raise SandboxError("frame task names must be unique")


def _with_engine_binds(job: SandboxJob) -> SandboxJob:
    # Everything the engine reads inside the worker, in the one list the allowlist binds.
    extra = [p for p in engines.read_only_binds(job.engine) if p not in job.read_only_binds]
    return dataclasses.replace(job, read_only_binds=[*job.read_only_binds, *extra])


class _Run:
    """One job: the attempt loop, which decides after each worker's end what comes next."""

    def __init__(self, job: SandboxJob, jobdir: Path,
                 progress: Callable[[str, int, int], None] | None) -> None:
        self.job = job
        self.dir = jobdir
        self.out = jobdir / "out"
        self.ev = RunEvidence()
        self.ws = Path(job.workspace).resolve()
        self.roots = [Path(r).resolve() for r in job.import_roots] or [self.ws]
        self.sources = Sources(self.ws, self.roots)
        self.ledger = Ledger(job, self.ev, progress)
        self.events = Events(self.ledger, OutputReader(self.out, self.sources),
                             on_held=lambda: self.watcher.on_held())
        self.watcher = Watcher(job, jobdir, self.ledger, self.events)
        self.budget_restarts = 0  # restarts that moved on to the next task, not faults
        self.probe_try = False  # the probes' own try after the frames used up the restarts
        self.tails: list[str] = []

    # -- setup ----------------------------------------------------------------------------
    def _prepare(self) -> None:
        (self.out / "arrays").mkdir(parents=True)
        (self.dir / "probes").mkdir()
        (self.dir / "scratch").mkdir()
        for d in (self.out, self.out / "arrays", self.dir / "probes", self.dir / "scratch"):
            os.chmod(d, 0o755)
        encoded = []
        for k, p in enumerate(self.job.probes):
            try:
                encoded.append(encode_probe_args(p, self.dir / "probes", f"p{k}"))
            except ValueError as exc:
                raise SandboxError(f"probe {p.name}: {exc}") from exc
        for f in (self.dir / "probes").iterdir():
            os.chmod(f, 0o644)
        # The blocklist (the only view without root) also covers what the job does not name:
        # the targets of links in --bags, the autograder's and the grader's own folders, the
        # cache. With the allowlist root, the guards still refuse these by name.
        keep = [self.ws, *self.roots, *(Path(t.frames_dir) for t in self.job.frame_tasks),
                *self.job.read_only_binds]
        job = dataclasses.replace(self.job, forbidden_paths=widen(self.job.forbidden_paths, keep))
        (self.dir / "job.json").write_text(job_to_json(job, encoded, self.dir / "scratch"), "utf-8")
        flag = self.dir / "hold.flag"
        flag.write_bytes(b"0")
        os.chmod(flag, 0o644)

    # -- the attempt loop -----------------------------------------------------------------
    def run(self) -> RunEvidence:
        self._prepare()
        start = time.monotonic()
        self.watcher.begin(start)
        resume: Resume | None = {"task": 0, "frame": 0, "probe": 0}
        attempt = 0
        while resume is not None:
            death = self.watcher.attempt(attempt, resume)
            self.tails.append(death.output)
            resume, attempt = self._after(death, attempt)
        self.ledger.finish()
        self.ev.wall_seconds = time.monotonic() - start
        tail = "\n--- worker restarted ---\n".join(self.tails)
        if len(tail) > STDOUT_TAIL:
            tail = "[earlier output not kept]\n" + tail[-STDOUT_TAIL:]
        self.ev.stdout_tail = tail
        return self.ev

    def _after(self, death: Death, attempt: int) -> tuple[Resume | None, int]:
        """What comes after worker ``attempt`` ended: where the next one resumes (None: the
        run is over) and its number."""
        ev, ledger = self.events, self.ledger
        if ev.hung:
            # The worker stopped the hang itself (the frame is charged): the run ends there.
            ledger.not_run(ledger.first_open(), HANG_ENDS_RUN)
            return None, attempt
        if ev.fatal is not None and not ev.fatal.get("student_ran"):
            raise SandboxError(f"the worker failed before student code ran: "
                               f"{ev.fatal.get('message')}\n{ev.fatal.get('traceback')}"
                               f"\n{self.tails[-1][-2000:]}")
        if ev.done:
            return None, attempt
        if not ev.seen_hello and death.reason is None:
            raise SandboxError(f"the worker did not start (exit {death.rc}):\n"
                               f"{self.tails[-1][-2000:]}")
        if death.reason in ("submission", "task-budget") and self._in_frames():
            return self._after_budget(death, attempt)
        err = death_error(death, ev, self.sources, self.out / f"fault.{attempt}.txt",
                          self.job.limits.submission_seconds)
        nxt = self._charge(err)
        if nxt is None:
            return None, attempt
        if death.reason == "submission":
            self.ev.stopped = err
            ledger.not_run(nxt, f"not run: {err.message}")
            return None, attempt
        if death.reason == "timeout" and not self.job.limits.restart_after_hang:
            ledger.not_run(nxt, HANG_ENDS_RUN)
            return None, attempt
        if attempt - self.budget_restarts >= int(self.job.limits.max_restarts):
            return self._after_last_restart(err, nxt, attempt)
        attempt += 1
        self.ev.restarts = attempt - self.budget_restarts
        return nxt, attempt

    def _after_budget(self, death: Death, attempt: int) -> tuple[Resume | None, int]:
        # The budget, not the node, ended these frames: not run, not charged. The planner's
        # sample was too big for the node's speed on them.
        nxt = self._cut_by_budget(whole=death.reason == "submission")
        if nxt is None:
            return None, attempt
        if death.reason == "submission":
            err = StudentError("timeout", f"the whole run exceeded "
                                          f"{self.job.limits.submission_seconds:g} s")
            self.ev.stopped = err
            self.ledger.not_run(nxt, f"not run: {err.message}")
            return None, attempt
        self.budget_restarts += 1
        return nxt, attempt + 1

    def _after_last_restart(self, err: StudentError, nxt: Resume,
                            attempt: int) -> tuple[Resume | None, int]:
        why = (f"not run: the worker died {attempt + 1} times "
               f"(limit {self.job.limits.max_restarts} restarts); last: {err.message}")
        probes = self.ledger.probes_left()
        if nxt["task"] < len(self.ledger.counts) and probes is not None and not self.probe_try:
            # The frames used up the restarts; the pipeline's methods need no frame and get one
            # try of their own, so a node that hangs on every frame (or in a timer) still has
            # its methods graded (tests/corpus broken/loop_timer).
            self.ledger.not_run(nxt, why, frames_only=True)
            self.probe_try = True
            attempt += 1
            self.ev.restarts = attempt - self.budget_restarts
            return probes, attempt
        self.ledger.not_run(nxt, why)
        return None, attempt

    # -- what the death costs -------------------------------------------------------------
    def _in_frames(self) -> bool:
        """Whether the worker died feeding frames (the node up), not importing or probing."""
        r = self.events.running
        if r is not None:
            return r["phase"] in FEEDING
        nxt = self.ledger.first_open()
        return (self.events.att_import and self.events.constructs > 0 and nxt is not None
                and nxt["task"] < len(self.ledger.counts))

    def _cut_by_budget(self, whole: bool) -> Resume | None:
        """Mark frames not run for want of time as cut (the running task's, or every task's
        when ``whole``); return where to resume."""
        r = self.events.running
        first = self.ledger.first_open()
        t0 = r["task_i"] if r is not None else (first["task"] if first else len(self.ledger.counts))
        if r is not None and (t0, r["index"]) not in self.ledger.frames:
            planned = self.job.frame_tasks[t0].expected_seconds
            hang = None if planned is None else HANG_FACTOR * planned
            took = time.monotonic() - r["t0"]
            if hang is not None and took > hang:
                # Far slower than the node is: a hang the hang detector had not reached yet.
                err = StudentError("timeout", f"the frame ran {took:.0f} s, more than {hang:.0f} "
                                              "s (far slower than the node on the timing frames) "
                                              "before the time budget stopped it")
                self.ledger.frame_failed(t0, r["index"], took, err)
        self.ledger.cut_tasks(t0, whole)
        self.events.running = None
        return self.ledger.first_open()

    def _charge(self, err: StudentError) -> Resume | None:
        """Record the death on what was running; return where to resume (None: stop)."""
        ev, ledger = self.events, self.ledger
        r = ev.running
        phase = r["phase"] if r else None
        if not ev.att_import or phase == "construct":
            # Import and construction would fail the same way again: no restart.
            if not ev.att_import and ev.imports == 0:
                self.ev.imported = False
                self.ev.import_error = err
                why = f"not run: the import failed ({err.message})"
            elif phase == "construct" and ev.constructs == 0:
                self.ev.constructed = False
                self.ev.construct_error = err
                why = f"not run: the node's construction failed ({err.message})"
            else:
                why = f"not run: the restarted worker failed to start the node ({err.message})"
            ledger.not_run(ledger.first_open(), why)
            return None
        if phase == "retry":
            pass  # the frame keeps its first feed's result: published nothing
        elif phase in ("frame", "timer"):
            t, i = r["task_i"], r["index"]
            ledger.frame_failed(t, i, time.monotonic() - r["t0"], err)
            ledger.progress(t)
        elif phase == "probe":
            spec = self.job.probes[r["index"]]
            self.ev.probes[spec.name] = ProbeResult(name=spec.name, method="", ok=False,
                                                    error=err, note="the worker died")
        ev.running = None
        return ledger.first_open()
