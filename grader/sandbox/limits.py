"""OS-level containment of the worker: rlimits, a private network namespace, uid nobody."""

from __future__ import annotations

import os
import resource
import sys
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
_MS_RDONLY, _MS_NOSUID, _MS_NODEV, _MS_NOEXEC = 1, 2, 4, 8
_MS_BIND, _MS_REC, _MS_PRIVATE = 4096, 16384, 1 << 18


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
    if os.geteuid() != 0:
        return ["forbidden paths not hidden: not root"]
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.mount.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_ulong,
                           ctypes.c_char_p]
    if libc.unshare(CLONE_NEWNS) != 0:
        return [f"forbidden paths not hidden: unshare(CLONE_NEWNS): "
                f"{os.strerror(ctypes.get_errno())}"]
    if libc.mount(None, b"/", None, _MS_REC | _MS_PRIVATE, None) != 0:
        return [f"forbidden paths not hidden: cannot make mounts private: "
                f"{os.strerror(ctypes.get_errno())}"]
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
