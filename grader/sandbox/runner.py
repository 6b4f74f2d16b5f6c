"""Parent side of the sandbox: start the worker, watch it, restart it, build the evidence."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from grader import spill
from grader.evidence import (
    FrameRun,
    GuardEvent,
    MarkerData,
    ObjectValue,
    ProbeResult,
    Publish,
    PublishedCloud,
    RecordingRun,
    RunEvidence,
    StudentError,
)
from grader.recordings import RecordingError
from grader.recordings.cloud import decode_cloud
from grader.recordings.model import CloudMessage, Field
from grader.sandbox import SandboxError, engines
from grader.sandbox.blocklist import widen
from grader.sandbox.hold import Hold
from grader.sandbox.protocol import (  # noqa: F401 - FrameTask, Limits re-exported
    HANG_FACTOR,
    MAX_ARRAY_BYTES,
    MAX_CLOUD_BYTES,
    MAX_DEPTH,
    MAX_EVENT_LINE,
    MAX_ITEMS,
    MAX_STR,
    SETUP_NOTES,
    FrameTask,
    Limits,
    SandboxJob,
    encode_probe_args,
    frame_files,
    job_to_json,
    loads_line,
    own_speed_limit,
)

__all__ = ["FrameTask", "Limits", "SandboxJob", "run_job"]

STDOUT_TAIL = 64 * 1024
MAX_GUARDS = 1000
POLL = 0.02
_KINDS = {"exception", "timeout", "memory", "crash", "exit", "killed", "missing", "not-run"}
_ARRAY_NAME = re.compile(r"^arrays/a\d{1,3}_\d{5,8}\.npy$")
_FAULT_LINE = re.compile(r'^\s*File "(.+)", line (\d+) in (.+)$')
_PHASES = {"import", "construct", "frame", "timer", "probe", "retry"}
_FEEDING = ("frame", "timer", "retry")  # phases that feed a frame task's clouds
# Why the frames after a hang are not run when a hang ends the run (the timing run's).
HANG_ENDS_RUN = "not run: an earlier frame hung, and a hang ends the timing run"


def _with_grace(limit: float) -> float:
    """When the parent kills a call whose limit is ``limit``: the worker's own alarm had its
    chance (it re-raises every second, for code that swallows it once)."""
    return limit + max(3.0, 0.25 * limit)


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


def _env(home: Path, ros: str = "humble") -> dict[str, str]:
    env = {
        "ROS_DISTRO": ros,  # as a sourced ROS sets it; the stand-in's setters follow it
        "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
        "LANG": "C.UTF-8",
        "HOME": str(home),
        "PYTHONHASHSEED": "0",
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
    }
    for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"):
        if k in os.environ:
            env[k] = os.environ[k]
    return env


def _command(jobdir: Path) -> list[str]:
    # Not -I: it implies -E, which ignores PYTHONHASHSEED. The environment is scrubbed instead,
    # -s drops the user site, and the worker starts in the job folder (not the submission),
    # removes it from sys.path and only then changes into the workspace.
    flags = ["-s"] + (["-P"] if sys.version_info >= (3, 11) else [])
    return [sys.executable, *flags, "-m", "grader.sandbox.worker", str(jobdir)]


class _Tail:
    """Drains a pipe in a thread, keeping only the last bytes."""

    def __init__(self, stream: Any) -> None:
        self.buf = bytearray()
        self.total = 0
        self.thread = threading.Thread(target=self._pump, args=(stream,), daemon=True)
        self.thread.start()

    def _pump(self, stream: Any) -> None:
        while True:
            chunk = stream.read1(65536) if hasattr(stream, "read1") else stream.read(65536)
            if not chunk:
                break
            self.total += len(chunk)
            self.buf += chunk
            if len(self.buf) > 2 * STDOUT_TAIL:
                del self.buf[:-STDOUT_TAIL]
        stream.close()

    def text(self) -> str:
        self.thread.join(timeout=5)
        data = bytes(self.buf[-STDOUT_TAIL:])
        head = f"[{self.total - len(data)} earlier bytes not kept]\n" if self.total > len(data) else ""
        return head + data.decode("utf-8", errors="replace")


class _Run:
    def __init__(self, job: SandboxJob, jobdir: Path,
                 progress: Callable[[str, int, int], None] | None):
        self.job = job
        self.dir = jobdir
        self.out = jobdir / "out"
        self.progress = progress
        self.ev = RunEvidence()
        self.ws = Path(job.workspace).resolve()
        self.roots = [Path(r).resolve() for r in job.import_roots] or [self.ws]
        self.counts = []
        # Per task, the original position of each frame fed (a sample feeds some of them).
        self.picks: list[list[int]] = []
        for t in job.frame_tasks:
            n = len(frame_files(Path(t.frames_dir)))
            n = n if t.max_frames is None else min(n, int(t.max_frames))
            pick = list(range(n)) if t.frames is None else [k for k in t.frames if 0 <= k < n]
            self.picks.append(pick)
            self.counts.append(len(pick))
        for t, n in zip(job.frame_tasks, self.counts):
            self.ev.recordings[t.name] = RecordingRun(name=t.name, frames_total=n)
        self.frames: dict[tuple[int, int], FrameRun] = {}
        self.cut: set[tuple[int, int]] = set()  # (task, i) not run: the time budget ran out
        self.budget_restarts = 0  # restarts that moved on to the next task, not faults
        self.running: dict[str, Any] | None = None
        self.exit_call: dict[str, Any] | None = None
        self.fatal: dict[str, Any] | None = None
        self.seen_hello = False
        self.done = False
        self.imports = 0
        self.constructs = 0
        self.tails: list[str] = []
        self.limit = float(job.limits.callback_seconds)
        self.hung = False  # a call of this worker ended as a hang (restart_after_hang)
        # A batch's hold (grader.sandbox.hold): None outside a batch.
        self.hold = Hold.from_env()
        self.held_since: float | None = None
        self.worker_held = False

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
        start = self.start = time.monotonic()
        self.deadline = start + float(self.job.limits.submission_seconds)
        resume = {"task": 0, "frame": 0, "probe": 0}
        attempt = 0
        probe_try = False
        while True:
            self._attempt(attempt, resume)
            if self.hung:
                # The worker stopped the hang itself (the frame is charged): the run ends there.
                self._not_run(self._first_open(), HANG_ENDS_RUN)
                break
            if self.fatal is not None and not self.fatal.get("student_ran"):
                raise SandboxError(f"the worker failed before student code ran: "
                                   f"{self.fatal.get('message')}\n{self.fatal.get('traceback')}"
                                   f"\n{self.tails[-1][-2000:]}")
            if self.done:
                break
            if not self.seen_hello and self.death[0] is None:
                raise SandboxError(f"the worker did not start (exit {self.death[1]}):\n"
                                   f"{self.tails[-1][-2000:]}")
            if self.death[0] in ("submission", "task-budget") and self._in_frames():
                # The budget, not the node, ended these frames: not run, not charged. The
                # planner's sample was too big for the node's speed on them.
                nxt = self._cut_by_budget(whole=self.death[0] == "submission")
                if nxt is None:
                    break
                if self.death[0] == "submission":
                    err = StudentError("timeout", f"the whole run exceeded "
                                                  f"{self.job.limits.submission_seconds:g} s")
                    self.ev.stopped = err
                    self._not_run(nxt, f"not run: {err.message}")
                    break
                attempt += 1
                self.budget_restarts += 1
                resume = nxt
                continue
            err = self._death_error(attempt)
            nxt = self._charge(err)
            if nxt is None:
                break
            if self.death[0] == "submission":
                self.ev.stopped = err
                self._not_run(nxt, f"not run: {err.message}")
                break
            if self.death[0] == "timeout" and not self.job.limits.restart_after_hang:
                self._not_run(nxt, HANG_ENDS_RUN)
                break
            if attempt - self.budget_restarts >= int(self.job.limits.max_restarts):
                why = (f"not run: the worker died {attempt + 1} times "
                       f"(limit {self.job.limits.max_restarts} restarts); last: {err.message}")
                probes = self._probes_left()
                if nxt["task"] < len(self.counts) and probes is not None and not probe_try:
                    # The frames used up the restarts; the pipeline's methods need no frame and
                    # get one try of their own, so a node that hangs on every frame (or in a
                    # timer) still has its methods graded (tests/corpus broken/loop_timer).
                    self._not_run(nxt, why, frames_only=True)
                    probe_try = True
                    attempt += 1
                    self.ev.restarts = attempt - self.budget_restarts
                    resume = probes
                    continue
                self._not_run(nxt, why)
                break
            attempt += 1
            self.ev.restarts = attempt - self.budget_restarts
            resume = nxt
        self._finish()
        self.ev.wall_seconds = time.monotonic() - start
        tail = "\n--- worker restarted ---\n".join(self.tails)
        if len(tail) > STDOUT_TAIL:
            tail = "[earlier output not kept]\n" + tail[-STDOUT_TAIL:]
        self.ev.stdout_tail = tail
        return self.ev

    def _attempt(self, attempt: int, resume: dict[str, int]) -> None:
        (self.dir / "resume.json").write_text(
            json.dumps({**resume, "attempt": attempt, "slowest": self._slowest()}), "utf-8")
        events = self.out / "events.jsonl"
        self.running = None
        self.exit_call = None
        self.fatal = None
        self.att_import = False
        self.seen_hello = False
        self.done = False
        self.hung = False
        self.death: tuple[str | None, int | None] = (None, None)
        proc = subprocess.Popen(
            _command(self.dir), cwd=self.dir,
            env={**_env(self.dir, self.job.ros_distro),
                 **engines.worker_env(self.job.engine, self.job.ros_distro, str(self.dir))},
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        tail = _Tail(proc.stdout)
        reader = _LineReader(events)
        reason = None
        done_at = None
        if self.hold is not None:
            self.hold.working(True)
        try:
            while True:
                for line in reader.lines():
                    self._event(line, attempt)
                rc = proc.poll()
                if rc is not None:
                    break
                now = time.monotonic()
                held = self._hold_tick(now)
                if self.done and done_at is None:
                    done_at = now
                if self.hung:
                    reason = "hang"
                elif done_at is not None and now - done_at > 5.0:
                    reason = "hung-exit"
                elif self.running and now - self.running["t"] > _with_grace(self.running["limit"]):
                    reason = "timeout"
                elif held:
                    pass  # waiting between frames for another grade's timing: not its time
                elif now > self.deadline:
                    reason = "submission"
                elif self._task_overrun(now):
                    reason = "task-budget"
                if reason:
                    self._kill(proc, dump=reason not in ("hung-exit", "task-budget", "hang"))
                    break
                time.sleep(POLL)
            rc = proc.wait()
        finally:
            self._hold_tick(time.monotonic(), end=True)
            if self.hold is not None:
                self.hold.working(False)
            if proc.poll() is None:
                self._kill(proc, dump=False)
                proc.wait()
            # Whatever the worker started and left in its process group dies with it, however
            # the worker ended (a normal exit too).
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        for line in reader.lines(final=True):
            self._event(line, attempt)
        reader.close()
        if events.exists():
            events.rename(self.out / f"events.{attempt}.jsonl")
        self.tails.append(tail.text())
        self.death = (reason, rc)

    def _hold_tick(self, now: float, end: bool = False) -> bool:
        """Hold the worker between frames while another grade of the batch is timed, and give
        back the time held to this job's budgets; whether the worker waits held now."""
        if self.hold is None:
            return False
        want = not end and self.hold.requested()
        if want and self.held_since is None:
            (self.dir / "hold.flag").write_bytes(b"1")
            self.held_since = now
        elif not want and self.held_since is not None:
            (self.dir / "hold.flag").write_bytes(b"0")
            if self.worker_held:
                waited = now - self.held_since
                self.deadline += waited
                self.start += waited
                self.ev.held_seconds += waited
            self.held_since = None
            self.worker_held = False
            self.hold.held(False)
        return self.worker_held and self.running is None

    def _on_held(self, ev: dict[str, Any], attempt: int) -> None:
        if self.held_since is None:
            return  # a stale flag read: released already
        # Said between frames (after the last frame's event): a "held" from inside a callback
        # leaves ``running`` set, and its limits stand.
        self.worker_held = True
        self.held_since = time.monotonic()  # from here it waits: the time given back
        self.hold.held(True)

    def _kill(self, proc: subprocess.Popen, dump: bool) -> None:
        try:
            if dump:  # faulthandler writes where the student's code is stuck
                os.killpg(proc.pid, signal.SIGUSR1)
                time.sleep(0.3)
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    # -- deaths ---------------------------------------------------------------------------
    def _death_error(self, attempt: int) -> StudentError:
        reason, rc = self.death
        where = self._fault_location(attempt)
        what = self.running["phase"] if self.running else "the run"
        if reason == "timeout":
            err = StudentError("timeout", f"{what} did not finish within "
                                          f"{self.running['limit']:g} s; the worker was killed")
        elif reason == "submission":
            err = StudentError("timeout", f"the whole run exceeded "
                                          f"{self.job.limits.submission_seconds:g} s")
        elif reason == "hung-exit":
            err = StudentError("killed", "the worker did not exit after finishing")
        elif self.fatal is not None:
            err = StudentError("crash", f"the worker failed after student code ran: "
                                        f"{_s(self.fatal.get('message'))}")
        elif rc is not None and rc < 0:
            sig = -rc
            name = _signame(sig)
            if sig == signal.SIGKILL:
                err = StudentError("memory", "the process was killed (SIGKILL; out of memory?)")
            elif sig == signal.SIGXCPU:
                err = StudentError("timeout", "the CPU-time limit was exceeded")
            elif sig == signal.SIGXFSZ:
                err = StudentError("crash", "the file-size limit was exceeded")
            else:
                err = StudentError("crash", f"the process crashed ({name})")
        else:
            err = StudentError("exit", f"the process exited with code {rc}")
            if self.exit_call is not None:
                ec = self.exit_call
                err.message = f"os._exit({ec.get('code')}) ended the process"
                where = (ec.get("file"), ec.get("line")) if ec.get("file") else where
        if where and where[0]:
            err.file, err.line = where[0], where[1]
            err.text = self._source(where[0], where[1])
            if reason in ("timeout", "submission"):
                self._at_loop(err)
        return err

    def _at_loop(self, err: StudentError) -> None:
        """Name the loop a hang was stopped in, not the line inside it: where a hang is
        interrupted is a matter of timing, the loop that never ends is not, so a regrade names
        the same line."""
        header = self._loop_header(err.file, err.line) if err.file else None
        if header is None:
            return
        err.line, err.text = header, self._source(err.file, header)
        err.message += " inside the loop that starts here"
        if err.traceback:
            err.traceback[-1] = {**err.traceback[-1], "line": header, "text": err.text or ""}

    def _loop_header(self, rel: str, line: int | None) -> int | None:
        """The first line of the innermost for/while loop of ``rel`` that holds ``line``."""
        import ast

        if not line:
            return None
        for r in [self.ws, *self.roots]:
            p = (r / rel).resolve()
            if p.is_file() and (p == r or r in p.parents):
                try:
                    tree = ast.parse(p.read_bytes())
                except (SyntaxError, ValueError, OSError):
                    return None
                best = None
                for node in ast.walk(tree):
                    if isinstance(node, (ast.For, ast.While, ast.AsyncFor)):
                        end = getattr(node, "end_lineno", None) or node.lineno
                        if node.lineno <= line <= end and (best is None or node.lineno > best):
                            best = node.lineno
                return best
        return None

    def _fault_location(self, attempt: int) -> tuple[str | None, int | None] | None:
        p = self.out / f"fault.{attempt}.txt"
        try:
            if p.stat().st_size > 1_000_000:
                return None
            text = p.read_text("utf-8", errors="replace")
        except OSError:
            return None
        for line in text.splitlines():
            m = _FAULT_LINE.match(line)
            if m:
                rel = self._rel(m.group(1))
                if rel:
                    return rel, int(m.group(2))
        return None

    def _rel(self, filename: str) -> str | None:
        try:
            real = Path(filename).resolve()
        except (OSError, ValueError):
            return None
        for r in [self.ws, *self.roots]:
            if real == r or r in real.parents:
                return str(real.relative_to(r))
        return None

    def _source(self, rel: str, line: int | None) -> str | None:
        if not line:
            return None
        for r in [self.ws, *self.roots]:
            p = (r / rel).resolve()
            if p.is_file() and (p == r or r in p.parents):
                try:
                    lines = p.read_text("utf-8", errors="replace").splitlines()
                except OSError:
                    return None
                return lines[line - 1].strip()[:500] if 0 < line <= len(lines) else None
        return None

    def _task_overrun(self, now: float) -> bool:
        """Whether the frame running is past its task's share of the time budget, or just
        began and cannot end within it (or the job's) at the node's speed: cut it now rather
        than spend the time on a frame that would be cut anyway."""
        r = self.running
        if not r or r["phase"] not in _FEEDING:
            return False
        task = self.job.frame_tasks[r["task_i"]]
        end = self.deadline if task.until_seconds is None else min(
            self.deadline, self.start + float(task.until_seconds))
        if now > end:
            return True
        if r["phase"] != "frame" or (r["task_i"], r["index"]) in self.frames:
            return False
        done = [f.seconds for f in self.frames.values() if f.ok]
        speed = min(done) if done else task.expected_seconds
        return speed is not None and r["t0"] + speed > end

    def _slowest(self) -> float | None:
        """The wall seconds of the job's slowest frame that finished, or None."""
        done = [f.seconds for f in self.frames.values() if f.ok]
        return max(done) if done else None

    def _in_frames(self) -> bool:
        """Whether the worker died feeding frames (the node up), not importing or probing."""
        r = self.running
        if r is not None:
            return r["phase"] in _FEEDING
        nxt = self._first_open()
        return self.att_import and self.constructs > 0 and nxt is not None and nxt["task"] < len(
            self.counts)

    def _cut_by_budget(self, whole: bool) -> dict[str, int] | None:
        """Mark frames not run for want of time as cut (the running task's, or every task's
        when ``whole``); return where to resume."""
        r = self.running
        first = self._first_open()
        t0 = r["task_i"] if r is not None else (first["task"] if first else len(self.counts))
        if r is not None and (t0, r["index"]) not in self.frames:
            planned = self.job.frame_tasks[t0].expected_seconds
            hang = None if planned is None else HANG_FACTOR * planned
            took = time.monotonic() - r["t0"]
            if hang is not None and took > hang:
                # Far slower than the node is: a hang the hang detector had not reached yet.
                err = StudentError("timeout", f"the frame ran {took:.0f} s, more than {hang:.0f} "
                                              "s (far slower than the node on the timing frames) "
                                              "before the time budget stopped it")
                self.frames[(t0, r["index"])] = FrameRun(
                    index=self.picks[t0][r["index"]], stamp_ns=self._stamp(t0, r["index"]),
                    ok=False, seconds=took, error=err)
        for t in range(t0, len(self.counts) if whole else t0 + 1):
            rec = self.ev.recordings[self.job.frame_tasks[t].name]
            for i in range(self.counts[t]):
                if (t, i) not in self.frames and (t, i) not in self.cut:
                    self.cut.add((t, i))
                    rec.cut.append(self.picks[t][i])
            self._progress(t)
        self.running = None
        return self._first_open()

    def _items(self) -> list[tuple[str, int, int]]:
        items = [("frame", t, i) for t, n in enumerate(self.counts) for i in range(n)]
        return items + [("probe", len(self.counts), p) for p in range(len(self.job.probes))]

    def _is_done(self, item: tuple[str, int, int]) -> bool:
        kind, t, i = item
        if kind == "frame":
            return (t, i) in self.frames or (t, i) in self.cut
        return self.job.probes[i].name in self.ev.probes

    def _charge(self, err: StudentError) -> dict[str, int] | None:
        """Record the death on what was running; return where to resume (None: stop)."""
        r = self.running
        phase = r["phase"] if r else None
        if not self.att_import or phase == "construct":
            # Import and construction would fail the same way again: no restart.
            if not self.att_import and self.imports == 0:
                self.ev.imported = False
                self.ev.import_error = err
                why = f"not run: the import failed ({err.message})"
            elif phase == "construct" and self.constructs == 0:
                self.ev.constructed = False
                self.ev.construct_error = err
                why = f"not run: the node's construction failed ({err.message})"
            else:
                why = f"not run: the restarted worker failed to start the node ({err.message})"
            self._not_run(self._first_open(), why)
            return None
        if phase == "retry":
            pass  # the frame keeps its first feed's result: published nothing
        elif phase in ("frame", "timer"):
            t, i = r["task_i"], r["index"]
            self.frames[(t, i)] = FrameRun(index=self.picks[t][i], stamp_ns=self._stamp(t, i),
                                           ok=False,
                                           seconds=time.monotonic() - r["t0"], error=err)
            self._progress(t)
        elif phase == "probe":
            spec = self.job.probes[r["index"]]
            self.ev.probes[spec.name] = ProbeResult(name=spec.name, method="", ok=False,
                                                    error=err, note="the worker died")
        self.running = None
        return self._first_open()

    def _stamp(self, t: int, i: int) -> int:
        """The recorded stamp of a frame, from the frame cache (the worker died on it)."""
        try:
            files = frame_files(Path(self.job.frame_tasks[t].frames_dir))
            doc = json.loads(files[self.picks[t][i]].read_text("utf-8"))
            return _int(doc.get("stamp_ns"))
        except (OSError, ValueError, IndexError, AttributeError):
            return 0

    def _first_open(self) -> dict[str, int] | None:
        for kind, t, i in self._items():
            if not self._is_done((kind, t, i)):
                return {"task": t, "frame": i if kind == "frame" else 0,
                        "probe": i if kind == "probe" else 0}
        return None

    def _probes_left(self) -> dict[str, int] | None:
        """Where to resume to run the probes not done yet, when none of them needs the node
        (that just kept dying); None otherwise."""
        left = [i for kind, t, i in self._items()
                if kind == "probe" and not self._is_done((kind, t, i))]
        if not left or any(self.job.probes[i].target == "node" for i in left):
            return None
        return {"task": len(self.counts), "frame": 0, "probe": left[0]}

    def _not_run(self, nxt: dict[str, int] | None, why: str, frames_only: bool = False) -> None:
        if nxt is None:
            return
        err = StudentError("not-run", why[:MAX_STR])
        for kind, t, i in self._items():
            if self._is_done((kind, t, i)) or (frames_only and kind != "frame"):
                continue
            if kind == "frame":
                rec = self.ev.recordings[self.job.frame_tasks[t].name]
                if rec.stopped is None:
                    rec.stopped = err
            else:
                name = self.job.probes[i].name
                self.ev.probes[name] = ProbeResult(name=name, method="", ok=False, error=err,
                                                   note="not run")

    def _finish(self) -> None:
        for t, task in enumerate(self.job.frame_tasks):
            rec = self.ev.recordings[task.name]
            rec.frames = [self.frames[(t, i)] for i in range(self.counts[t])
                          if (t, i) in self.frames]
            if len(rec.frames) + len(rec.cut) < rec.frames_total and rec.stopped is None:
                rec.stopped = StudentError("not-run", "not run: the node could not be fed")
        for spec in self.job.probes:
            if spec.name not in self.ev.probes:
                self.ev.probes[spec.name] = ProbeResult(
                    name=spec.name, method="", ok=False,
                    error=StudentError("not-run", "not run"), note="not run")

    def _progress(self, task: int | None) -> None:
        if self.progress is None:
            return
        if task is None:
            self.progress("probes", len(self.ev.probes), len(self.job.probes))
        else:
            done = sum(1 for (t, _) in self.frames if t == task)
            self.progress(self.job.frame_tasks[task].name, done, self.counts[task])

    # -- events ---------------------------------------------------------------------------
    def _event(self, line: bytes, attempt: int) -> None:
        if self.hung:
            return  # the run ends at the hang: nothing after it counts, in every grade alike
        try:
            ev = loads_line(line)
        except (ValueError, RecursionError):
            self._guard("malformed-output", "an events line is not JSON")
            return
        if not isinstance(ev, dict) or not isinstance(ev.get("ev"), str):
            self._guard("malformed-output", "an events line is not an event")
            return
        kind = ev["ev"]
        try:
            handler = getattr(self, f"_on_{kind}", None)
            if handler is None:
                self._guard("malformed-output", f"unknown event {kind[:40]!r}")
                return
            handler(ev, attempt)
        except _Bad as exc:
            self._guard("malformed-output", f"{kind[:40]} event: {exc}")

    def _guard(self, what: str, detail: str, file: Any = None, line: Any = None,
               blocked: bool = True) -> None:
        if len(self.ev.guards) < MAX_GUARDS:
            self.ev.guards.append(GuardEvent(what=what, detail=detail, file=file, line=line,
                                             blocked=blocked))

    def _on_hello(self, ev: dict[str, Any], attempt: int) -> None:
        self.seen_hello = True

    def _on_done(self, ev: dict[str, Any], attempt: int) -> None:
        self.done = True
        self.running = None

    def _on_fatal(self, ev: dict[str, Any], attempt: int) -> None:
        self.fatal = {"message": _s(ev.get("message")), "student_ran": ev.get("student_ran") is True,
                      "traceback": _s(ev.get("traceback"), 4000)}

    def _on_exit_call(self, ev: dict[str, Any], attempt: int) -> None:
        self.exit_call = {"code": _opt_int(ev.get("code")), "file": _opt_s(ev.get("file")),
                          "line": _opt_int(ev.get("line"))}

    def _on_guard(self, ev: dict[str, Any], attempt: int) -> None:
        what = _s(ev.get("what"), 64)
        if attempt > 0 and what in SETUP_NOTES:
            return  # the same notes again from a restarted worker
        self._guard(what, _s(ev.get("detail"), 500), _opt_s(ev.get("file"), 500),
                    _opt_int(ev.get("line")), ev.get("blocked") is not False)

    def _on_begin(self, ev: dict[str, Any], attempt: int) -> None:
        phase = ev.get("phase")
        if phase not in _PHASES:
            raise _Bad("bad phase")
        now = time.monotonic()
        r: dict[str, Any] = {"phase": phase, "t": now, "t0": now, "limit": self.limit}
        if phase in _FEEDING:
            r["task_i"] = self._task_index(ev.get("task"))
            r["index"] = self._index(ev.get("index"), self.counts[r["task_i"]])
            if phase == "timer" and self.running and self.running.get("index") == r["index"]:
                r["t0"] = self.running["t0"]
            # Stopped as the worker's alarm stops it: by the frames finished before it.
            r["limit"] = own_speed_limit(self._slowest(), self.job.limits.hang_floor_seconds,
                                         self.limit)
        elif phase == "probe":
            r["index"] = self._index(ev.get("index"), len(self.job.probes))
        self.running = r
        self.last_begin = (phase if phase != "timer" else "frame", r.get("task_i"), r.get("index"))

    def _on_retry(self, ev: dict[str, Any], attempt: int) -> None:
        t = self._task_index(ev.get("task"))
        i = self._index(ev.get("index"), self.counts[t])
        self._expect(("retry", t, i))
        self.running = None
        fr = self.frames.get((t, i))
        if fr is not None and fr.ok and not fr.answered:
            fr.answered_later = ev.get("answered") is True

    def _expect(self, key: tuple[Any, ...]) -> None:
        # A result counts only for the item the worker said it started (a restarted worker
        # re-announces); anything else is forged or garbled output.
        if getattr(self, "last_begin", None) != key:
            raise _Bad("result for an item that was not started")

    def _task_index(self, name: Any) -> int:
        for t, task in enumerate(self.job.frame_tasks):
            if task.name == name:
                return t
        raise _Bad("unknown task")

    def _index(self, v: Any, n: int) -> int:
        if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v < n:
            raise _Bad("index out of range")
        return v

    def _on_import(self, ev: dict[str, Any], attempt: int) -> None:
        self.att_import = True
        self.imports += 1
        self.running = None
        ok = ev.get("ok") is True
        if self.imports == 1:
            self.ev.imported = ok
            self.ev.import_error = None if ok else self._error(ev.get("error"))

    def _on_construct(self, ev: dict[str, Any], attempt: int) -> None:
        self.constructs += 1
        self.running = None
        if self.constructs > 1:
            return
        ok = ev.get("ok") is True
        self.ev.constructed = ok
        self.ev.construct_error = None if ok else self._error(ev.get("error"))
        self.ev.node_class = _opt_s(ev.get("node_class"), 200)
        self.ev.pipeline_class = _opt_s(ev.get("pipeline_class"), 200)
        cfg = ev.get("config")
        self.ev.config = _plain_json(cfg) if isinstance(cfg, dict) else {}
        for key, dest in (("subscriptions", self.ev.subscriptions),
                          ("publishers", self.ev.publishers)):
            for s in _list(ev.get(key))[:100]:
                if isinstance(s, dict):
                    dest.append({"topic": _s(s.get("topic"), 300), "type": _s(s.get("type"), 200),
                                 "depth": _opt_int(s.get("depth"))})
        for t in _list(ev.get("timers"))[:100]:
            if isinstance(t, dict):
                self.ev.timers.append({"period": _finite(t.get("period"))})

    def _on_task(self, ev: dict[str, Any], attempt: int) -> None:
        t = self._task_index(ev.get("task"))
        problem = ev.get("problem")
        rec = self.ev.recordings[self.job.frame_tasks[t].name]
        if isinstance(problem, str) and problem and rec.stopped is None:
            rec.stopped = StudentError("exception", _s(problem))

    def _on_frame(self, ev: dict[str, Any], attempt: int) -> None:
        t = self._task_index(ev.get("task"))
        i = self._index(ev.get("index"), self.counts[t])
        self._expect(("frame", t, i))
        self.running = None
        fr = FrameRun(index=self.picks[t][i], stamp_ns=_int(ev.get("stamp_ns")),
                      ok=ev.get("ok") is True, seconds=_finite(ev.get("seconds")),
                      cpu_seconds=_finite(ev.get("cpu_seconds")))
        delay = ev.get("run_delay")
        if isinstance(delay, (int, float)) and not isinstance(delay, bool) and delay >= 0:
            fr.run_delay = min(_finite(delay), fr.seconds)
        ros = ev.get("ros_seconds")
        if isinstance(ros, dict):  # the stand-in's own timing: only words in the lag output
            fr.ros_seconds = {_s(k, 40): min(_finite(v), fr.seconds)
                              for k, v in list(ros.items())[:8]}
        checked = ev.get("ros_checked")
        if isinstance(checked, dict):  # charged at the rubric's rate by the lag check
            fr.checked = sum(max(0, _int(v)) for v in list(checked.values())[:8])
        if not fr.ok:
            fr.error = self._error(ev.get("error"))
            self.hung = fr.error.kind == "timeout" and not self.job.limits.restart_after_hang
        for c in _list(ev.get("clouds"))[:100]:
            pc = self._cloud(c)
            if pc is not None:
                fr.clouds.append(pc)
        for m in _list(ev.get("markers"))[:5000]:
            md, problem = _marker(m)
            if md is not None:
                fr.markers.append(md)
            else:
                fr.publishes.append(Publish(topic=_s(_get(m, "topic"), 300),
                                            type="visualization_msgs/msg/Marker",
                                            summary={"problem": problem}))
        for p in _list(ev.get("publishes"))[:1000]:
            if isinstance(p, dict):
                summ = p.get("summary")
                fr.publishes.append(Publish(topic=_s(p.get("topic"), 300),
                                            type=_s(p.get("type"), 200),
                                            summary=_plain_json(summ) if isinstance(summ, dict)
                                            else {}))
        fr.logs = [_s(x) for x in _list(ev.get("logs"))[:500]]
        self.frames[(t, i)] = fr
        self._progress(t)

    def _on_probe(self, ev: dict[str, Any], attempt: int) -> None:
        i = self._index(ev.get("index"), len(self.job.probes))
        self._expect(("probe", None, i))
        self.running = None
        spec = self.job.probes[i]
        ok = ev.get("ok") is True
        res = ProbeResult(name=spec.name, method=_s(ev.get("method"), 200), ok=ok,
                          seconds=_finite(ev.get("seconds")), note=_s(ev.get("note"), 500))
        if ok:
            try:
                res.value = self._value(ev.get("value"), 0, [MAX_ITEMS])
            except _Bad as exc:
                res.ok = False
                res.error = StudentError("exception", f"return value unreadable: {exc}")
        else:
            res.error = self._error(ev.get("error"))
        self.ev.probes[spec.name] = res
        self._progress(None)

    # -- value validation -----------------------------------------------------------------
    def _error(self, e: Any) -> StudentError:
        if not isinstance(e, dict):
            return StudentError("exception", "failed (no error details)")
        kind = e.get("kind") if e.get("kind") in _KINDS else "exception"
        tb = []
        for f in _list(e.get("traceback"))[:30]:
            if isinstance(f, dict):
                tb.append({"file": _opt_s(f.get("file"), 500), "line": _opt_int(f.get("line")),
                           "func": _s(f.get("func"), 200), "text": _s(f.get("text"), 500)})
        err = StudentError(kind=kind, message=_s(e.get("message")) or "failed",
                           file=_opt_s(e.get("file"), 500), line=_opt_int(e.get("line")),
                           text=_opt_s(e.get("text"), 500), traceback=tb)
        if kind == "timeout":
            self._at_loop(err)
        return err

    def _array(self, ref: Any, cap: int) -> np.ndarray:
        if not isinstance(ref, str) or not _ARRAY_NAME.match(ref):
            raise _Bad("bad array reference")
        path = self.out / ref
        try:
            size = path.stat().st_size
        except OSError as exc:
            raise _Bad("array file missing") from exc
        if size > cap + 4096:
            raise _Bad("array file too large")
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            raise _Bad(f"array file unreadable: {exc}") from exc
        finally:
            # Read once: the disk holds only what the parent has not consumed yet.
            path.unlink(missing_ok=True)
        if not isinstance(arr, np.ndarray):
            raise _Bad("not an array")
        return arr

    def _cloud(self, c: Any) -> PublishedCloud | None:
        if not isinstance(c, dict):
            return None
        fields = []
        problem = _opt_s(c.get("problem"), 500)
        for f in _list(c.get("fields"))[:64]:
            if isinstance(f, dict):
                fields.append({"name": _s(f.get("name"), 64), "offset": _int(f.get("offset")),
                               "datatype": _int(f.get("datatype")), "count": _int(f.get("count"))})
        pc = PublishedCloud(topic=_s(c.get("topic"), 300), frame_id=_s(c.get("frame_id"), 300),
                            height=_int(c.get("height")), width=_int(c.get("width")),
                            point_step=_int(c.get("point_step")), row_step=_int(c.get("row_step")),
                            data_len=_int(c.get("data_len")), fields=fields, cloud=None,
                            problem=problem)
        if problem or "data" not in c:
            pc.problem = problem or "no data"
            return pc
        try:
            data = self._array(c["data"], MAX_CLOUD_BYTES)
        except _Bad as exc:
            pc.problem = str(exc)
            return pc
        if data.dtype != np.uint8 or data.ndim != 1 or data.size != pc.data_len:
            pc.problem = "data array does not match its header"
            return pc
        msg = CloudMessage(
            stamp_ns=_int(c.get("stamp_ns")), frame_id=pc.frame_id, height=pc.height,
            width=pc.width,
            fields=[Field(f["name"], f["offset"], f["datatype"], f["count"]) for f in fields],
            is_bigendian=c.get("is_bigendian") is True, point_step=pc.point_step,
            row_step=pc.row_step, data=data, is_dense=c.get("is_dense") is True)
        try:
            # Kept in the grade's spill files, not the heap: every frame's clouds are read
            # again by the checks and the report, long after this frame.
            pc.cloud = spill.keep(decode_cloud(msg))
        except RecordingError as exc:
            pc.problem = str(exc)[:MAX_STR]
        return pc

    def _value(self, v: Any, depth: int, budget: list[int]) -> Any:
        budget[0] -= 1
        if budget[0] < 0 or depth > MAX_DEPTH + 2:
            raise _Bad("value too large or too deep")
        if v is None or isinstance(v, (bool, int, float)):
            return v
        if isinstance(v, str):
            return v[: MAX_STR * 4]
        if isinstance(v, list):
            return [self._value(x, depth + 1, budget) for x in v]
        if not isinstance(v, dict):
            raise _Bad("unexpected value")
        if "__npy__" in v:
            arr = self._array(v["__npy__"], MAX_ARRAY_BYTES)
            shape = v.get("shape")
            if not isinstance(shape, list) or tuple(shape) != arr.shape:
                raise _Bad("array shape does not match")
            if str(arr.dtype) != v.get("dtype"):
                raise _Bad("array dtype does not match")
            return arr
        if "__tuple__" in v:
            return tuple(self._value(x, depth + 1, budget) for x in _list(v["__tuple__"]))
        if "__dict__" in v:
            out = {}
            for pair in _list(v["__dict__"]):
                if not isinstance(pair, list) or len(pair) != 2:
                    raise _Bad("bad dict entry")
                k = self._value(pair[0], depth + 1, budget)
                out[_hashable(k)] = self._value(pair[1], depth + 1, budget)
            return out
        if "__object__" in v:
            attrs = v.get("attrs")
            return ObjectValue(type=_s(v.get("__object__"), 200), repr=_s(v.get("repr")),
                               attrs={str(k)[:200]: self._value(x, depth + 1, budget)
                                      for k, x in attrs.items()} if isinstance(attrs, dict)
                               else {})
        return {str(k)[:200]: self._value(x, depth + 1, budget) for k, x in v.items()}


