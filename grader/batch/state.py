"""Batch resumption: a manifest of finished submissions keyed by content and rubric."""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any

from grader.batch import BatchError

FORMAT = "grader-batch/1"
SKIP_DIRS = {"__pycache__", ".git", ".hg", ".svn", "__MACOSX"}


def submission_sha256(path: Path) -> str:
    """A sha256 over a submission's content: a file's bytes, or a folder's names and bytes.

    A folder hashes each file's relative path and bytes in sorted order (caches and VCS
    folders skipped), so copying it elsewhere or touching it does not change the hash.

    Args:
        path: A file or folder.

    Returns:
        The hex digest.
    """
    path = Path(path)
    h = hashlib.sha256()
    if path.is_file():
        with path.open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        return h.hexdigest()
    for dirpath, dirnames, filenames in os.walk(path):
        dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS)
        for name in sorted(filenames):
            p = Path(dirpath) / name
            if p.is_symlink() or not p.is_file():
                continue
            rel = p.relative_to(path).as_posix()
            h.update(rel.encode() + b"\0")
            h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def job_key(sub_sha: str, rubric_fp: str, options: dict[str, Any]) -> str:
    """The identity of one grading: submission content, rubric and the options that matter."""
    doc = json.dumps({"sub": sub_sha, "rubric": rubric_fp, "options": options}, sort_keys=True)
    return hashlib.sha256(doc.encode()).hexdigest()


class Manifest:
    """``DIR/.batch/manifest.json``: what was graded, under which key, with what outcome.

    Written atomically after each submission finishes, so a killed batch keeps every finished
    entry and a rerun regrades only what is missing or changed.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self.entries: dict[str, dict[str, Any]] = {}
        if self.path.exists():
            try:
                doc = json.loads(self.path.read_text("utf-8"))
            except (OSError, ValueError) as exc:
                raise BatchError(f"{self.path}: unreadable batch manifest: {exc}") from exc
            if not isinstance(doc, dict) or doc.get("format") != FORMAT:
                raise BatchError(f"{self.path}: not a {FORMAT} manifest")
            self.entries = dict(doc.get("entries") or {})

    def is_done(self, key: str, jkey: str, out_dir: Path) -> bool:
        """True when ``key`` was graded under ``jkey`` and its results are still there."""
        e = self.entries.get(key)
        return bool(e and e.get("job_key") == jkey and (Path(out_dir) / "results.json").is_file())

    def record(self, key: str, entry: dict[str, Any]) -> None:
        """Store one finished submission and write the manifest at once."""
        self.entries[key] = {**entry, "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        self.save()

    def save(self) -> None:
        """Write the manifest atomically."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        doc = {"format": FORMAT, "entries": dict(sorted(self.entries.items()))}
        tmp.write_text(json.dumps(doc, indent=1) + "\n", "utf-8")
        tmp.replace(self.path)
