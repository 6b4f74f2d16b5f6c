"""``grader cache``: what the grader's cache holds, how big each part is, and pruning it.

The cache (``$GRADER_CACHE``, default ``~/.cache/cylinder-grader``) has three parts:

- ``full/`` (*recordings*): the rubric's recordings rendered at 1280x720, once per machine;
- ``frames/`` (*frames*): each recording's frames as raw PointCloud2 bytes, the worker's
  inputs (one folder per recording and topic);
- ``frames-truth/`` (*frames-truth*): each recording decoded for the checks (points, colours,
  truth labels) with the arrays the checks derive from it (one folder per recording, truth
  and grading code).

The last two are made from the recordings on a first grade and make every later grade of
the same recordings fast; together they are several times the recordings' size. Pruning
keeps the whole cache within a cap (by default twice the size of the recordings it serves):
it drops leftovers of interrupted grades, caches of recordings that changed or are gone,
caches made by other versions of the grader, and then the least recently used caches until
the rest fits. A pruned cache is made again when a grade needs it (that grade is slower).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import re
import shutil
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from grader.errors import GraderError
from grader.resources import USED

PARTS = {"full": "recordings", "frames": "frames", "frames-truth": "frames-truth"}
CAP_FACTOR = 2.0  # the default cap: this many times the recordings served
ENV_MAX = "GRADER_CACHE_MAX"  # a cap for the automatic pruning: "0" (off), "2x", "3G", "800M"
LOCK = ".lock"  # held shared by every running grade, exclusively by a prune
LEFTOVER_AGE = 3600.0  # seconds before an unfinished folder is taken for an interrupted grade's
_UNITS = {"": 1, "B": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}


class CacheError(GraderError):
    """A bad cache size, or a cache that cannot be pruned."""


@dataclass
class Entry:
    """One cache folder: a recording rendered, or one recording's frames or decoded frames."""

    part: str  # "recordings", "frames", "frames-truth", or the folder's own name
    path: Path
    bytes: int
    used: float  # when a grade last used it (seconds since the epoch)
    source: str | None = None  # the recording it was made from, when it says
    source_bytes: int = 0  # that recording's size, when known
    stale: str | None = None  # why it can never be used again, if so


@dataclass
class Usage:
    """The cache's folders and sizes."""

    root: Path
    entries: list[Entry] = field(default_factory=list)

    def part_bytes(self) -> dict[str, int]:
        """Bytes per part, in the parts' order (others after)."""
        out = {p: 0 for p in PARTS.values()}
        for e in self.entries:
            out[e.part] = out.get(e.part, 0) + e.bytes
        return out

    @property
    def total(self) -> int:
        return sum(e.bytes for e in self.entries)

    def recordings_served(self) -> int:
        """Bytes of the recordings the cache serves: those rendered into it, and every other
        recording one of its frame caches was made from (``--bags``, the bundled ones)."""
        own = sum(e.bytes for e in self.entries if e.part == PARTS["full"])
        inside = str(self.root / "full")
        outside: dict[str, int] = {}
        for e in self.entries:
            if e.part in (PARTS["frames"], PARTS["frames-truth"]) and e.source \
                    and not e.stale and not e.source.startswith(inside):
                outside[e.source] = max(outside.get(e.source, 0), e.source_bytes)
        return own + sum(outside.values())


def size_of(path: Path) -> int:
    """Bytes of the files under ``path`` (links not followed)."""
    if path.is_symlink() or path.is_file():
        return path.lstat().st_size
    total = 0
    for dirpath, _dirs, files in os.walk(path):
        for f in files:
            try:
                total += os.lstat(os.path.join(dirpath, f)).st_size
            except OSError:
                pass
    return total


def _used(folder: Path) -> float:
    for p in (folder / USED, folder):
        try:
            return p.stat().st_mtime
        except OSError:
            continue
    return 0.0


