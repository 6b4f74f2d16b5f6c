"""The workspace: a fresh, filtered copy of a submission, and ``open_submission`` to make one."""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from grader.intake import IntakeError
from grader.intake.entries import MB, Entry, IntakeLimits
from grader.intake.gitsource import git_entries
from grader.intake.rules import SkipRules, is_archive, is_junk, unwrap_prefix
from grader.intake.unpack import zip_entries

CHUNK = 1024 * 1024


@dataclass
class Workspace:
    """A submission copied under the grader's control (never graded in place).

    Attributes:
        root: Absolute folder holding the kept files.
        files: Kept files, relative posix paths, sorted.
        skipped: (relative path, why) for everything left out; a skipped folder ends in ``/``.
        sha256: Hex digest: of the file's bytes for a ``.zip`` or ``.py``; for a folder or a
            commit, of the sorted (relative path, bytes) of the kept files.
        source_kind: ``"zip"``, ``"folder"``, ``"py"`` or ``"git"``.
        notes: Plain sentences for the report (unwrapping, nested zip, commit exported).
        source: The path that was submitted.
        commit: Full commit id for a git source, else None.
    """

    root: Path
    files: list[str]
    skipped: list[tuple[str, str]]
    sha256: str
    source_kind: str
    notes: list[str] = field(default_factory=list)
    source: Path | None = None
    commit: str | None = None


def open_submission(
    source: Path,
    dest: Path,
    commit: str | None = None,
    limits: IntakeLimits = IntakeLimits(),  # noqa: B008 - frozen, safe as a default
) -> Workspace:
    """Copy a submission into ``dest/submission`` and describe what was kept.

    Args:
        source: A ``.zip``, a folder, a single ``.py`` file, or a git checkout (with COMMIT).
        dest: Folder to create the workspace in (created; must not hold ``submission/``).
        commit: A revision of the git checkout SOURCE to export (no checkout is made).
        limits: Size and count caps.

    Returns:
        The workspace; its ``root`` is ``dest/submission``.

    Raises:
        IntakeError: The submission is missing, unsafe, too big, empty or unreadable.
    """
    source = Path(source).absolute()
    dest = Path(dest).absolute()
    if not source.exists() and not source.is_symlink():
        raise IntakeError(f"the submission {source} does not exist")
    root = dest / "submission"
    if root.exists():
        raise IntakeError(f"{root} already exists; intake needs a fresh folder")
    if source.is_dir() and (_inside(dest, source) or _inside(source, dest)):
        raise IntakeError(f"the workspace folder {dest} must be outside the submission {source}")
    dest.mkdir(parents=True, exist_ok=True)
    notes: list[str] = []
    skipped: list[tuple[str, str]] = []
    try:
        if commit is not None:
            if not source.is_dir():
                raise IntakeError(f"a commit was given but {source.name} is not a git checkout")
            full, entries, done = git_entries(source, commit, limits, skipped)
            notes.append(f"exported commit {full} with git (the checkout was not touched)")
            try:
                files = materialize(entries, root, limits, notes, skipped)
            finally:
                done()
            ws = Workspace(root, files, skipped, tree_sha256(root, files), "git", notes,
                           source, full)
        elif source.is_dir():
            if (source / ".git").exists():
                notes.append("graded the folder as it is (no commit given; .git left out)")
            entries = folder_entries(source, limits, skipped)
            files = materialize(entries, root, limits, notes, skipped)
            ws = Workspace(root, files, skipped, tree_sha256(root, files), "folder", notes,
                           source)
        elif source.suffix.lower() == ".py" and source.is_file():
            ws = _single_py(source, root, limits)
        elif source.is_file() and (source.suffix.lower() == ".zip" or zipfile.is_zipfile(source)):
            digest = file_sha256(source)
            files = _unpack_zip(source, dest, root, limits, notes, skipped, zip_entries)
            ws = Workspace(root, files, skipped, digest, "zip", notes, source)
        else:
            raise IntakeError(
                f"cannot grade {source.name}: submit a .zip, a folder, a .py file or a git commit"
            )
    except BaseException:
        shutil.rmtree(root, ignore_errors=True)
        raise
    return ws


