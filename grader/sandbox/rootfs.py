"""The worker's allowlist root: a fresh tmpfs holding read-only binds of only what it needs."""

from __future__ import annotations

import ctypes
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

from grader.sandbox import SandboxError

# The parts of the grader the worker itself imports (nothing of checks, rubric, _data).
GRADER_PIECES = ("__init__.py", "errors.py", "evidence.py", "sandbox")
# Shared libraries of the interpreter, numpy, scipy and cv2 (ld.so looks in all of these).
SYSTEM_LIBS = ("/lib", "/lib64", "/lib32", "/usr/lib", "/usr/lib64", "/usr/lib32",
               "/usr/local/lib")
ETC_FILES = ("/etc/ld.so.cache", "/etc/localtime")
DEVICES = ("null", "zero", "full", "random", "urandom", "tty")
PASSWD = "root:x:0:0:root:/nonexistent:/usr/sbin/nologin\n" \
         "nobody:x:65534:65534:nobody:/nonexistent:/usr/sbin/nologin\n"
GROUP = "root:x:0:\nnogroup:x:65534:\n"

_MS_RDONLY, _MS_NOSUID, _MS_NODEV = 1, 2, 4
_MS_REMOUNT, _MS_BIND = 32, 4096
_MNT_DETACH = 2
_SYS_PIVOT_ROOT = {"x86_64": 155, "aarch64": 41}


class RootfsError(SandboxError):
    """The allowlist root could not be built (the worker falls back to the blocklist)."""


@dataclass
class Plan:
    """What the new root holds: binds (dest -> (source realpath, writable)), symlinks, files.

    Paths keep their absolute names inside the root, so the job's paths, ``sys.path`` and
    ``sys.executable`` mean the same thing after the switch.
    """

    binds: dict[str, tuple[str, bool]] = field(default_factory=dict)
    links: dict[str, str] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)  # dest -> text
    tmpfs: dict[str, str] = field(default_factory=dict)  # dest -> mount options
    skipped: list[str] = field(default_factory=list)

    def bind(self, path: str | Path, writable: bool = False, dest: str | None = None) -> None:
        """Bind ``path`` (every symlink on the way mirrored, the target resolved) at the same
        name, or at ``dest``."""
        path = os.path.abspath(os.fspath(path))
        real = self._follow(path) if dest is None else os.path.realpath(path)
        if not os.path.exists(real):
            self.skipped.append(path)
            return
        key = dest or real
        old = self.binds.get(key)
        self.binds[key] = (real, writable or bool(old and old[1]))

    def _follow(self, path: str) -> str:
        """Record the symlinks met on the way to ``path``; return its real path."""
        parts = [p for p in path.split("/") if p]
        cur = "/"
        hops = 0
        while parts:
            part = parts.pop(0)
            if part == "..":
                cur = os.path.dirname(cur)
                continue
            nxt = os.path.join(cur, part)
            if os.path.islink(nxt) and hops < 40:
                hops += 1
                target = os.readlink(nxt)
                self.links.setdefault(nxt, target)
                base = "/" if target.startswith("/") else cur
                parts[:0] = [p for p in target.split("/") if p and p != "."]
                cur = base
                continue
            cur = nxt
        return os.path.realpath(path)

    def hide(self, hidden: set[str]) -> None:
        """Leave ``hidden`` (real paths) out of every bind that would show it: such a bind is
        replaced by binds of its entries, split further on the way to each hidden path, so the
        root holds nothing under a hidden path that an unmount could uncover.

        Args:
            hidden: Real paths to keep out of the view (a bind made of one of them on purpose,
                such as ``grader/sandbox`` inside the hidden ``grader``, stays).
        """
        for dest, (src, writable) in list(self.binds.items()):
            if dest != src or not os.path.isdir(src):
                continue
            if src in hidden:
                del self.binds[dest]
            elif any(h.startswith(src.rstrip("/") + "/") for h in hidden):
                del self.binds[dest]
                self._split(src, writable, hidden)

    def _split(self, folder: str, writable: bool, hidden: set[str]) -> None:
        for name in sorted(os.listdir(folder)):
            entry = os.path.join(folder, name)
            if entry in hidden:
                continue
            if os.path.islink(entry):
                # As a whole bind showed it: a link, resolved inside the new root.
                self.links.setdefault(entry, os.readlink(entry))
            elif os.path.isdir(entry) and any(h.startswith(entry + "/") for h in hidden):
                self._split(entry, writable, hidden)
            elif os.path.isdir(entry) or os.path.isfile(entry):
                old = self.binds.get(entry)
                self.binds[entry] = (entry, writable or bool(old and old[1]))

    def drop_nested(self) -> None:
        """Drop binds that another bind already shows (an import root inside the writable
        workspace stays writable; the stdlib's lib-dynload comes with the stdlib)."""
        same = sorted(d for d, (src, _w) in self.binds.items() if d == src)
        for inner in same:
            for outer in same:
                if inner not in self.binds or outer not in self.binds or outer == inner \
                        or not inner.startswith(outer.rstrip("/") + "/"):
                    continue
                covered = any(t.startswith(outer.rstrip("/") + "/") and
                              (inner == t or inner.startswith(t + "/")) for t in self.tmpfs)
                if not covered and (self.binds[outer][1] or not self.binds[inner][1]):
                    del self.binds[inner]
                    break

    def views(self) -> list[str]:
        """Every path the worker can see (for the guards' outside-the-view record)."""
        # Not the fresh /tmp: nothing of the host is there, so looking is a search. The
        # sys.path entries are: the import system lists them all, bound or not.
        return sorted({*self.binds, *self.files, *self.links, "/proc", "/dev",
                       *(os.path.abspath(p) for p in sys.path if p)})


