"""The sandboxed worker process: ``python -m grader.sandbox.worker JOB_DIR``."""

from __future__ import annotations

import faulthandler
import json
import os
import signal
import sys
import traceback
from pathlib import Path
from typing import Any

STANDIN = Path(__file__).resolve().parent / "ros"


class _Events:
    """The events file: one JSON object per line, flushed at once (a kill keeps the rest)."""

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)

    def emit(self, ev: dict[str, Any]) -> None:
        data = (json.dumps(ev, separators=(",", ":"), default=_fallback) + "\n").encode()
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]


def _fallback(v: Any) -> Any:
    return repr(v)[:200]


def main(argv: list[str] | None = None) -> None:
    """Run one worker attempt; never returns (leaves with ``os._exit``)."""
    argv = sys.argv[1:] if argv is None else argv
    # The runner's pid first, and the kernel asked to kill this process when it ends, before
    # the imports: a runner killed while the worker was still importing (a second or more on a
    # loaded machine) left a worker running with the init process as its parent.
    runner_pid = os.getppid()
    from grader.sandbox import limits

    limits.die_with_parent(runner_pid)
    jobdir = Path(argv[0]).resolve()
    real_exit = os._exit
    events = _Events(jobdir / "out" / "events.jsonl")
    student_ran = False
    try:
        job = json.loads((jobdir / "job.json").read_text("utf-8"))
        job["jobdir"] = str(jobdir)
        resume_path = jobdir / "resume.json"
        resume = json.loads(resume_path.read_text("utf-8")) if resume_path.exists() else {}
        attempt = int(resume.get("attempt", 0))
        _run(job, jobdir, resume, attempt, events, runner_pid)
        student_ran = True
    except BaseException as exc:  # noqa: BLE001 - report, then leave
        try:
            events.emit({"ev": "fatal", "message": f"{type(exc).__name__}: {exc}"[:2000],
                         "traceback": traceback.format_exc()[-4000:],
                         "student_ran": _STATE.get("student_ran", student_ran)})
        except BaseException:  # noqa: BLE001
            pass
        real_exit(3)
    real_exit(0)


_STATE: dict[str, Any] = {}