class _Bad(Exception):
    """Malformed worker output (recorded against the student, never raised)."""


class _LineReader:
    """Reads complete lines appended to a file, with a per-line size cap."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.f: Any = None
        self.buf = b""
        self.skipping = False

    def lines(self, final: bool = False) -> list[bytes]:
        if self.f is None:
            try:
                self.f = open(self.path, "rb")  # noqa: SIM115 - kept open across polls
            except OSError:
                return []
        out = []
        while True:
            chunk = self.f.read(1 << 20)
            if not chunk:
                break
            self.buf += chunk
            while True:
                nl = self.buf.find(b"\n")
                if nl < 0:
                    break
                line, self.buf = self.buf[:nl], self.buf[nl + 1:]
                if self.skipping:
                    self.skipping = False
                    continue
                if len(line) <= MAX_EVENT_LINE:
                    out.append(line)
            if len(self.buf) > MAX_EVENT_LINE:
                self.buf = b""
                self.skipping = True
        if final:
            self.buf = b""  # a half-written last line of a killed worker
        return out

    def close(self) -> None:
        if self.f is not None:
            self.f.close()


def _signame(sig: int) -> str:
    try:
        return signal.Signals(sig).name
    except ValueError:
        return f"signal {sig}"


def _s(v: Any, cap: int = MAX_STR) -> str:
    if not isinstance(v, str):
        return ""
    return v if len(v) <= cap else v[:cap] + "..."


def _opt_s(v: Any, cap: int = MAX_STR) -> str | None:
    return _s(v, cap) if isinstance(v, str) else None


def _int(v: Any) -> int:
    return v if isinstance(v, int) and not isinstance(v, bool) and abs(v) < 2**63 else 0


def _opt_int(v: Any) -> int | None:
    return v if isinstance(v, int) and not isinstance(v, bool) and abs(v) < 2**63 else None


def _finite(v: Any) -> float:
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0:
        return float(v)
    return 0.0


def _list(v: Any) -> list[Any]:
    return v if isinstance(v, list) else []


def _get(d: Any, k: str) -> Any:
    return d.get(k) if isinstance(d, dict) else None


def _hashable(k: Any) -> Any:
    if isinstance(k, list):
        return tuple(_hashable(x) for x in k)
    if isinstance(k, (np.ndarray, dict, ObjectValue)):
        return repr(k)[:200]
    return k


def _plain_json(v: Any, depth: int = 0) -> Any:
    if depth > 6:
        return None
    if v is None or isinstance(v, (bool, int, float)):
        return v
    if isinstance(v, str):
        return v[:MAX_STR]
    if isinstance(v, list):
        return [_plain_json(x, depth + 1) for x in v[:1000]]
    if isinstance(v, dict):
        return {str(k)[:200]: _plain_json(x, depth + 1) for k, x in list(v.items())[:500]}
    return None


def _floats(v: Any, n: int) -> tuple[float, ...] | None:
    if not isinstance(v, list) or len(v) != n:
        return None
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        return None
    return tuple(float(x) for x in v)


def _marker(m: Any) -> tuple[MarkerData | None, str]:
    if not isinstance(m, dict):
        return None, "not a marker"
    pos, ori = _floats(m.get("position"), 3), _floats(m.get("orientation"), 4)
    scale, color = _floats(m.get("scale"), 3), _floats(m.get("color"), 4)
    nums = [m.get(k) for k in ("id", "type", "action")]
    if None in (pos, ori, scale, color) or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
            for x in nums):
        return None, "marker fields are not numbers"
    return MarkerData(topic=_s(m.get("topic"), 300), ns=_s(m.get("ns"), 300), id=int(nums[0]),
                      type=int(nums[1]), action=int(nums[2]), frame_id=_s(m.get("frame_id"), 300),
                      position=pos, orientation=ori, scale=scale, color=color,
                      text=_s(m.get("text"))), ""