def materialize(
    entries: Iterator[Entry] | list[Entry],
    root: Path,
    limits: IntakeLimits,
    notes: list[str],
    skipped: list[tuple[str, str]],
    nested: Callable[[Entry], list[str]] | None = None,
) -> list[str]:
    """Filter, unwrap and copy ENTRIES under ROOT, enforcing the caps on bytes read.

    Args:
        entries: The submission's files (names already validated as safe relative paths).
        root: Folder to create and fill.
        limits: Caps.
        notes: Appended with what was done.
        skipped: Appended with (path, why) for what was left out.
        nested: Called with the entry when the only content is one ``.zip``; its result is
            returned instead (a zip of a zip is unwrapped once).

    Returns:
        The kept relative paths, sorted.

    Raises:
        IntakeError: Too many files, too many bytes, a zip bomb, or a file cannot be written.
    """
    entries = _unwrapped(_deduplicated(list(entries), notes), notes, skipped)
    kept, archives = _sorted_out(entries, limits, skipped)
    if nested is not None and not kept and len(archives) == 1:
        if archives[0].name.lower().endswith(".zip"):
            return nested(archives[0])
    for a in archives:
        skipped.append((a.name, "archive inside the submission (not unpacked)"))
    if len(kept) > limits.max_files:
        raise IntakeError(
            f"the submission has {len(kept)} files (after skipping caches and build output); "
            f"the limit is {limits.max_files}"
        )
    declared = sum(e.size for e in kept)
    if declared > limits.max_total_bytes:
        raise IntakeError(
            f"the submission's files add up to {declared / MB:.0f} MB; the limit is "
            f"{limits.max_total_bytes / MB:.0f} MB"
        )
    root.mkdir(parents=True)
    total = 0
    for e in sorted(kept, key=lambda x: x.name):
        total = _copy_entry(e, root, limits, total)
    return sorted(e.name for e in kept)


def _deduplicated(entries: list[Entry], notes: list[str]) -> list[Entry]:
    # The last of duplicate names wins (zip tools that append); say so.
    by_name: dict[str, Entry] = {}
    for e in entries:
        if e.name in by_name:
            notes.append(f"{e.name} appears twice in the archive; the last copy was used")
        by_name[e.name] = e
    return list(by_name.values())


def _unwrapped(entries: list[Entry], notes: list[str],
               skipped: list[tuple[str, str]]) -> list[Entry]:
    """The entries with the folders that wrap all of them taken off their names."""
    chain = unwrap_prefix([e.name for e in entries if not is_junk(e.name)])
    if not chain:
        return entries
    prefix = "/".join(chain) + "/"
    notes.append(f"unwrapped top folder {prefix}")
    stripped = []
    for e in entries:
        if e.name.startswith(prefix):
            e.name = e.name[len(prefix):]
            stripped.append(e)
        else:
            skipped.append((e.name, "operating-system litter"))
    return stripped


def _sorted_out(entries: list[Entry], limits: IntakeLimits,
                skipped: list[tuple[str, str]]) -> tuple[list[Entry], list[Entry]]:
    """(the entries kept, the archives among them); what the skip rules leave out goes to
    ``skipped`` (a skipped folder once)."""
    rules = SkipRules([e.name for e in entries], limits.per_file_bytes, limits.data_file_bytes)
    kept: list[Entry] = []
    reported_dirs: set[str] = set()
    archives: list[Entry] = []
    for e in entries:
        hit = rules.skipped_dir(e.name)
        if hit is not None:
            if hit[0] not in reported_dirs:
                reported_dirs.add(hit[0])
                skipped.append(hit)
            continue
        why = rules.file_reason(e.name, e.size)
        if why is not None:
            skipped.append((e.name, why))
        elif is_archive(e.name):
            archives.append(e)
        else:
            kept.append(e)
    return kept, archives


