"""Where the grader's data (rubrics, reference, bundled recordings, cache) lives."""

from __future__ import annotations

import os
from pathlib import Path

_PKG = Path(__file__).resolve().parent


def data_root() -> Path:
    """Return the folder that holds ``rubrics/``, ``reference/`` and ``fixtures/recordings``.

    An installed wheel carries them in ``grader/_data``; a checkout (editable install) has them
    beside the package. ``GRADER_DATA`` overrides both.

    Returns:
        The data folder.
    """
    env = os.environ.get("GRADER_DATA")
    if env:
        return Path(env).resolve()
    bundled = _PKG / "_data"
    if bundled.is_dir():
        return bundled
    return _PKG.parent


def rubrics_dir() -> Path:
    """Return the folder of rubric files."""
    return data_root() / "rubrics"


def reference_dir() -> Path:
    """Return the folder of the reference solution (absent in the student edition)."""
    return data_root() / "reference"


def recordings_dir() -> Path:
    """Return the folder of bundled recordings with their truth sidecars."""
    return data_root() / "fixtures" / "recordings"


def cache_dir() -> Path:
    """Return the grader's cache folder (full-resolution recordings, frame caches).

    ``GRADER_CACHE`` overrides the default ``$XDG_CACHE_HOME/cylinder-grader``.
    """
    env = os.environ.get("GRADER_CACHE")
    if env:
        path = Path(env)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        path = Path(base) / "cylinder-grader"
    path.mkdir(parents=True, exist_ok=True)
    return path


def package_dir() -> Path:
    """Return the installed ``grader`` package folder."""
    return _PKG


USED = ".used"  # touched in a cache folder each time a grade uses it


def touch(folder: Path) -> None:
    """Record that a grade used the cache ``folder`` now (``grader cache prune`` drops the least
    recently used first).

    Args:
        folder: A recording's folder in the cache.
    """
    try:
        (Path(folder) / USED).touch()
    except OSError:
        pass  # a read-only cache (an autograder image) is never pruned by use
