"""What intake reads a submission as: its entries before they are copied, and the caps on them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import BinaryIO

MB = 1024 * 1024


@dataclass(frozen=True)
class IntakeLimits:
    """Caps applied while a submission is copied; every one is enforced on bytes actually read."""

    max_total_bytes: int = 200 * MB  # uncompressed bytes of the kept files, all together
    max_files: int = 5000  # kept files; more is an error, not a silent truncation
    per_file_bytes: int = 5 * MB  # bigger files are skipped (listed in Workspace.skipped)
    data_file_bytes: int = 1 * MB  # point clouds, arrays, media bigger than this are skipped
    max_ratio: float = 200.0  # zip entries expanding more than this ...
    ratio_min_bytes: int = 1 * MB  # ... once they are larger than this are refused (zip bombs)
    max_entries: int = 100_000  # zip/tree entries of any kind (skipped ones too)


@dataclass
class Entry:
    """One file of a submission before it is copied.

    ``open`` returns a binary stream of the content; it is called at most once, in order.
    ``compress_size`` is set for zip entries (the compression-ratio guard uses it).
    """

    name: str
    size: int
    open: Callable[[], BinaryIO]
    compress_size: int | None = None