def make_plan(*, workspace: Path, writable: list[Path], readable: list[Path],
              tmp_mb: int) -> Plan:
    """The allowlist for this worker: interpreter, stdlib, site-packages, the grader's sandbox
    modules, system libraries, this job's folders, a scratch ``/tmp``, a minimal ``/dev``.

    Args:
        workspace: The submission's working copy (writable).
        writable: Other writable folders (the job's output and scratch folders).
        readable: Read-only folders or files (frame inputs, probes, import roots, the job's
            ``read_only_binds``).
        tmp_mb: Size of the ``/tmp`` tmpfs.

    Returns:
        The plan.
    """
    import grader

    plan = Plan()
    plan.tmpfs["/tmp"] = f"mode=1777,size={max(16, tmp_mb)}m"
    plan.tmpfs["/dev/shm"] = "mode=1777,size=64m"
    pkg = os.path.realpath(os.path.dirname(grader.__file__))
    for lib in SYSTEM_LIBS:
        if os.path.lexists(lib):
            plan.bind(lib)
    for f in ETC_FILES:
        if os.path.exists(f):
            plan.bind(f, dest=f)
    plan.files["/etc/passwd"] = PASSWD
    plan.files["/etc/group"] = GROUP
    plan.bind(sys.executable)
    plan.bind(Path(os.__file__).parent)
    # Development: the folder holding the grader's package is a checkout (fixtures, reference,
    # tests) and is not bound at all. Installed: it is a site-packages, bound without grader.
    home = os.path.dirname(pkg)
    checkout = home if os.path.isfile(os.path.join(home, "pyproject.toml")) else None
    for entry in sys.path:
        if entry and os.path.exists(entry) and os.path.realpath(entry) != checkout:
            plan.bind(entry)
    if checkout is None:
        plan.bind(home)
    for piece in GRADER_PIECES:
        if os.path.exists(os.path.join(pkg, piece)):
            plan.bind(os.path.join(pkg, piece))
    hidden = grader_hidden(pkg)
    for dev in DEVICES:
        if os.path.exists(f"/dev/{dev}"):
            plan.bind(f"/dev/{dev}", dest=f"/dev/{dev}")
    for name, target in (("fd", "/proc/self/fd"), ("stdin", "/proc/self/fd/0"),
                         ("stdout", "/proc/self/fd/1"), ("stderr", "/proc/self/fd/2")):
        plan.links[f"/dev/{name}"] = target
    plan.bind(workspace, writable=True)
    for p in writable:
        plan.bind(p, writable=True)
    for p in readable:
        plan.bind(p)
    plan.hide(hidden)
    plan.drop_nested()
    return plan


