"""A batch split into N parts graded apart (a Slurm array, a CI matrix), and the parts merged."""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import Any

from grader.batch import BatchError
from grader.batch.canvas import Student, Submission

SHARD_FILE = "shard.json"  # under DIR/.batch: what a part graded, for the merge
SOURCES = "sources"  # under DIR/.batch: each submission's source text, for similarity


def parse_shard(text: str) -> tuple[int, int]:
    """``K/N`` (1 <= K <= N) as ``(K, N)``.

    Raises:
        ValueError: Not of that form.
    """
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", text or "")
    if not m or not 1 <= int(m[1]) <= int(m[2]):
        raise ValueError(f"--shard {text!r}: expected K/N with 1 <= K <= N, e.g. 2/3")
    return int(m[1]), int(m[2])


def submission_bytes(path: Path) -> int:
    """The size of a submission as given: a file's bytes, a folder's files' bytes."""
    p = Path(path)
    if p.is_file():
        return p.stat().st_size
    return sum(f.stat().st_size for f in p.rglob("*") if f.is_file() and not f.is_symlink())


def partition(subs: list[Submission], n: int) -> list[list[Submission]]:
    """Split submissions into ``n`` parts of about the same total size, the same on every
    machine given the same input.

    Largest first, each to the part with the least so far (ties: the lower part, then by key),
    so the parts' sizes differ by at most one submission's. Size stands in for grading time:
    it is known before anything is graded and does not depend on the machine; what a node
    does with its frames (a hang) it cannot foresee.

    Args:
        subs: Every submission of the batch (in any order).
        n: Parts.

    Returns:
        ``n`` lists, each sorted by key (some empty when there are fewer submissions).
    """
    sized = sorted(subs, key=lambda s: (-submission_bytes(s.path), s.key))
    parts: list[list[Submission]] = [[] for _ in range(n)]
    totals = [0] * n
    for s in sized:
        i = min(range(n), key=lambda j: (totals[j], j))
        parts[i].append(s)
        totals[i] += submission_bytes(s.path)
    return [sorted(p, key=lambda s: s.key) for p in parts]


def _sub_doc(sub: Submission) -> dict[str, Any]:
    return {"key": sub.key, "student": asdict(sub.student), "late": sub.late,
            "submission_id": sub.submission_id, "files": list(sub.files),
            "path_name": sub.path.name}


def write_shard(out: Path, shard: tuple[int, int] | None, subs: list[Submission],
                total: int) -> dict[str, str]:
    """Keep what the merge needs in a part's output: who it graded and their source.

    Args:
        out: The part's output folder.
        shard: ``(K, N)``, or None for a whole batch (one part of one).
        subs: The submissions of this part.
        total: Submissions in the whole batch.

    Returns:
        Each submission's source text by key, as written (the batch's order and similarity
        read it from here, not from the submissions again).
    """
    from grader.batch.similarity import submission_source

    src = out / ".batch" / SOURCES
    src.mkdir(parents=True, exist_ok=True)
    sources = {s.key: submission_source(s.path) for s in subs}
    for key, text in sources.items():
        (src / f"{key}.txt").write_text(text, encoding="utf-8")
    k, n = shard or (1, 1)
    doc = {"shard": [k, n], "total": total, "submissions": [_sub_doc(s) for s in subs]}
    (out / ".batch" / SHARD_FILE).write_text(json.dumps(doc, indent=1), encoding="utf-8")
    return sources


def read_parts(dirs: list[Path]) -> tuple[list[tuple[Path, Submission]], dict[str, str]]:
    """The submissions the parts graded, each with its part's folder, and their sources.

    Args:
        dirs: The parts' output folders.

    Returns:
        ``(part folder, submission)`` pairs sorted by key, and the source text by key.

    Raises:
        BatchError: A folder is not a part's output, parts of different splits are mixed, a
            submission is in two parts, or a part of the split is missing.
    """
    found: dict[str, tuple[Path, Submission]] = {}
    sources: dict[str, str] = {}
    splits, seen = set(), set()
    for d in dirs:
        d = Path(d).resolve()
        try:
            doc = json.loads((d / ".batch" / SHARD_FILE).read_text("utf-8"))
            k, n = (int(x) for x in doc["shard"])
            entries = doc["submissions"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise BatchError(f"{d}: not the output of a grader batch (no readable "
                             f".batch/{SHARD_FILE}: {exc})") from exc
        splits.add((n, int(doc.get("total", -1))))
        if (k, n) in seen:
            raise BatchError(f"{d}: part {k}/{n} given twice")
        seen.add((k, n))
        for e in entries:
            key = e["key"]
            if key in found:
                raise BatchError(f"{key}: graded in two parts ({found[key][0]} and {d})")
            sub = Submission(key=key, path=d / key / e.get("path_name", key),
                             student=Student(**e["student"]), late=bool(e.get("late")),
                             submission_id=str(e.get("submission_id", "")),
                             files=list(e.get("files", [])))
            found[key] = (d, sub)
            try:
                sources[key] = (d / ".batch" / SOURCES / f"{key}.txt").read_text("utf-8")
            except OSError:
                sources[key] = ""
    if len(splits) > 1:
        raise BatchError("the folders are parts of different splits (their N or their "
                         "class differ): " + ", ".join(f"{n} parts of {t}" for n, t in splits))
    (n, total), = splits
    missing = sorted(set(range(1, n + 1)) - {k for k, _ in seen})
    if missing:
        raise BatchError(f"parts {', '.join(f'{k}/{n}' for k in missing)} are missing")
    if len(found) != total:
        raise BatchError(f"the parts hold {len(found)} submissions, the class {total}")
    return [found[k] for k in sorted(found)], sources


def copy_part_results(part: Path, key: str, out: Path) -> None:
    """Copy one student's folder (results.json, report, sheets) from a part into ``out``."""
    dest = out / key
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(part / key, dest, symlinks=True)
