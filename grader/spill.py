"""Arrays a grade keeps for later steps, written to files and memory-mapped, not held in the heap.

A grade decodes every published stage cloud and derives per-frame arrays from the input
clouds (the rows inside the box, their points, matches of published rows to input rows), and
every check and the report's pictures read them again later. Held as ordinary arrays they add
up with the number of frames (about 1.2 GB for the reference on the 59 default 1280x720
frames); kept in files and mapped back, they are the kernel's page cache, which it can drop
under a memory limit and read again, and the grader's own heap stays a few frames' worth.

:func:`spilling` makes a folder the active spill for the duration of a grade; while one is
active, :func:`keep` writes every large array inside a value (an array, a tuple, list or
dict of them, or a grader object holding them) to it and puts a copy-on-write mapping of the
file in its place, so the value reads and even writes exactly as before. :class:`SpillDict`
does that to whatever is stored in it (``FrameTruth.derived``, ``PublishedCloud.derived``).
With no spill active (unit tests, a library caller) nothing changes.
"""

from __future__ import annotations

import contextlib
import itertools
import mmap
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from grader.errors import GraderError

MIN_BYTES = 256 * 1024  # smaller arrays stay in memory: a file each would cost more than it saves

T = TypeVar("T")


class SpillError(GraderError):
    """The spill folder cannot be made."""


class Spill:
    """A private folder of one grade's arrays, each written once and mapped back."""

    def __init__(self, folder: Path, min_bytes: int = MIN_BYTES) -> None:
        """Args: folder: an empty private folder (made if missing); min_bytes: arrays smaller
        than this are kept as they are."""
        self.folder = Path(folder)
        self.min_bytes = int(min_bytes)
        self._names = itertools.count()
        self.bytes = 0  # what has been written
        self.failed = False  # a write failed (full disk): arrays are then kept in memory
        try:
            self.folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError as exc:
            raise SpillError(f"{self.folder}: cannot make the spill folder: {exc}") from exc

    def array(self, a: np.ndarray) -> np.ndarray:
        """``a``, or a copy-on-write mapping of a file holding it when it is large.

        Args:
            a: Any array.

        Returns:
            An array equal to ``a`` in dtype, shape and every value (C or Fortran order as
            ``a`` is, a contiguous copy otherwise). Writing to it changes only this process's
            copy, as writing to ``a`` would. ``a`` itself when it is small, of object dtype,
            already mapped from a file, or when the folder cannot be written.
        """
        if (not isinstance(a, np.ndarray) or a.nbytes < self.min_bytes or a.dtype.hasobject
                or self.failed or is_mapped(a)):
            return a
        path = self.folder / f"{next(self._names)}.npy"
        try:
            with open(path, "wb") as f:
                np.save(f, a, allow_pickle=False)
            got = np.load(path, mmap_mode="c", allow_pickle=False)
        except (OSError, ValueError):
            self.failed = True
            with contextlib.suppress(OSError):
                path.unlink()
            return a
        self.bytes += a.nbytes
        out = got.view(np.ndarray)  # a plain array over the mapping (numpy ops return plain ones)
        out.flags.writeable = a.flags.writeable
        return out

    def keep(self, value: T) -> T:
        """``value`` with each large array inside it replaced by :meth:`array`'s mapping.

        Arrays in tuples (a new tuple), lists and dicts (changed in place) and in the
        attributes of dataclasses and of the grader's own objects (changed in place, so every
        holder of the object sees the mapped arrays) are replaced; an array reached twice is
        written once and both places get the same mapping.

        Args:
            value: Anything.

        Returns:
            ``value`` (or, for a tuple, an equal new one).
        """
        return self._keep(value, {}, 0)

    def _keep(self, v: Any, seen: dict[int, Any], depth: int) -> Any:
        if isinstance(v, np.ndarray):
            if id(v) not in seen:
                seen[id(v)] = (v, self.array(v))  # the original held: its id stays its own
            return seen[id(v)][1]
        if depth > 6 or v is None or isinstance(v, (str, bytes, int, float, bool)):
            return v
        if id(v) in seen:
            return seen[id(v)][1]
        if isinstance(v, tuple) and not hasattr(v, "_fields"):
            seen[id(v)] = (v, v)
            out = tuple(self._keep(x, seen, depth + 1) for x in v)
            seen[id(v)] = (v, out)
            return out
        seen[id(v)] = (v, v)
        if isinstance(v, list):
            for i, x in enumerate(v):
                v[i] = self._keep(x, seen, depth + 1)
        elif isinstance(v, dict):
            for k in list(v):
                v[k] = self._keep(v[k], seen, depth + 1)
        elif _ours(v):
            names = ([f.name for f in fields(v)] if is_dataclass(v)
                     else list(getattr(v, "__dict__", {})))
            for name in names:
                old = getattr(v, name, None)
                new = self._keep(old, seen, depth + 1)
                if new is not old:
                    object.__setattr__(v, name, new)  # frozen dataclasses too
        return v


def _ours(v: Any) -> bool:
    """Whether ``v``'s attributes are walked for arrays: a dataclass instance, or an instance
    of one of the grader's own classes (never a module, class or foreign object)."""
    if isinstance(v, type):
        return False
    if is_dataclass(v):
        return True
    mod = type(v).__module__ or ""
    return mod == "grader" or mod.startswith("grader.")


def is_mapped(a: np.ndarray) -> bool:
    """Whether ``a`` is a view of a memory-mapped file (a cache's array, or spilled already)."""
    base: Any = a
    while base is not None:
        if isinstance(base, (np.memmap, mmap.mmap)):
            return True
        base = getattr(base, "base", None)
    return False


_ACTIVE: list[Spill] = []


def active() -> Spill | None:
    """The spill of the grade running in this process, or None."""
    return _ACTIVE[-1] if _ACTIVE else None


def keep(value: T) -> T:
    """:meth:`Spill.keep` with the active spill; ``value`` itself when none is active."""
    spill = active()
    return value if spill is None else spill.keep(value)


@contextlib.contextmanager
def spilling(parent: Path, min_bytes: int = MIN_BYTES) -> Iterator[Spill]:
    """Make a fresh private spill folder under ``parent`` the active one, removed afterwards.

    Arrays already mapped from it stay readable after the folder is removed (the files go
    when the last mapping does).

    Args:
        parent: Where to make the folder (a disk-backed one: a tmpfs would hold the arrays
            in memory again).
        min_bytes: See :class:`Spill`.

    Yields:
        The spill.
    """
    folder = Path(tempfile.mkdtemp(prefix="spill-", dir=parent))
    os.chmod(folder, 0o700)  # never readable by a student's worker
    spill = Spill(folder, min_bytes)
    _ACTIVE.append(spill)
    try:
        yield spill
    finally:
        _ACTIVE.remove(spill)
        shutil.rmtree(folder, ignore_errors=True)


class SpillDict(dict):
    """A dict whose stored values go through :func:`keep` (see the module's docstring)."""

    def __setitem__(self, key: Any, value: Any) -> None:
        super().__setitem__(key, keep(value))

    def setdefault(self, key: Any, default: Any = None) -> Any:
        if key not in self:
            self[key] = default
        return self[key]
