"""OS-level containment of the worker: rlimits, a private network namespace, uid nobody."""

from __future__ import annotations

import os
import resource
import sys
import time
from pathlib import Path
from typing import Any

NOBODY = 65534
CLONE_NEWNET = 0x40000000
MAX_THREADS = 64  # RLIMIT_NPROC counts threads; not enforced for root


def apply_rlimits(limits: dict[str, Any]) -> list[str]:
    """Set the worker's resource limits (after its own imports, before student code).

    Args:
        limits: The job's ``limits`` (``memory_mb``, ``submission_seconds``, ``open_files``,
            ``output_mb``).

    Returns:
        Notes on limits that could not be set.
    """
    notes = []
    mb = 1024 * 1024
    cpu = max(1, int(limits.get("submission_seconds", 600)))
    wanted = [
        (resource.RLIMIT_AS, int(limits.get("memory_mb", 3072)) * mb, "memory"),
        (resource.RLIMIT_CPU, cpu, "cpu"),
        (resource.RLIMIT_NOFILE, int(limits.get("open_files", 256)), "open files"),
        (resource.RLIMIT_NPROC, MAX_THREADS, "processes"),
        (resource.RLIMIT_CORE, 0, "core"),
        (resource.RLIMIT_FSIZE, int(limits.get("output_mb", 256)) * mb, "file size"),
    ]
    for which, soft, name in wanted:
        try:
            _, hard = resource.getrlimit(which)
            new_hard = hard
            if hard == resource.RLIM_INFINITY or hard > soft:
                # CPU: a hard limit a little above the soft one, so SIGXCPU comes first.
                new_hard = soft + 5 if which == resource.RLIMIT_CPU else soft
            resource.setrlimit(which, (min(soft, new_hard), new_hard))
        except (ValueError, OSError) as exc:
            notes.append(f"limit {name} not set: {exc}")
    return notes


def prefer_oom_kill() -> str | None:
    """Make this process the kernel's first choice when the container runs out of memory.

    In a container (Gradescope's 768 MB) the worker and the grader share one memory limit; the
    OOM killer ends the process with the highest score, and by size that could be the grader,
    which would lose the whole grade. At 1000 the worker goes first: the node loses the frame
    it was on, and the grader lives to say so. Any process may raise its own score.

    Returns:
        None when set, else why not.
    """
    try:
        with open("/proc/self/oom_score_adj", "w") as fh:
            fh.write("1000")
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def enter_network_namespace() -> str | None:
    """Move the process into a new, empty network namespace (root only).

    Returns:
        None on success, else why not.
    """
    if os.geteuid() != 0:
        return "not root"
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.unshare(CLONE_NEWNET) != 0:
            return f"unshare(CLONE_NEWNET) failed: {os.strerror(ctypes.get_errno())}"
    except (OSError, AttributeError) as exc:
        return f"unshare unavailable: {exc}"
    return None


PR_SET_PDEATHSIG = 1
CLONE_NEWPID = 0x20000000
PROC_REMOUNTED = False


def enter_pid_namespace(private_mounts: bool) -> str | None:
    """Go on as a process in a new PID namespace whose init ends with it (root only).

    The calling process cannot start threads once it has unshared, so it forks twice: it
    stays outside and relays the exit, the first child is the namespace's init (PID 1) and
    relays too, and the second child returns here to run the rest. When that process ends,
    init ends, and the kernel kills everything left in the namespace: a process that left the
    process group (``setsid``) cannot outlive the job. Init also mounts a fresh ``/proc``
    (inside the mount namespace) so other jobs' processes are out of sight.

    Args:
        private_mounts: Whether this process is in a private mount namespace; ``/proc`` is
            remounted only then (otherwise the mount could reach the host's).

    Returns:
        None in the process that goes on inside the namespace (:data:`PROC_REMOUNTED` says
        whether ``/proc`` was remounted); else why not, and the caller goes on unchanged.
    """
    if os.geteuid() != 0:
        return "not root"
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.unshare(CLONE_NEWPID) != 0:
            return f"unshare(CLONE_NEWPID) failed: {os.strerror(ctypes.get_errno())}"
    except (OSError, AttributeError) as exc:
        return f"unshare unavailable: {exc}"
    status_r, status_w = os.pipe()
    try:
        first = os.fork()
    except OSError as exc:
        return f"fork into the namespace failed: {exc.strerror}"
    if first > 0:
        os.close(status_w)
        _relay_outside(status_r)
    os.close(status_r)
    die_with_parent(os.getppid())  # init: its parent is outside, so getppid() is 0
    libc.mount.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_ulong,
                           ctypes.c_char_p]
    global PROC_REMOUNTED
    PROC_REMOUNTED = private_mounts and libc.mount(
        b"proc", b"/proc", b"proc", _MS_NOSUID | _MS_NODEV | _MS_NOEXEC, None) == 0
    try:
        pid = os.fork()
    except OSError:
        os._exit(3)  # the outside relay reports exit 3, as for any worker failure
    if pid > 0:
        _relay_init(pid, status_w)
    # No death signal needed here: when init dies, the kernel kills the whole namespace.
    os.close(status_w)
    return None


