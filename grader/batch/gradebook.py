"""The batch's CSVs: ``grades.csv`` for Canvas's gradebook import and ``summary.csv``."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from grader.batch.canvas import Submission
from grader.rubric import Rubric

CANVAS_HEADER = ["Student", "ID", "SIS User ID", "SIS Login ID", "Section"]
GRADED, FAULT, TIMED_OUT = "graded", "grader_fault", "timed_out"


@dataclass
class Outcome:
    """One submission's graded result as the batch outputs see it."""

    sub: Submission
    results: dict[str, Any]

    @property
    def extra(self) -> dict[str, Any]:
        return self.results.get("extra_data") or {}

    @property
    def status(self) -> str:
        """``graded``, ``grader_fault`` or ``timed_out``."""
        if self.extra.get("status") == TIMED_OUT:
            return TIMED_OUT
        if self.extra.get("grader_fault"):
            return FAULT
        return GRADED

    @property
    def score(self) -> float | None:
        """The score, or None when nothing should be entered (fault or timeout)."""
        return float(self.results.get("score", 0.0)) if self.status == GRADED else None

    @property
    def reason(self) -> str:
        if self.status == GRADED:
            return ""
        why = self.extra.get("reason")
        if not why:
            why = next((r.get("why") for r in self.extra.get("review") or []
                        if r.get("item") == "grader fault"), None)
        return str(why or self.results.get("output", ""))[:300]


def _num(x: float | None) -> str:
    if x is None:
        return ""
    return f"{x:.4f}".rstrip("0").rstrip(".") or "0"


def grades_header(assignment_name: str, assignment_id: str) -> list[str]:
    """The header row of Canvas's gradebook import CSV."""
    return [*CANVAS_HEADER, f"{assignment_name} ({assignment_id})"]


def write_grades_csv(
    path: Path, outcomes: list[Outcome], rubric: Rubric, assignment_name: str,
    assignment_id: str,
) -> Path:
    """Write ``grades.csv`` in Canvas's import format.

    A submission the grader could not score (fault or timeout) gets an empty cell, which
    Canvas's import leaves unchanged: nobody is given a zero the grader did not earn.

    Args:
        path: The CSV to write.
        outcomes: One per submission.
        rubric: For the points possible (bonus not included).
        assignment_name: The assignment's title in Canvas.
        assignment_id: The Canvas assignment id.

    Returns:
        The path written.
    """
    with Path(path).open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(grades_header(assignment_name, assignment_id))
        w.writerow(["Points Possible", "", "", "", "", _num(rubric.max_score)])
        for o in sorted(outcomes, key=lambda o: (o.sub.student.name.lower(), o.sub.key)):
            s = o.sub.student
            w.writerow([s.name, s.user_id, s.sis_user_id, s.sis_login_id, s.section,
                        _num(o.score)])
    return Path(path)


def summary_header(rubric: Rubric) -> list[str]:
    """The header row of ``summary.csv``: fixed columns, then categories, then deductions."""
    return (
        ["student", "key", "user_id", "sis_user_id", "section", "status", "late", "score",
         "max_score"]
        + [c.id for c in rubric.categories]
        + [d.id for d in rubric.deductions]
        + ["graded_file", "submission_sha256", "reason"]
    )


def write_summary_csv(path: Path, outcomes: list[Outcome], rubric: Rubric) -> Path:
    """Write ``summary.csv``: one row per student, one column per category and deduction.

    Args:
        path: The CSV to write.
        outcomes: One per submission.
        rubric: The categories and deductions (columns, in rubric order).

    Returns:
        The path written.
    """
    with Path(path).open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(summary_header(rubric))
        for o in sorted(outcomes, key=lambda o: o.sub.key):
            s = o.sub.student
            cats = o.extra.get("categories") or {}
            deds: dict[str, float] = {}
            for d in o.extra.get("deductions") or []:
                deds[d.get("id")] = deds.get(d.get("id"), 0.0) + float(d.get("points", 0.0))
            graded = o.status == GRADED
            row = [s.name, o.sub.key, s.user_id, s.sis_user_id, s.section, o.status,
                   "yes" if o.sub.late else "", _num(o.score), _num(rubric.max_score)]
            row += [_num(cats.get(c.id, {}).get("score")) if graded else "" for c in rubric.categories]
            row += [_num(deds.get(d.id, 0.0)) if graded else "" for d in rubric.deductions]
            row += [o.extra.get("graded_file") or "", o.extra.get("submission_sha256") or "",
                    o.reason.replace("\n", " ")]
            w.writerow(row)
    return Path(path)
