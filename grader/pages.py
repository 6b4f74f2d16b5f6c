"""Write a graded run's pages: the oral-checkoff sheet, then the report that links it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from grader.errors import GraderError
from grader.report.page import write
from grader.report.render import _jsonable, fault_of, view_of, write_report

CHECKOFF_DATA = "checkoff-data.json"  # run facts for `grader checkoff`


def hue_tests(results: dict[str, Any], sources: dict[str, str]) -> list[dict[str, Any]] | None:
    """The student's hue comparisons (line, text, numbers), for the report's hue strip."""
    from grader.checkoff.facts import extract_facts

    if not sources:
        return None
    try:
        facts = extract_facts(sources, (results.get("extra_data") or {}).get("graded_file"))
    except Exception:  # a report must not fail on an odd source file
        return None
    return [{"line": t["ref"].line, "text": t["ref"].text, "numbers": list(t["numbers"]),
             "bands": _on_circle(t.get("bands"))} for t in facts.hue_tests]


def _on_circle(bands: list[tuple[float, float, bool, bool]] | None) -> list[list[float]] | None:
    # The strip runs 0-360: one-sided bands end at its edges.
    if bands is None:
        return None
    out = [[max(0.0, lo), min(360.0, hi)] for lo, hi, _, _ in bands]
    return [b for b in out if b[1] > b[0]]


def write_pages(results: dict[str, Any], context: dict[str, Any], out_dir: Path) -> Path:
    """Write ``report.html`` and, for a graded submission with sources, ``checkoff.html``.

    Args:
        results: The results document.
        context: ``grader.grade.meta.report_context(outcome)``, or ``{"fault": traceback}``.
        out_dir: The output folder.

    Returns:
        The report's path.
    """
    from grader.checkoff.questions import run_facts
    from grader.checkoff.sheet import write_sheet

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    context = dict(context or {})
    fault = fault_of(results, context)
    if not fault:
        context["hue_tests"] = hue_tests(results, context.get("sources") or {})
    view = view_of(results, context)
    if not fault:
        try:
            facts = run_facts(results, context)
            write(out_dir / CHECKOFF_DATA, json.dumps(_jsonable(facts), allow_nan=False))
            if context.get("sources") and not context.get("public_only"):
                write_sheet(results, facts, context["sources"], out_dir,
                            pictures=view.get("pictures"))
        except GraderError as exc:
            (out_dir / "checkoff-error.txt").write_text(str(exc), encoding="utf-8")
    return write_report(results, view, out_dir, fault)
