"""The grade's first steps: the submission taken in (a fresh workspace, the node to grade), then scanned."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from grader.grade.setting import Setting

SOURCE_CAP = 400_000  # characters of student source kept for the report


@dataclass
class Intake:
    """What intake found: the workspace and the node to grade, or why it could not be opened."""

    opened: bool = False
    workspace: Any = None  # grader.intake.workspace.Workspace
    located: Any = None  # grader.intake.locate.Located
    error: str | None = None  # why the submission could not be opened


@dataclass
class Scan:
    """What the scan found (``ScanReport.to_dict`` with what is deducted and what a TA reviews),
    and the student's sources the report shows, by relative path."""

    report: dict[str, Any] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)


def take_in(setting: Setting, meta: dict[str, Any]) -> Intake:
    """Copy the submission into a fresh workspace and find the node to grade.

    Args:
        setting: The grade's setting.
        meta: The results' metadata: the submission's hash and the graded file are written
            into it as soon as they are known, so a fault later still names them.

    Returns:
        The intake; ``opened`` False (and ``error`` why) when the submission was refused.
    """
    from grader.intake import IntakeError, open_submission
    from grader.intake.locate import locate

    opts = setting.opts
    t0 = time.monotonic()
    setting.progress.step("intake", str(opts.submission))
    try:
        workspace = open_submission(opts.submission, setting.tmp / "ws", commit=opts.commit)
    except IntakeError as exc:
        return Intake(error=str(exc))
    finally:
        setting.timed("intake", t0)
    meta["submission_sha256"] = workspace.sha256
    located = locate(workspace)
    meta["graded_file"] = located.graded_file
    return Intake(True, workspace, located)


def scan_submission(setting: Setting, intake: Intake) -> Scan:
    """Scan every file for banned libraries; split the findings into deducted (the graded
    node's import closure) and reviewed (elsewhere), and keep the sources the report shows.

    Args:
        setting: The grade's setting.
        intake: The opened submission.

    Returns:
        The scan.
    """
    from grader.scan.engine import scan_paths
    from grader.scan.imports import local_import_closure, split_by_closure

    t0 = time.monotonic()
    setting.progress.step("scan", "banned libraries")
    ws, located = intake.workspace, intake.located
    report = scan_paths(ws.root, None, setting.rubric.scan_rules)
    doc = report.to_dict()
    closure: list[str] = []
    if located and located.graded_file:
        entry = ws.root / located.graded_file
        files = local_import_closure(ws.root, entry, list(located.import_roots))
        closure = sorted(
            Path(f).resolve().relative_to(ws.root.resolve()).as_posix() for f in files
        )
        deducted, review = split_by_closure(report, files)
    else:
        deducted, review = [], list(report.findings)
    doc["closure"] = closure
    doc["deducted"] = [f.to_dict() if hasattr(f, "to_dict") else f for f in deducted]
    doc["review_findings"] = [f.to_dict() if hasattr(f, "to_dict") else f for f in review]
    sources: dict[str, str] = {}
    for rel in closure or ([located.graded_file] if located else []):
        if rel:
            sources[rel] = _student_source(ws.root, rel)
    for f in doc.get("findings", []) + doc.get("syntax_errors", []):
        rel = f.get("file")
        if rel and rel not in sources:
            sources[rel] = _student_source(ws.root, rel)
    setting.timed("scan", t0)
    return Scan(doc, sources)


def _student_source(root: Path, rel: str) -> str:
    try:
        return (root / rel).read_text(encoding="utf-8", errors="replace")[:SOURCE_CAP]
    except OSError:
        return ""
