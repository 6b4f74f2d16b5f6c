"""What the grade deducts (banned libraries) and what it hands a TA to review."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from grader.checks.base import CheckResult
from grader.evidence import RunEvidence
from grader.grade.submission import Scan
from grader.results import DeductionResult
from grader.sandbox.protocol import SETUP_NOTES

if TYPE_CHECKING:
    from grader.rubric import Rubric


def banned_libraries(rubric: Rubric, scan: Scan, evidence: RunEvidence | None,
                     ) -> list[DeductionResult]:
    """The banned-library deduction: what the scan found in the graded node's import closure
    (one entry a line, naming every banned name on it) and what the run-time guard saw imported.

    Args:
        rubric: The rubric (its ``banned_libraries`` deduction).
        scan: The scan.
        evidence: The student's run (None when not run).

    Returns:
        The deduction, or none.
    """
    ded = rubric.deduction("banned_libraries")
    if ded is None or ded.points is None:
        return []
    found: list[dict] = []
    by_line: dict[tuple, dict] = {}
    for f in scan.report.get("deducted", []):
        key = (f.get("file"), f.get("line"))
        name = f.get("module")
        if key in by_line:  # several banned names on one line: one entry naming them all
            seen = by_line[key]
            if name and name not in seen["names"]:
                seen["names"].append(name)
            continue
        by_line[key] = {"file": f.get("file"), "line": f.get("line"), "column": f.get("column"),
                        "text": f.get("text"), "rule": f.get("rule_id"),
                        "source": "static scan", "message": f.get("message") or "",
                        "names": [name] if name else []}
        found.append(by_line[key])
    if evidence is not None:
        for g in evidence.guards:
            if g.what == "import-banned":
                found.append({"file": g.file, "line": g.line, "text": g.detail,
                              "rule": "runtime-import", "source": "run-time guard",
                              "message": f"imported at run time: {g.detail}"})
    if not found:
        return []
    mods = sorted({str(e.get("text")) for e in found})[:5]
    reason = "Banned library used: " + "; ".join(mods)
    return [DeductionResult(ded.id, float(ded.points), reason, found)]


def review_items(scan: Scan, checks: list[CheckResult], evidence: RunEvidence | None,
                 notes: list[str], container_review: list[dict[str, Any]],
                 ) -> list[dict[str, Any]]:
    """What a TA reviews: scan findings outside the node's closure, the checks' review items,
    what the guards saw the node do, the grader's notes and frames lost to memory.

    Args:
        scan: The scan.
        checks: The checks' results.
        evidence: The student's run (None when not run).
        notes: The grader's notes.
        container_review: The frames lost to the container's memory.

    Returns:
        The review items, in that order.
    """
    items: list[dict[str, Any]] = []
    for f in scan.report.get("review_findings", []):
        items.append({"item": f"{f.get('file')}:{f.get('line')}", "kind": "scan",
                      "why": f"{f.get('message')} — {f.get('text')}"})
    for res in checks:
        for r in res.review:
            items.append({"kind": res.id, **r})
    if evidence is not None:
        for g in evidence.guards:
            # What the sandbox observed of its own setup is not something the student did.
            if g.what in SETUP_NOTES:
                continue
            if g.what != "import-banned":
                where = f"{g.file}:{g.line}" if g.file else "run"
                items.append({"item": where, "kind": f"guard:{g.what}",
                              "why": f"{'blocked' if g.blocked else 'observed'}: {g.detail}"})
    for n in notes:
        items.append({"item": "grader", "kind": "note", "why": n})
    return items + container_review