def grader_hidden(pkg: str) -> set[str]:
    """What of the grader the worker must not see, as real paths: its package folder (the
    pieces the worker imports are bound on their own), any other ``grader`` folder on
    ``sys.path`` (the data an editable install leaves in site-packages) and the grader's
    ``dist-info`` (its RECORD names every bundled recording, hidden ones too).

    Args:
        pkg: The real path of the grader's package folder.

    Returns:
        The paths.
    """
    hidden = {pkg}
    for entry in {os.path.dirname(pkg), *(e for e in sys.path if e)}:
        if not os.path.isdir(entry):
            continue
        real = os.path.realpath(entry)
        if os.path.isdir(os.path.join(real, "grader")):
            hidden.add(os.path.join(real, "grader"))
        for name in os.listdir(real):
            if name.startswith("cylinder_grader-") and name.endswith(".dist-info"):
                hidden.add(os.path.join(real, name))
    return hidden


def _libc() -> ctypes.CDLL:
    libc = ctypes.CDLL(None, use_errno=True)
    libc.mount.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_ulong,
                           ctypes.c_char_p]
    libc.umount2.argtypes = [ctypes.c_char_p, ctypes.c_int]
    return libc


def _mount(libc: ctypes.CDLL, src: str | None, dst: str, fstype: str | None, flags: int,
           data: str | None = None) -> None:
    rc = libc.mount(None if src is None else os.fsencode(src), os.fsencode(dst),
                    None if fstype is None else fstype.encode(), flags,
                    None if data is None else data.encode())
    if rc != 0:
        err = ctypes.get_errno()
        raise RootfsError(f"mount {src or fstype} on {dst}: {os.strerror(err)}")


def _mountpoint(at: str, is_dir: bool) -> None:
    if os.path.isdir(at) if is_dir else os.path.isfile(at):
        return
    os.makedirs(os.path.dirname(at), mode=0o755, exist_ok=True)
    if is_dir:
        os.mkdir(at, 0o755)
    else:
        with open(at, "w"):
            pass


def build(plan: Plan, newroot: Path) -> None:
    """Mount the plan under ``newroot`` (an empty folder) in this process's private mount
    namespace, then make it the root (``pivot_root``) and drop the old one.

    Args:
        plan: What to mount.
        newroot: An empty folder, mounted over by a tmpfs.

    Raises:
        RootfsError: A mount failed before the switch; the caller's view is then unchanged
            (everything mounted so far is detached).
    """
    libc = _libc()
    top = os.fspath(newroot)
    _mount(libc, "tmpfs", top, "tmpfs", _MS_NOSUID | _MS_NODEV, "mode=755,size=16m")
    try:
        _populate(libc, plan, top)
        _mount(libc, None, top, None, _MS_REMOUNT | _MS_RDONLY | _MS_NOSUID | _MS_NODEV)
        _pivot(libc, top)
    except (RootfsError, OSError) as exc:
        libc.umount2(os.fsencode(top), _MNT_DETACH)
        if isinstance(exc, RootfsError):
            raise
        raise RootfsError(f"{exc.filename}: {exc.strerror}") from exc


