"""Per-frame arrays the checks derive from a cached recording, kept beside it for the next grade.

The parsed cache holds what decoding and labelling make. What the checks make from it for
given settings (the rows inside a box, the voxels those points occupy) is the same for every
submission graded on the recording with those settings; a batch or a regrade reads it back
instead of making it again. Arrays only (``.npy``, never pickled), written privately and
renamed into place, so a reader never sees half of one; the folder lives in the parsed
cache, which a worker never sees.
"""

from __future__ import annotations

import functools
import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np


def store_key(kind: str, code: str, *values: object) -> str:
    """A file-name key for an array made by the code in file ``code`` from ``values``.

    The code's bytes are part of the key, so a change to how an array is made never reads
    one made the old way. Floats are keyed by their repr (exact).
    """
    text = repr(tuple(float(v) if isinstance(v, (float, np.floating)) else v for v in values))
    h = hashlib.sha256(_code_digest(code).encode() + text.encode())
    return f"{kind}-{h.hexdigest()[:24]}"


@functools.cache
def _code_digest(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class FrameStore:
    """The derived arrays of one frame of a cached recording."""

    def __init__(self, folder: Path, frame: int) -> None:
        """Args: folder: the recording's derived folder; frame: the frame's position."""
        self.folder = Path(folder)
        self.frame = frame

    def _path(self, name: str) -> Path:
        return self.folder / f"{self.frame}-{name}.npy"

    def get(self, name: str) -> np.ndarray | None:
        """The stored array (memory-mapped, read-only), or None when there is none."""
        try:
            a = np.load(self._path(name), mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError, EOFError):
            return None
        return a.view(np.ndarray) if isinstance(a, np.ndarray) else None

    def put(self, name: str, array: np.ndarray) -> None:
        """Store an array for the next grade; a failure (full disk, read-only) only costs speed."""
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".", suffix=".part", dir=self.folder)
            try:
                with os.fdopen(fd, "wb") as f:
                    np.save(f, np.ascontiguousarray(array), allow_pickle=False)
                os.replace(tmp, self._path(name))
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
        except OSError:
            pass