def _copy_entry(e: Entry, root: Path, limits: IntakeLimits, total: int) -> int:
    """Stream one entry to disk; return the running total of bytes written."""
    target = root.joinpath(*e.name.split("/"))
    # Names were validated already; this guards against a validation bug, not the input.
    if not _inside(target, root):
        raise IntakeError(f"entry {e.name!r} would be written outside the workspace")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0),
                     0o644)
    except (FileExistsError, NotADirectoryError, IsADirectoryError) as exc:
        raise IntakeError(f"entry {e.name!r} clashes with another file or folder of the same "
                          f"name") from exc
    except OSError as exc:
        raise IntakeError(f"entry {e.name!r} cannot be written: {exc.strerror}") from exc
    written = 0
    with _reading(e.name), os.fdopen(fd, "wb") as out, e.open() as src:
        while True:
            chunk = src.read(CHUNK)
            if not chunk:
                break
            written += len(chunk)
            total += len(chunk)
            if written > e.size:
                raise IntakeError(f"entry {e.name!r} expands beyond its declared size")
            if total > limits.max_total_bytes:
                raise IntakeError(
                    f"the submission expands beyond {limits.max_total_bytes / MB:.0f} MB "
                    f"(while reading {e.name!r})"
                )
            if (
                e.compress_size is not None
                and written > limits.ratio_min_bytes
                and written > limits.max_ratio * max(e.compress_size, 1)
            ):
                raise IntakeError(
                    f"entry {e.name!r} is compressed more than {limits.max_ratio:.0f}:1 "
                    f"(a zip bomb?)"
                )
            out.write(chunk)
    return total


@contextmanager
def _reading(name: str) -> Iterator[None]:
    """Turn what reading an entry's bytes raises (zlib, lzma, zipfile or OS errors) into an
    IntakeError naming the entry."""
    try:
        yield
    except IntakeError:
        raise
    except (zipfile.BadZipFile, EOFError) as exc:
        raise IntakeError(f"entry {name!r} cannot be read (the zip is damaged): {exc}") from exc
    except Exception as exc:
        raise IntakeError(f"entry {name!r} cannot be read: {exc}") from exc


def folder_entries(
    source: Path, limits: IntakeLimits, skipped: list[tuple[str, str]]
) -> list[Entry]:
    """List a folder's regular files without following links; prune skipped folders early.

    Args:
        source: The submitted folder.
        limits: Caps (``max_entries`` bounds the walk).
        skipped: Appended with links and special files that are left out.

    Returns:
        One entry per regular file.

    Raises:
        IntakeError: The folder holds more than ``limits.max_entries`` entries.
    """
    from grader.intake.rules import COLCON_DIRS, SKIP_DIRS

    entries: list[Entry] = []
    count = 0
    stack = [(source, "")]
    while stack:
        folder, rel = stack.pop()
        try:
            items = sorted(os.scandir(folder), key=lambda d: d.name)
        except OSError as exc:
            skipped.append((rel + "/" if rel else ".", f"cannot be read: {exc.strerror}"))
            continue
        for d in items:
            count += 1
            if count > limits.max_entries:
                raise IntakeError(f"the folder has more than {limits.max_entries} entries")
            name = f"{rel}/{d.name}" if rel else d.name
            try:
                st = d.stat(follow_symlinks=False)
            except OSError as exc:
                skipped.append((name, f"cannot be read: {exc.strerror}"))
                continue
            if stat.S_ISLNK(st.st_mode):
                skipped.append((name, "symbolic link (not followed)"))
            elif stat.S_ISDIR(st.st_mode):
                # Prune the big ones here so a .git or build/ is never walked.
                if d.name in SKIP_DIRS:
                    skipped.append((name + "/", SKIP_DIRS[d.name]))
                elif d.name in COLCON_DIRS and (rel == "" or (Path(folder) / "src").is_dir()):
                    skipped.append((name + "/", "colcon build output"))
                else:
                    stack.append((Path(d.path), name))
            elif stat.S_ISREG(st.st_mode):
                entries.append(Entry(name, st.st_size, _opener(Path(d.path))))
            else:
                skipped.append((name, "not a regular file (device, fifo or socket)"))
    return entries