def _quiet_relay() -> None:
    # A relay only waits: it must not dump tracebacks into the fault file, die of the
    # runner's SIGUSR1, or leave a core.
    import faulthandler
    import signal

    faulthandler.disable()
    try:
        faulthandler.unregister(signal.SIGUSR1)
    except (AttributeError, ValueError):
        pass
    signal.signal(signal.SIGUSR1, signal.SIG_IGN)
    try:
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    except (ValueError, OSError):
        pass


def _relay_init(child: int, status_w: int) -> None:
    """PID 1: reap everything; when the worker ends, hand its status out and end."""
    _quiet_relay()
    status = 0
    while True:  # os.wait retries on EINTR itself (PEP 475)
        try:
            pid, st = os.wait()
        except ChildProcessError:
            break
        if pid == child:
            status = st
            break
    try:
        os.write(status_w, str(status).encode())
    finally:
        os._exit(0)


def _relay_outside(status_r: int) -> None:
    """Outside the namespace: wait for init, then end the way the worker ended."""
    import signal

    _quiet_relay()
    try:
        os.waitpid(-1, 0)  # init, the only child
    except ChildProcessError:
        pass
    data = b""
    while chunk := os.read(status_r, 64):
        data += chunk
    try:
        status = int(data or b"0")
    except ValueError:
        status = 0
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            signal.signal(sig, signal.SIG_DFL)
        except (OSError, ValueError):  # SIGKILL, SIGSTOP: the default already
            pass
        os.kill(os.getpid(), sig)
        time.sleep(1)
    os._exit(os.WEXITSTATUS(status) if os.WIFEXITED(status) else 1)


def die_with_parent(parent: int) -> str | None:
    """Ask the kernel for SIGKILL when the parent (the runner) ends, so a killed ``grader run``
    leaves no worker behind; leave at once if the parent is already gone. Call it after any
    uid change: a change of credentials clears the request.

    Args:
        parent: The parent's pid as it was when this process started.

    Returns:
        None on success, else why not.
    """
    import signal

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0:
            return f"prctl(PR_SET_PDEATHSIG) failed: {os.strerror(ctypes.get_errno())}"
    except (OSError, AttributeError) as exc:
        return f"prctl unavailable: {exc}"
    if os.getppid() != parent:
        os._exit(0)
    return None


def _needed_paths(readable: list[Path]) -> list[Path]:
    import numpy

    paths = [Path(sys.executable).resolve(), Path(os.__file__).resolve().parent,
             Path(numpy.__file__).resolve().parent.parent, Path(__file__).resolve().parent]
    return paths + [p.resolve() for p in readable]


