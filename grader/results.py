"""Gradescope-format ``results.json``: tests, categories, deductions and review items."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from grader import __version__
from grader.checks.base import CheckResult
from grader.rubric import Rubric


@dataclass
class DeductionResult:
    """A deduction applied (points negative) with its evidence."""

    id: str
    points: float
    reason: str
    evidence: list[dict[str, Any]] = field(default_factory=list)


def _round(x: float) -> float:
    # Scores are sums of small rationals; rounding keeps regrades byte-identical.
    return float(round(x + 0.0, 4))


def build_results(
    rubric: Rubric,
    checks: list[CheckResult],
    deductions: list[DeductionResult],
    *,
    meta: dict[str, Any],
    review: list[dict[str, Any]],
    output: str,
    execution_time: float,
    grader_fault: bool = False,
    hidden_visibility: str = "after_published",
) -> dict[str, Any]:
    """Assemble the results document.

    Args:
        rubric: The rubric graded against.
        checks: One result per rubric check (in rubric order).
        deductions: Deductions applied.
        meta: ``graded_file``, ``submission_sha256``, ``submission`` and the like.
        review: Items routed to the TA.
        output: Top-level text.
        execution_time: Seconds the grading took.
        grader_fault: True when the grader itself broke (the student is not charged).
        hidden_visibility: Gradescope visibility for checks the rubric marks hidden.

    Returns:
        A JSON-able dict in Gradescope's format, with ``extra_data``.
    """
    public = {c.id: c.public for c in rubric.checks()}
    tests = [_test(n, res, "visible" if public.get(res.id, True) else hidden_visibility)
             for n, res in enumerate(checks, start=1)]
    categories = _categories(rubric, checks)
    total_tests = sum(r.score for r in checks)
    total_deduct = sum(d.points for d in deductions)
    score = 0.0 if grader_fault else max(0.0, total_tests + total_deduct)
    if not math.isfinite(score):
        score = 0.0
    return {
        "score": _round(score),
        "execution_time": _round(execution_time),
        "output": output,
        "output_format": "text",
        "visibility": "visible",
        "stdout_visibility": "hidden",
        "tests": tests,
        "extra_data": {
            "categories": categories,
            "deductions": [
                {"id": d.id, "points": _round(d.points), "reason": d.reason, "evidence": d.evidence}
                for d in deductions
            ],
            "review": review,
            "max_score": _round(rubric.max_score),
            "bonus_max": _round(rubric.bonus_score),
            "rubric": rubric.id,
            "rubric_version": rubric.version,
            "grader_version": __version__,
            "grader_fault": grader_fault,
            **meta,
        },
    }


def _test(n: int, res: CheckResult, visibility: str) -> dict[str, Any]:
    """One check's entry in Gradescope's ``tests`` list."""
    return {
        "name": res.name,
        "number": f"{n}",
        "score": _round(res.score),
        "max_score": _round(res.max_score),
        "status": res.status,
        "output": res.output,
        "output_format": "text",
        "tags": [res.category, res.id],
        "visibility": visibility,
        "extra_data": {"check": res.id, "category": res.category, "details": res.details,
                       "interpretations": res.interpretations},
    }


def _categories(rubric: Rubric, checks: list[CheckResult]) -> dict[str, dict[str, Any]]:
    """Each category's title, score out of its maximum, and whether it is a bonus."""
    categories: dict[str, dict[str, Any]] = {}
    for cat in rubric.categories:
        got = sum(r.score for r in checks if r.category == cat.id)
        categories[cat.id] = {
            "title": cat.title,
            "score": _round(got),
            "max_score": _round(cat.max_score),
            "bonus": cat.bonus,
        }
    return categories


def write_results(doc: dict[str, Any], out_dir: Path) -> Path:
    """Write ``results.json`` atomically (a reader never sees half a file)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "results.json"
    tmp = out_dir / ".results.json.tmp"
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=False, allow_nan=False) + "\n", "utf-8")
    tmp.replace(path)
    return path


def fault_results(rubric: Rubric | None, why: str, meta: dict[str, Any]) -> dict[str, Any]:
    """The document written when the grader itself failed: no score charged, the reason said."""
    tests = []
    if rubric is not None:
        for n, chk in enumerate(rubric.checks(), start=1):
            tests.append(
                {"name": chk.name, "number": f"{n}", "score": 0.0, "max_score": chk.points,
                 "status": "failed", "tags": [chk.category, chk.id], "visibility": "visible",
                 "output": "Not graded: the grader itself failed (not your fault)."}
            )
    return {
        "score": 0.0,
        "execution_time": 0.0,
        "output": (
            "The grader itself failed while grading this submission. This is not your fault and "
            f"nothing was charged; a TA has been told.\n\nGrader error: {why}"
        ),
        "visibility": "visible",
        "tests": tests,
        "extra_data": {
            "categories": {},
            "deductions": [],
            "review": [{"item": "grader fault", "why": why}],
            "rubric": rubric.id if rubric else None,
            "grader_version": __version__,
            "grader_fault": True,
            **meta,
        },
    }