def _opener(path: Path) -> Callable[[], BinaryIO]:
    """Return a function opening PATH for reading without following a swapped-in link."""

    def _open() -> BinaryIO:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        return os.fdopen(fd, "rb")

    return _open


def _unpack_zip(
    path: Path,
    dest: Path,
    root: Path,
    limits: IntakeLimits,
    notes: list[str],
    skipped: list[tuple[str, str]],
    zip_entries: Callable,
) -> list[str]:
    """Unpack a zip into ROOT; a zip holding only another zip is unwrapped once."""
    tmp = dest / ".intake-tmp"

    def inner(entry: Entry) -> list[str]:
        tmp.mkdir(exist_ok=True)
        inner_path = tmp / "inner.zip"
        with _reading(entry.name), open(inner_path, "wb") as out, entry.open() as src:
            # The inner zip's bytes count against the total cap like any kept file.
            copied = 0
            for chunk in iter(lambda: src.read(CHUNK), b""):
                copied += len(chunk)
                if copied > limits.max_total_bytes:
                    raise IntakeError(f"the nested zip {entry.name!r} is larger than "
                                      f"{limits.max_total_bytes / MB:.0f} MB")
                out.write(chunk)
        notes.append(f"unwrapped nested zip {entry.name}")
        with zip_entries(inner_path, limits, entry.name) as entries:
            return materialize(entries, root, limits, notes, skipped)

    try:
        with zip_entries(path, limits, path.name) as entries:
            return materialize(entries, root, limits, notes, skipped, nested=inner)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _single_py(source: Path, root: Path, limits: IntakeLimits) -> Workspace:
    """Copy one .py file as the whole workspace."""
    size = source.stat().st_size
    if size > limits.per_file_bytes:
        raise IntakeError(f"{source.name} is {size / MB:.1f} MB; the limit is "
                          f"{limits.per_file_bytes / MB:.0f} MB")
    entry = Entry(source.name, size, _opener(source))
    notes: list[str] = []
    files = materialize([entry], root, limits, notes, [])
    return Workspace(root, files, [], file_sha256(source), "py", notes, source)


def file_sha256(path: Path) -> str:
    """Return the hex SHA-256 of a file's bytes.

    Args:
        path: The file.

    Returns:
        The digest.
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


def tree_sha256(root: Path, files: list[str]) -> str:
    """Return a deterministic hex SHA-256 over sorted (relative path, bytes) of FILES.

    Each file contributes its UTF-8 path and its content, both length-prefixed, so no two
    different trees hash alike.

    Args:
        root: Folder holding the files.
        files: Relative posix paths.

    Returns:
        The digest.
    """
    h = hashlib.sha256()
    for rel in sorted(files):
        p = root.joinpath(*rel.split("/"))
        name = rel.encode("utf-8", "surrogateescape")
        h.update(len(name).to_bytes(8, "big") + name)
        h.update(p.stat().st_size.to_bytes(8, "big"))
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(CHUNK), b""):  # noqa: B023 - f is bound per loop
                h.update(chunk)
    return h.hexdigest()


def _inside(path: Path, root: Path) -> bool:
    """Return True when PATH is ROOT or below it (lexically, after normalisation)."""
    p = os.path.normpath(os.path.abspath(path))
    r = os.path.normpath(os.path.abspath(root))
    return p == r or p.startswith(r.rstrip(os.sep) + os.sep)