def _populate(libc: ctypes.CDLL, plan: Plan, top: str) -> None:
    # Parents before children: a bound site-packages first, the tmpfs over its grader after.
    items: list[tuple[str, str]] = [(d, "bind") for d in plan.binds]
    items += [(d, "tmpfs") for d in plan.tmpfs]
    items.sort(key=lambda x: (x[0].count("/"), x[1] == "tmpfs", x[0]))
    for dest, kind in items:
        at = top + dest
        if kind == "tmpfs":
            _mountpoint(at, True)
            _mount(libc, "tmpfs", at, "tmpfs", _MS_NOSUID | _MS_NODEV, plan.tmpfs[dest])
            continue
        src, writable = plan.binds[dest]
        _mountpoint(at, os.path.isdir(src))
        _mount(libc, src, at, None, _MS_BIND)
        flags = _MS_REMOUNT | _MS_BIND | _MS_NOSUID
        if not dest.startswith("/dev/"):
            flags |= _MS_NODEV
        if not writable:
            flags |= _MS_RDONLY
        _mount(libc, None, at, None, flags)
    for dest, text in plan.files.items():
        os.makedirs(os.path.dirname(top + dest), mode=0o755, exist_ok=True)
        with open(top + dest, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(top + dest, 0o644)
    for dest, target in plan.links.items():
        at = top + dest
        if os.path.lexists(at):
            continue
        try:
            os.makedirs(os.path.dirname(at), mode=0o755, exist_ok=True)
            os.symlink(target, at)
        except OSError:  # inside a read-only bind: the link is there already, as bound
            pass
    _mountpoint(top + "/proc", True)


def _pivot(libc: ctypes.CDLL, top: str) -> None:
    nr = _SYS_PIVOT_ROOT.get(os.uname().machine)
    if nr is None:
        raise RootfsError(f"pivot_root: unknown syscall number on {os.uname().machine}")
    os.chdir(top)
    # pivot_root(".", "."): the old root ends up stacked under the new one, then detached.
    if libc.syscall(nr, b".", b".") != 0:
        raise RootfsError(f"pivot_root: {os.strerror(ctypes.get_errno())}")
    if libc.umount2(b".", _MNT_DETACH) != 0:
        # Past the switch there is no going back to the blocklist: fail closed (the worker
        # reports a fatal error before student code ran, a grader fault).
        raise RuntimeError(f"detaching the old root: {os.strerror(ctypes.get_errno())}")
    os.chdir("/")


BLOCKLIST_NOTE = ("filesystem view: blocklist (weaker): only the forbidden paths are hidden; "
                  "everything else on this machine that the worker's user can read is readable")
NO_ROOT_NOTE = ("filesystem view: blocklist (weaker): not root, so nothing is hidden; the "
                "forbidden paths are refused only by the audit hook (code can step around it), "
                "and everything else this user can read is readable")


def blocklist_note() -> str:
    """The isolation note of a worker that has the blocklist view (as root, or without).

    Returns:
        The note's text.
    """
    return BLOCKLIST_NOTE if os.geteuid() == 0 else NO_ROOT_NOTE


def enter_view(job: dict, jobdir: Path, workspace: Path, writable: list[Path],
               readable: list[Path], needed: list[Path],
               others: list[Path]) -> tuple[list[tuple[str, str]], list[str] | None]:
    """Give the worker its filesystem view (root only): the allowlist root, or, when it cannot
    be built or the job asks for ``view: blocklist``, the host's tree with the forbidden paths
    and the grader's other temporary folders covered.

    Args:
        job: The job (``view``, ``forbidden_paths``, ``limits``).
        jobdir: This attempt's job folder.
        workspace: The submission's working copy.
        writable: The job's output and scratch folders.
        readable: Frame inputs, import roots, the stand-in, the probes' inputs, the job's
            ``read_only_binds``.
        needed: What the blocklist must leave visible (as ``limits.hide_paths`` takes it).
        others: The grader's other temporary folders (other submissions of a batch).

    Returns:
        Setup notes (``(what, detail)``), and the paths the worker sees when it has the
        allowlist root (None with the blocklist).
    """
    from grader.sandbox import limits

    why = limits.private_mounts()
    if why:
        return [("mounts", f"forbidden paths not hidden: {why}"), ("view", BLOCKLIST_NOTE)], None
    fallback = ""
    if job.get("view", "allowlist") == "allowlist":
        try:
            plan = make_plan(workspace=workspace, writable=writable, readable=readable,
                             tmp_mb=int(job["limits"].get("output_mb", 256)))
            newroot = jobdir / "root"
            newroot.mkdir(mode=0o755, exist_ok=True)
            build(plan, newroot)
        except (RootfsError, OSError) as exc:
            fallback = f" (the allowlist root could not be built: {exc})"
        else:
            os.chdir(workspace)  # the old working directory is gone with the old root
            note = (f"filesystem view: allowlist root: {len(plan.binds)} paths bound (interpreter, "
                    f"libraries, grader.sandbox, this job's folders), a fresh /tmp, /dev and /proc; "
                    f"nothing else of this machine")
            return [("view", note)], plan.views()
    notes = [("mounts", n) for n in limits.hide_paths(
        [Path(p) for p in job.get("forbidden_paths", [])], needed)]
    if others:
        notes += [("mounts", f"the grader's other temporary folders: {n}")
                  for n in limits.hide_paths(others, needed)]
    return [*notes, ("view", BLOCKLIST_NOTE + fallback)], None
