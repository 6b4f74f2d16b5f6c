"""One start of the worker: spawn it, read its events as they come, hold it, stop it when due."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from grader.sandbox import engines
from grader.sandbox.events import FEEDING, Events
from grader.sandbox.hold import Hold
from grader.sandbox.ledger import Ledger, Resume
from grader.sandbox.protocol import MAX_EVENT_LINE, SandboxJob

STDOUT_TAIL = 64 * 1024
POLL = 0.02


@dataclass
class Death:
    """How one worker ended.

    ``reason`` is why the parent stopped it (None: it exited by itself): ``"hang"`` (the worker
    stopped a hang itself), ``"hung-exit"`` (it did not exit after saying it was done),
    ``"timeout"`` (a call ran past its limit and grace), ``"submission"`` (the whole job's
    time), ``"task-budget"`` (the running task's share of it).
    """

    reason: str | None
    rc: int | None
    output: str  # the tail of its stdout and stderr


def with_grace(limit: float) -> float:
    """When the parent kills a call whose limit is ``limit``: the worker's own alarm had its
    chance (it re-raises every second, for code that swallows it once)."""
    return limit + max(3.0, 0.25 * limit)


class Watcher:
    """Starts the job's worker, one attempt at a time, and watches it until it ends."""

    def __init__(self, job: SandboxJob, jobdir: Path, ledger: Ledger, events: Events) -> None:
        """Args:
            job: The job (its ``job.json`` is written in ``jobdir`` already).
            jobdir: The job folder the worker runs in.
            ledger: The run's items (the node's speed on its finished frames).
            events: Reads the worker's events; it says what is running.
        """
        self.job = job
        self.dir = jobdir
        self.out = jobdir / "out"
        self.ledger = ledger
        self.events = events
        # A batch's hold (grader.sandbox.hold): None outside a batch.
        self.hold = Hold.from_env()
        self.held_since: float | None = None
        self.worker_held = False
        self.start = self.deadline = 0.0

    def begin(self, start: float) -> None:
        """Start the job's clock: the whole run's time limit counts from ``start``."""
        self.start = start
        self.deadline = start + float(self.job.limits.submission_seconds)

    def attempt(self, attempt: int, resume: Resume) -> Death:
        """Run worker number ``attempt`` from ``resume`` until it exits or is stopped."""
        (self.dir / "resume.json").write_text(
            json.dumps({**resume, "attempt": attempt, "slowest": self.ledger.slowest()}), "utf-8")
        events = self.out / "events.jsonl"
        self.events.new_attempt()
        proc = subprocess.Popen(
            _command(self.dir), cwd=self.dir,
            env={**_env(self.dir, self.job.ros_distro),
                 **engines.worker_env(self.job.engine, self.job.ros_distro, str(self.dir))},
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        tail = _Tail(proc.stdout)
        reader = _LineReader(events)
        if self.hold is not None:
            self.hold.working(True)
        try:
            reason = self._watch(proc, reader, attempt)
            rc = proc.wait()
        finally:
            self._hold_tick(time.monotonic(), end=True)
            if self.hold is not None:
                self.hold.working(False)
            if proc.poll() is None:
                _kill(proc, dump=False)
                proc.wait()
            # Whatever the worker started and left in its process group dies with it, however
            # the worker ended (a normal exit too).
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        for line in reader.lines(final=True):
            self.events.feed(line, attempt)
        reader.close()
        if events.exists():
            events.rename(self.out / f"events.{attempt}.jsonl")
        return Death(reason, rc, tail.text())

    def _watch(self, proc: subprocess.Popen, reader: _LineReader, attempt: int) -> str | None:
        """Poll until the worker exits (None) or is stopped (why)."""
        done_at = None
        ev = self.events
        while True:
            for line in reader.lines():
                ev.feed(line, attempt)
            if proc.poll() is not None:
                return None
            now = time.monotonic()
            held = self._hold_tick(now)
            if ev.done and done_at is None:
                done_at = now
            reason = None
            if ev.hung:
                reason = "hang"
            elif done_at is not None and now - done_at > 5.0:
                reason = "hung-exit"
            elif ev.running and now - ev.running["t"] > with_grace(ev.running["limit"]):
                reason = "timeout"
            elif held:
                pass  # waiting between frames for another grade's timing: not its time
            elif now > self.deadline:
                reason = "submission"
            elif self._task_overrun(now):
                reason = "task-budget"
            if reason:
                _kill(proc, dump=reason not in ("hung-exit", "task-budget", "hang"))
                return reason
            time.sleep(POLL)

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
                self.ledger.ev.held_seconds += waited
            self.held_since = None
            self.worker_held = False
            self.hold.held(False)
        return self.worker_held and self.events.running is None

    def on_held(self) -> None:
        """The worker says it waits, held between frames (its ``held`` event)."""
        if self.held_since is None:
            return  # a stale flag read: released already
        # Said between frames (after the last frame's event): a "held" from inside a callback
        # leaves ``running`` set, and its limits stand.
        self.worker_held = True
        self.held_since = time.monotonic()  # from here it waits: the time given back
        self.hold.held(True)

    def _task_overrun(self, now: float) -> bool:
        """Whether the frame running is past its task's share of the time budget, or just
        began and cannot end within it (or the job's) at the node's speed: cut it now rather
        than spend the time on a frame that would be cut anyway."""
        r = self.events.running
        if not r or r["phase"] not in FEEDING:
            return False
        task = self.job.frame_tasks[r["task_i"]]
        end = self.deadline if task.until_seconds is None else min(
            self.deadline, self.start + float(task.until_seconds))
        if now > end:
            return True
        if r["phase"] != "frame" or (r["task_i"], r["index"]) in self.ledger.frames:
            return False
        fastest = self.ledger.fastest()
        speed = fastest if fastest is not None else task.expected_seconds
        return speed is not None and r["t0"] + speed > end


def _kill(proc: subprocess.Popen, dump: bool) -> None:
    try:
        if dump:  # faulthandler writes where the student's code is stuck
            os.killpg(proc.pid, signal.SIGUSR1)
            time.sleep(0.3)
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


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
