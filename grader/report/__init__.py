"""The HTML report: one self-contained page per graded submission."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def render_report(results: dict[str, Any], context: dict[str, Any], out_dir: Path) -> Path:
    """Write ``report.html`` for a graded submission.

    Args:
        results: The results document (as written to ``results.json``).
        context: ``grader.grade.meta.report_context(outcome)``: evidence, truths, checks,
            scan report, student sources, timing data (or ``{"fault": traceback}``).
        out_dir: The output folder.

    Returns:
        The report's path.
    """
    from grader.report.render import render

    return render(results, context, out_dir)
