"""Safe zip reading: every entry is checked and streamed, nothing is ever ``extractall``-ed."""

from __future__ import annotations

import re
import stat
import struct
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from grader.intake import IntakeError
from grader.intake.entries import Entry, IntakeLimits
from grader.intake.rules import BAG_SUFFIXES

_DRIVE = re.compile(r"^[A-Za-z]:")
_UTF8_FLAG = 0x800
_ENCRYPTED_FLAG = 0x1


def safe_name(raw: str) -> str | None:
    """Return RAW as a clean relative posix path, or None for a folder-only entry.

    Backslashes are read as separators (old Windows zip tools write them), so ``..\\x`` and
    ``C:\\x`` are caught like their slash forms.

    Args:
        raw: The entry name as stored in the zip.

    Returns:
        The normalised path, or None when the entry names no file.

    Raises:
        IntakeError: The name is absolute, has a drive letter or a ``..`` component, or a NUL.
    """
    if "\x00" in raw:
        raise IntakeError(f"zip entry {raw!r} has a NUL character in its name")
    name = raw.replace("\\", "/")
    if name.startswith("/"):
        raise IntakeError(f"zip entry {raw!r} has an absolute path")
    if _DRIVE.match(name):
        raise IntakeError(f"zip entry {raw!r} has a Windows drive letter")
    parts = [p for p in name.split("/") if p not in ("", ".")]
    if ".." in parts:
        raise IntakeError(f"zip entry {raw!r} points outside the submission (a '..' component)")
    if not parts:
        return None
    return "/".join(parts)


def entry_name(info: zipfile.ZipInfo) -> str:
    """Return the entry's name, repairing UTF-8 names stored without the UTF-8 flag.

    zipfile decodes unflagged names as cp437; many macOS and Windows tools write UTF-8 there.
    A genuine cp437 name almost never re-decodes as valid UTF-8, so the repair is safe.

    Args:
        info: The zip entry.

    Returns:
        The decoded name.
    """
    name = info.filename
    if not info.flag_bits & _UTF8_FLAG and not name.isascii():
        try:
            return name.encode("cp437").decode("utf-8")
        except (UnicodeEncodeError, UnicodeDecodeError):
            return name
    return name


@contextmanager
def zip_entries(path: Path, limits: IntakeLimits, label: str) -> Iterator[list[Entry]]:
    """Open a zip and yield its file entries, each checked before anything is read.

    Args:
        path: The zip file.
        limits: Caps (``max_entries``, ``max_ratio``, ``ratio_min_bytes``).
        label: How to name the zip in messages.

    Yields:
        One entry per file; an entry's content is read only if it is kept.

    Raises:
        IntakeError: Not a zip, empty, encrypted, or an entry is unsafe (escapes the root,
            a symbolic link, a device or fifo, or compressed like a zip bomb).
    """
    try:
        zf = zipfile.ZipFile(path)
    # zipfile raises NotImplementedError for an unknown version, struct.error or EOFError for
    # a damaged directory: all mean the same to a student.
    except (zipfile.BadZipFile, OSError, ValueError, NotImplementedError, EOFError,
            struct.error, RuntimeError) as exc:
        raise IntakeError(f"{label} is not a readable zip file ({exc})") from exc
    with zf:
        infos = zf.infolist()
        if len(infos) > limits.max_entries:
            raise IntakeError(f"{label} has {len(infos)} entries; the limit is "
                              f"{limits.max_entries}")
        entries: list[Entry] = []
        for info in infos:
            raw = entry_name(info)
            mode = info.external_attr >> 16
            kind = stat.S_IFMT(mode)
            if kind == stat.S_IFLNK:
                raise IntakeError(f"zip entry {raw!r} is a symbolic link; links are refused")
            if kind in (stat.S_IFCHR, stat.S_IFBLK, stat.S_IFIFO, stat.S_IFSOCK):
                raise IntakeError(f"zip entry {raw!r} is a device, fifo or socket; refused")
            name = safe_name(raw)
            if name is None or info.is_dir() or kind == stat.S_IFDIR:
                continue
            if info.flag_bits & _ENCRYPTED_FLAG:
                raise IntakeError(f"zip entry {raw!r} is password-protected")
            # A bag is skipped by name and never decompressed, so its ratio cannot hurt.
            if (
                not name.lower().endswith(BAG_SUFFIXES)
                and info.file_size > limits.ratio_min_bytes
                and info.file_size > limits.max_ratio * max(info.compress_size, 1)
            ):
                raise IntakeError(
                    f"zip entry {raw!r} expands {info.file_size / max(info.compress_size, 1):.0f}"
                    f":1 to {info.file_size / (1024 * 1024):.0f} MB (a zip bomb?); the limit is "
                    f"{limits.max_ratio:.0f}:1"
                )
            entries.append(
                Entry(name, info.file_size, _opener(zf, info), compress_size=info.compress_size)
            )
        if not entries:
            raise IntakeError("the zip is empty" if label == path.name
                              else f"the zip {label} is empty")
        yield entries


def _opener(zf: zipfile.ZipFile, info: zipfile.ZipInfo):
    """Return a function opening one entry as a stream (zipfile checks the CRC at its end)."""
    return lambda: zf.open(info)