def _watch_runner() -> None:
    """Leave when the runner is gone, seen as the read end of our stdout pipe closing.

    The kernel's parent-death signal is the first line; this covers the windows it leaves
    (a fork into the PID namespace, a change of uid, both before it is asked for again), in
    which a runner killed mid-start left a worker running on its own.
    """
    import select
    import threading

    def watch() -> None:
        poller = select.poll()
        poller.register(1, select.POLLERR | select.POLLHUP)
        # No timeout: a thread that woke to poll again would ask for the GIL, and each such
        # request makes the main thread look at signals that other threads (DDS's, on real
        # rclpy) took for it: a student's blocked alarm would then stop the callback on one
        # engine and not on the other.
        while True:
            for _, mask in poller.poll():
                if mask & (select.POLLERR | select.POLLHUP):
                    os._exit(0)

    # Started with every signal blocked, so it never takes one meant for the student's thread:
    # the callback alarm must reach the main thread, or be blocked there, as without it.
    old = signal.pthread_sigmask(signal.SIG_BLOCK, signal.valid_signals())
    try:
        threading.Thread(target=watch, name="grader-runner-watch", daemon=True).start()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _run(job: dict[str, Any], jobdir: Path, resume: dict[str, Any], attempt: int,
         events: _Events, runner_pid: int) -> None:
    import tempfile

    workspace, roots, real_ros = _preload(job, jobdir)
    out = jobdir / "out"
    scratch = Path(job["scratch"])
    try:
        # Opened before the view changes: the runner writes 1 here while another grade of a
        # batch is timed, and the driver waits before its next frame.
        job["hold_fd"] = os.open(jobdir / "hold.flag", os.O_RDONLY)
    except OSError:
        job["hold_fd"] = None
    fh = open(out / f"fault.{attempt}.txt", "w")  # noqa: SIM115 - lives as long as the process
    faulthandler.enable(file=fh, all_threads=True)
    faulthandler.register(signal.SIGUSR1, file=fh, all_threads=True, chain=False)
    os.chdir(workspace)
    tempfile.tempdir = str(scratch)
    os.environ["TMPDIR"] = str(scratch)
    # The grader's temporary folder holds other runs' folders too (a batch grades N at once).
    temp_root = jobdir.parent
    own = {jobdir.name}
    if temp_root in workspace.parents:
        own.add(workspace.relative_to(temp_root).parts[0])
    try:
        others = [p for p in temp_root.iterdir() if p.name.startswith("grader-")
                  and p.name not in own]
    except OSError:
        others = []
    notes, view = _isolate(job, jobdir, workspace, roots, [scratch, out], others, runner_pid,
                           real_ros)
    from grader.sandbox import driver as drv
    from grader.sandbox import encode, guards

    g = guards.Guards(str(workspace), [*roots, str(workspace)], str(scratch),
                      job.get("forbidden_paths", []), job.get("banned_modules", []),
                      events.emit, view=view)
    g.fence_temp(str(temp_root), own)
    clock = guards.SimClock()
    seeder = guards.Seeder()
    seeder.seed(int(job["seed"]))
    store = encode.ArrayStore(str(out), f"a{attempt}",
                              int(job["limits"].get("output_mb", 256)) * 1024 * 1024)
    store.harness = g.harness
    d = drv.Driver(job, resume, attempt, g, clock, seeder, store, events.emit)
    signal.signal(signal.SIGALRM, d._on_alarm)
    # The student's atexit handlers never run: the worker leaves through os._exit.
    clock.patch()
    g.install()
    events.emit({"ev": "hello", "attempt": attempt, "pid": os.getpid(),
                 "uid": os.geteuid(), "python": sys.version.split()[0]})
    for what, detail in notes:
        events.emit({"ev": "guard", "what": what, "detail": detail, "file": None, "line": None,
                     "blocked": False})

    # Behind the stand-in: its packages win over same-named folders of the submission.
    at = sys.path.index(str(STANDIN)) + 1 if not real_ros else 0
    sys.path[at:at] = roots
    _STATE["student_ran"] = True
    if not d.import_module():
        events.emit({"ev": "done"})
        return
    d.construct()
    d.run_rest()


def _preload(job: dict[str, Any], jobdir: Path) -> tuple[Path, list[str], bool]:
    """Load everything the worker needs before the guards go up; (workspace, import roots,
    whether the engine is real rclpy)."""
    import ctypes  # noqa: F401 - loaded now so the student's import needs no dlopen
    import random  # noqa: F401

    import numpy  # noqa: F401

    from grader.sandbox import driver, encode, guards, limits, rootfs  # noqa: F401

    # The worker was started in the job folder; that folder must not be importable.
    sys.path[:] = [p for p in sys.path if p not in ("", str(jobdir), os.getcwd())]
    sys.dont_write_bytecode = True
    workspace = Path(job["workspace"]).resolve()
    roots = [str(Path(r).resolve()) for r in job.get("import_roots", [])] or [str(workspace)]
    # Only the ROS engine now: the submission's folders join sys.path after the guards are up
    # (a shipped rclpy/ or array.py imported here would run before them, as root).
    real_ros = job.get("engine", "standin") == "rclpy"
    if real_ros:
        from grader.sandbox.engines import rclpy_real

        rclpy_real.preload(STANDIN)
    else:
        sys.path[:0] = [str(STANDIN)]
        import rclpy  # noqa: F401 - the stand-in, loaded before the guards
        import rclpy._harness  # noqa: F401
        import rclpy.node  # noqa: F401
        import sensor_msgs.msg  # noqa: F401
        import std_msgs.msg  # noqa: F401
    return workspace, roots, real_ros