def _probe_as_nobody(paths: list[Path], writable: list[Path]) -> str | None:
    """Fork a child that becomes nobody and checks it can reach every path."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: report the first unreachable path, then leave at once
        try:
            os.close(r)
            os.setgroups([])
            os.setgid(NOBODY)
            os.setuid(NOBODY)
            msg = "OK"
            for p in paths:
                try:
                    ok = os.access(p, os.R_OK | (os.X_OK if os.path.isdir(p) else 0))
                except OSError:
                    ok = False
                if not ok:
                    msg = f"{p} is not readable by nobody"
                    break
            if msg == "OK":
                for p in writable:
                    if not os.access(p, os.W_OK | os.X_OK):
                        msg = f"{p} is not writable by nobody"
                        break
            os.write(w, msg.encode()[:1000])
        finally:
            os._exit(0)
    os.close(w)
    data = b""
    while True:
        chunk = os.read(r, 4096)
        if not chunk:
            break
        data += chunk
    os.close(r)
    os.waitpid(pid, 0)
    text = data.decode(errors="replace")
    if text == "OK":
        return None
    return text or "the check as nobody failed"


def _chown_tree(root: Path) -> None:
    for dirpath, dirnames, filenames in os.walk(root):
        os.chown(dirpath, NOBODY, NOBODY)
        for name in dirnames + filenames:
            try:
                os.chown(os.path.join(dirpath, name), NOBODY, NOBODY, follow_symlinks=False)
            except OSError:
                pass


def drop_to_nobody(readable: list[Path], writable: list[Path]) -> str | None:
    """Switch to uid/gid nobody if everything the worker needs is reachable as nobody.

    The writable folders (workspace copy, scratch, out) are chowned to nobody first.

    Args:
        readable: Folders the worker reads (frame caches, import roots).
        writable: Folders the worker or the student writes.

    Returns:
        None when dropped, else why privileges were kept.
    """
    if os.geteuid() != 0:
        return "not running as root"
    # Check reachability before changing anything, so a refusal leaves the tree untouched.
    why = _probe_as_nobody(_needed_paths(readable), [])
    if why:
        return why
    try:
        for p in writable:
            _chown_tree(p)
    except OSError as exc:
        return f"cannot chown {exc.filename}: {exc.strerror}"
    why = _probe_as_nobody([], writable)
    if why:
        return why
    os.setgroups([])
    os.setgid(NOBODY)
    os.setuid(NOBODY)
    return None


CLONE_NEWNS = 0x00020000
PRIVATE_MOUNTS = False  # set once hide_paths has made this process's mounts private
_MS_RDONLY, _MS_NOSUID, _MS_NODEV, _MS_NOEXEC = 1, 2, 4, 8
_MS_BIND, _MS_REC, _MS_PRIVATE = 4096, 16384, 1 << 18


def private_mounts() -> str | None:
    """Move into a private mount namespace (once), so no mount made here reaches the host.

    Returns:
        None when this process's mounts are private, else why not.
    """
    global PRIVATE_MOUNTS
    if PRIVATE_MOUNTS:
        return None
    if os.geteuid() != 0:
        return "not root"
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.mount.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_ulong,
                           ctypes.c_char_p]
    if libc.unshare(CLONE_NEWNS) != 0:
        return f"unshare(CLONE_NEWNS): {os.strerror(ctypes.get_errno())}"
    if libc.mount(None, b"/", None, _MS_REC | _MS_PRIVATE, None) != 0:
        return f"cannot make mounts private: {os.strerror(ctypes.get_errno())}"
    PRIVATE_MOUNTS = True
    return None


def hide_paths(forbidden: list[Path], needed: list[Path]) -> list[str]:
    """Cover forbidden folders (empty read-only tmpfs) and files (/dev/null) in a private
    mount namespace, so they are unreadable even to code that steps around the audit hook.

    Nothing is mounted unless the namespace was made private first, so the host's mounts are
    never touched. A forbidden path that holds something the worker needs (its frames, the
    workspace, the interpreter) is left visible and only the audit hook guards it.

    Args:
        forbidden: Paths never readable by the worker.
        needed: Paths the worker must still read.

    Returns:
        Notes: what was hidden, and what could not be.
    """
    why = private_mounts()
    if why:
        return [f"forbidden paths not hidden: {why}"]
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.mount.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_ulong,
                           ctypes.c_char_p]
    need = [p.resolve() for p in needed]
    hidden, notes = 0, []
    for f in forbidden:
        try:
            f = f.resolve()
            if not f.exists():
                continue
        except OSError:
            continue
        clash = next((n for n in need if n == f or f in n.parents), None)
        if clash is not None:
            notes.append(f"{f} not hidden: it holds {clash}")
            continue
        if f.is_dir():
            rc = libc.mount(b"tmpfs", os.fsencode(f), b"tmpfs",
                            _MS_RDONLY | _MS_NOSUID | _MS_NODEV | _MS_NOEXEC, b"size=4k,mode=000")
        else:
            rc = libc.mount(b"/dev/null", os.fsencode(f), None, _MS_BIND, None)
        if rc != 0:
            notes.append(f"{f} not hidden: {os.strerror(ctypes.get_errno())}")
        else:
            hidden += 1
    return [f"{hidden} forbidden path(s) hidden in a private mount namespace", *notes]