def _json(path: Path) -> dict | None:
    try:
        doc = json.loads(path.read_text("utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def _leftover(p: Path, now: float) -> bool:
    # Private folders of a grade still writing (renamed into place when done), or left by
    # one that was killed: only the old ones are left over.
    return (p.name.startswith(".") or p.name.startswith("spill-")) and now - _used(p) > LEFTOVER_AGE


def _frames_entry(p: Path, now: float) -> Entry:
    from grader.recordings.framecache import FORMAT

    return _derived_entry("frames", p, now, "index.json", FORMAT, with_max_frames=True)


def _truth_entry(p: Path, now: float) -> Entry:
    from grader.recordings.parsedcache import FORMAT

    return _derived_entry("frames-truth", p, now, "meta.json", FORMAT, with_max_frames=False)


def _derived_entry(part: str, p: Path, now: float, meta: str, fmt: object,
                   with_max_frames: bool) -> Entry:
    """One recording's folder of a cache made from it (``frames/`` or ``frames-truth/``),
    stale when it is a leftover, incomplete, of another format, or its recording changed."""
    from grader.recordings.framecache import fingerprint

    e = Entry(PARTS[part], p, size_of(p), _used(p))
    if _leftover(p, now):
        e.stale = "left by an interrupted grade"
        return e
    if p.name.startswith("."):
        return e
    doc = _json(p / meta)
    if doc is None:
        e.stale = "incomplete"
        return e
    if doc.get("format") != fmt:
        e.stale = "made by another version of the grader"
        return e
    src = doc.get("source")
    if not isinstance(src, dict):
        # A frame cache always names its recording; a decoded one made without may not.
        if with_max_frames:
            e.stale = "its recording is gone"
        return e
    e.source, e.source_bytes = src.get("path"), int(src.get("size") or 0)
    try:
        now_fp = fingerprint(e.source or "", src.get("topic") or "",
                             src.get("max_frames") if with_max_frames else None)
    except Exception:  # noqa: BLE001 - gone, unreadable, or no path at all
        e.stale = "its recording is gone"
        return e
    if now_fp != src:
        e.stale = "its recording changed"
    return e


def _full_entries(p: Path, now: float) -> list[Entry]:
    from grader.recordings.generate import GENERATOR_VERSION

    out = []
    for sub in sorted(p.iterdir()):
        if sub.is_dir() and sub.name.startswith("seed-"):
            out += _full_entries(sub, now)
            continue
        if not sub.is_dir():
            continue
        e = Entry(PARTS["full"], sub, size_of(sub), _used(sub))
        for side in (p / f"{sub.name}.truth.json", p / f"{sub.name}.generator"):
            if side.is_file():
                e.bytes += side.stat().st_size
        if sub.name.startswith("."):
            if _leftover(sub, now):
                e.stale = "left by an interrupted render"
        else:
            try:
                marker = (p / f"{sub.name}.generator").read_text("utf-8")
            except OSError:
                marker = ""
            if not marker.startswith(f"{GENERATOR_VERSION} "):
                e.stale = "rendered by another version of the scene generator"
        out.append(e)
    return out


def usage(root: Path | None = None) -> Usage:
    """Every folder of the cache with its size, age of last use and whether it is stale.

    Args:
        root: The cache folder (default :func:`grader.resources.cache_dir`).

    Returns:
        The usage.
    """
    from grader.resources import cache_dir

    root = Path(root) if root is not None else cache_dir()
    u = Usage(root)
    now = time.time()
    if not root.is_dir():
        return u
    for p in sorted(root.iterdir()):
        if p.is_symlink() or p.name in (LOCK,):
            continue
        if p.name == "full" and p.is_dir():
            u.entries += _full_entries(p, now)
        elif p.name == "frames" and p.is_dir():
            u.entries += [_frames_entry(c, now) for c in sorted(p.iterdir()) if c.is_dir()]
        elif p.name == "frames-truth" and p.is_dir():
            u.entries += [_truth_entry(c, now) for c in sorted(p.iterdir()) if c.is_dir()]
        else:
            u.entries.append(Entry(p.name, p, size_of(p), _used(p)))
    return u


@contextlib.contextmanager
def in_use(root: Path | None = None) -> Iterator[None]:
    """Hold the cache for a grade: a prune waits (or, after a grade, skips) while any runs.

    Args:
        root: The cache folder (default :func:`grader.resources.cache_dir`).
    """
    f = _lock_file(root)
    try:
        if f is not None:
            fcntl.flock(f, fcntl.LOCK_SH)
        yield
    finally:
        if f is not None:
            f.close()  # releases the lock


def _lock_file(root: Path | None):
    from grader.resources import cache_dir

    try:
        return open((Path(root) if root is not None else cache_dir()) / LOCK, "a+b")
    except OSError:
        return None  # a read-only cache: nothing prunes it


@contextlib.contextmanager
def _exclusive(root: Path | None, wait: bool) -> Iterator[bool]:
    """Yield whether the cache is ours alone (no grade running); wait for it if ``wait``."""
    f = _lock_file(root)
    if f is None:
        yield False
        return
    try:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except OSError:
            yield False
            return
        yield True
    finally:
        f.close()


def parse_size(text: str, served: int) -> int:
    """Bytes from ``"800M"``, ``"3G"``, ``"1234"`` or ``"2x"`` (times the recordings served).

    Raises:
        CacheError: Not a size.
    """
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([xX]|[kKmMgGtT]?)[bB]?\s*", str(text))
    if not m:
        raise CacheError(f"{text!r} is not a size (e.g. 800M, 3G, 2x)")
    value, unit = float(m.group(1)), m.group(2).upper()
    if unit == "X":
        return int(value * served)
    return int(value * _UNITS[unit])


def default_cap(u: Usage) -> int:
    """Twice the recordings the cache serves."""
    return int(CAP_FACTOR * u.recordings_served())


@dataclass
class Pruned:
    """What :func:`prune` removed."""

    removed: list[tuple[Entry, str]] = field(default_factory=list)  # (entry, why)
    before: int = 0
    after: int = 0
    cap: int = 0
    busy: bool = False  # a grade was running: nothing pruned


def prune(root: Path | None = None, cap: int | None = None, dry_run: bool = False,
          keep: list[Path] | None = None, wait: bool = True) -> Pruned:
    """Remove stale caches, then the least recently used ones until the cache fits ``cap``.

    Recordings rendered by the current generator are removed last, and only if the caches
    made from them are gone and the cap is still exceeded.

    Waits while a grade is running (one may be reading any of the caches), or with
    ``wait=False`` prunes nothing then.

    Args:
        root: The cache folder (default :func:`grader.resources.cache_dir`).
        cap: Bytes the whole cache may hold (default :func:`default_cap`).
        dry_run: Say what would be removed; remove nothing.
        keep: Folders never removed.
        wait: Wait for running grades to end.

    Returns:
        What was (or would be) removed, and the sizes before and after; ``busy`` when a grade
        was running and nothing was pruned.
    """
    with _exclusive(root, wait) as alone:
        if not alone and not dry_run:
            u = usage(root)
            return Pruned(before=u.total, after=u.total, cap=default_cap(u) if cap is None
                          else int(cap), busy=True)
        return _prune(root, cap, dry_run, keep)


def _prune(root: Path | None, cap: int | None, dry_run: bool, keep: list[Path] | None) -> Pruned:
    u = usage(root)
    cap = default_cap(u) if cap is None else int(cap)
    out = Pruned(before=u.total, cap=cap)
    kept = {Path(p).resolve() for p in keep or []}
    left = u.total

    def drop(e: Entry, why: str) -> None:
        nonlocal left
        if not dry_run:
            shutil.rmtree(e.path, ignore_errors=True) if e.path.is_dir() else e.path.unlink(
                missing_ok=True)
            if e.part == PARTS["full"] and not e.path.name.startswith("."):
                for side in (".truth.json", ".generator"):
                    (e.path.parent / f"{e.path.name}{side}").unlink(missing_ok=True)
        out.removed.append((e, why))
        left -= e.bytes

    for e in u.entries:
        if e.stale and e.path.resolve() not in kept:
            drop(e, e.stale)
    # A recording's frames and its decoded frames go together (one without the other saves
    # a grade little): least recently used recording first.
    groups: dict[str, list[Entry]] = {}
    for e in u.entries:
        if not e.stale and e.part in (PARTS["frames"], PARTS["frames-truth"]):
            groups.setdefault(e.source or str(e.path), []).append(e)
    derived = sorted(groups.values(), key=lambda g: max(x.used for x in g))
    others = sorted((e for e in u.entries if not e.stale and e.part not in PARTS.values()),
                    key=lambda e: e.used)
    recordings = sorted((e for e in u.entries if not e.stale and e.part == PARTS["full"]),
                        key=lambda e: e.used)
    for group in [*([e] for e in others), *derived, *([e] for e in recordings)]:
        if left <= cap:
            break
        for e in group:
            if e.path.resolve() not in kept:
                drop(e, "least recently used, over the cap")
    out.after = left
    return out


def clear(root: Path | None = None, keep_recordings: bool = False) -> int:
    """Remove the whole cache (or all but the rendered recordings); the bytes freed.

    Waits for running grades to end first.
    """
    with _exclusive(root, True):
        return _clear(root, keep_recordings)


def _clear(root: Path | None, keep_recordings: bool) -> int:
    u = usage(root)
    freed = 0
    for e in u.entries:
        if keep_recordings and e.part == PARTS["full"]:
            continue
        shutil.rmtree(e.path, ignore_errors=True) if e.path.is_dir() else e.path.unlink(
            missing_ok=True)
        freed += e.bytes
    if not keep_recordings:
        shutil.rmtree(u.root / "full", ignore_errors=True)
    return freed


def auto_cap(default: str | None) -> int | None:
    """The cap of the pruning after a grade: ``$GRADER_CACHE_MAX``, else ``default``; None: off."""
    text = os.environ.get(ENV_MAX, default or "")
    if not text or text.strip() in ("0", "off", "none"):
        return None
    return parse_size(text, usage().recordings_served())


def prune_after_grade(default: str | None, keep: list[Path] | None = None) -> Pruned | None:
    """Prune the cache after a grade when ``$GRADER_CACHE_MAX`` (or ``default``) sets a cap.

    Never fails the command: a cache that cannot be pruned is left as it is.
    """
    try:
        cap = auto_cap(default)
        return None if cap is None else prune(cap=cap, keep=keep, wait=False)
    except (OSError, GraderError):
        return None


def mb(n: int) -> str:
    """Bytes as ``123 MB`` or ``1.7 GB``."""
    return f"{n / 2**30:.1f} GB" if n >= 2**30 else f"{n / 2**20:.0f} MB"


def print_usage(u: Usage, stream=sys.stdout) -> None:
    """The cache's parts, sizes and cap, as ``grader cache`` prints them."""
    w = stream.write
    served = u.recordings_served()
    w(f"cache: {u.root}\n")
    parts = u.part_bytes()
    width = max(len(p) for p in parts)
    for part, n in parts.items():
        count = sum(1 for e in u.entries if e.part == part)
        stale = sum(e.bytes for e in u.entries if e.part == part and e.stale)
        extra = f", {mb(stale)} stale" if stale else ""
        w(f"  {part:<{width}}  {mb(n):>8}  ({count} folder{'s' if count != 1 else ''}{extra})\n")
    w(f"  {'total':<{width}}  {mb(u.total):>8}\n")
    cap = default_cap(u)
    ratio = f"; the cache is {u.total / served:.1f}x that" if served else ""
    w(f"recordings served: {mb(served)}{ratio}; `grader cache prune` keeps it within "
      f"{mb(cap)} ({CAP_FACTOR:g}x)\n")


def cli_cache(args: argparse.Namespace) -> int:
    """``grader cache [show|prune|clear] [--max SIZE] [--dry-run] [--keep-recordings]``."""
    action = getattr(args, "action", None) or "show"
    try:
        if action == "show":
            print_usage(usage())
            return 0
        if action == "clear":
            freed = clear(keep_recordings=bool(getattr(args, "keep_recordings", False)))
            print(f"removed {mb(freed)}")
            print_usage(usage())
            return 0
        u = usage()
        cap = parse_size(args.max, u.recordings_served()) if getattr(args, "max", None) else None
        dry = bool(getattr(args, "dry_run", False))
        res = prune(cap=cap, dry_run=dry, wait=False)
        if res.busy:
            print("a grade is using the cache: pruning when it is done", file=sys.stderr)
            res = prune(cap=cap, dry_run=dry)
    except CacheError as exc:
        print(f"grader cache: {exc}", file=sys.stderr)
        return 2
    verb = "would remove" if getattr(args, "dry_run", False) else "removed"
    for e, why in res.removed:
        rel = e.path.relative_to(u.root) if e.path.is_relative_to(u.root) else e.path
        name = f"{rel.parent}/{rel.name[:12]}…" if len(rel.name) > 16 else str(rel)
        src = f", of {Path(e.source).name}" if e.source else ""
        print(f"{verb} {name} ({mb(e.bytes)}{src}): {why}")
    print(f"{mb(res.before)} -> {mb(res.after)} (cap {mb(res.cap)})")
    if not getattr(args, "dry_run", False):
        print_usage(usage())
    return 0