def _isolate(job: dict[str, Any], jobdir: Path, workspace: Path, roots: list[str],
             writable: list[Path], others: list[Path], runner_pid: int,
             real_ros: bool) -> tuple[list[tuple[str, str]], list[str] | None]:
    """Put the worker in its namespaces, view, uid and rlimits; the notes on each, for the
    TA (``guard`` events), and the paths it can see (None without the allowlist root)."""
    from grader.sandbox import limits, rootfs

    notes: list[tuple[str, str]] = []
    view: list[str] | None = None
    # Before any uid change: a process that dropped to nobody can no longer write its own /proc.
    why = limits.prefer_oom_kill()
    if why:
        notes.append(("limits", f"OOM score not raised: {why}"))
    if job.get("drop_privileges", True) and os.geteuid() == 0:
        root_notes, view, runner_pid = _isolate_as_root(job, jobdir, workspace, roots, writable,
                                                        others, runner_pid)
        notes += root_notes
    elif os.geteuid() == 0:
        notes.append(("privileges", "privileges not dropped: drop_privileges is off"))
    if view is None and not any(what == "view" for what, _ in notes):
        notes.append(("view", rootfs.blocklist_note()))
    why = limits.die_with_parent(runner_pid)
    if why:
        notes.append(("processes", f"the worker does not die with the grader: {why}"))
    _watch_runner()
    notes += [("limits", n) for n in limits.apply_rlimits(job["limits"])]
    if real_ros:
        from grader.sandbox.engines import rclpy_real

        # Inside the namespaces, as nobody, before the guards: DDS opens its sockets here.
        rclpy_real.start()
        notes.append(("engine", "real rclpy (ROS 2 Jazzy) with "
                      f"ROS_PYTHON_CHECK_FIELDS={os.environ.get('ROS_PYTHON_CHECK_FIELDS', '')!r}"
                      f", domain {os.environ.get('ROS_DOMAIN_ID', '0')}"))
    return notes, view


def _isolate_as_root(job: dict[str, Any], jobdir: Path, workspace: Path, roots: list[str],
                     writable: list[Path], others: list[Path], runner_pid: int
                     ) -> tuple[list[tuple[str, str]], list[str] | None, int]:
    """The namespaces, the view and the drop to nobody, which need root; (notes, view, the
    pid the worker dies with)."""
    import numpy as np

    from grader.sandbox import limits, rootfs

    notes: list[tuple[str, str]] = []
    why = limits.enter_network_namespace()
    notes.append(("network", "network namespace: private (no interfaces up)" if why is None
                  else f"network namespace not entered: {why}"))
    readable = [Path(t["frames_dir"]) for t in job.get("frame_tasks", [])]
    readable += [Path(r) for r in roots] + [STANDIN, jobdir / "probes"]
    readable += [Path(p) for p in job.get("read_only_binds", [])]  # an engine's own paths
    needed = [*readable, workspace, jobdir, Path(sys.executable), Path(sys.prefix),
              Path(os.__file__).parent, Path(np.__file__).parent, STANDIN.parent.parent]
    # The allowlist root (or, failing that, the blocklist; others: the working copies of
    # other submissions graded at the same time).
    view_notes, view = rootfs.enter_view(job, jobdir, workspace, writable, readable, needed,
                                         others)
    notes += view_notes
    # After the mounts, before nobody: init needs root to mount its /proc. The process
    # that stays outside must die with the runner too (init and the rest die with it).
    limits.die_with_parent(runner_pid)
    why = limits.enter_pid_namespace(limits.PRIVATE_MOUNTS)
    if why is None:
        runner_pid = os.getppid()  # now the namespace's init
        notes.append(("processes", "PID namespace: own; nothing the node starts outlives "
                      "it" + ("" if limits.PROC_REMOUNTED else "; /proc not remounted")))
    else:
        notes.append(("processes", f"PID namespace not entered: {why}"))
    why = limits.drop_to_nobody(readable, [workspace, *writable])
    notes.append(("privileges", "privileges dropped to nobody" if why is None
                  else f"privileges not dropped: {why}"))
    return notes, view, runner_pid


if __name__ == "__main__":
    main()
