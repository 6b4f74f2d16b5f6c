"""The short terminal summary printed after a run."""

from __future__ import annotations

from pathlib import Path
from typing import Any, TextIO

from rich.console import Console
from rich.table import Table


def print_summary(results: dict[str, Any], results_path: Path, stream: TextIO) -> None:
    """Print per-category scores, deductions and where the report is.

    Args:
        results: The results document.
        results_path: Where ``results.json`` was written.
        stream: Where to print.
    """
    console = Console(file=stream, soft_wrap=True, highlight=False)
    extra = results.get("extra_data", {})
    table = Table(title=f"{extra.get('submission', '')}  ({extra.get('graded_file') or '-'})")
    table.add_column("category")
    table.add_column("score", justify="right")
    for cat in extra.get("categories", {}).values():
        label = cat.get("title", "") + (" (bonus)" if cat.get("bonus") else "")
        table.add_row(label, f"{cat.get('score', 0):g} / {cat.get('max_score', 0):g}")
    for d in extra.get("deductions", []):
        table.add_row(f"deduction: {d['id']}", f"{d['points']:g}")
    table.add_row("total", f"{results.get('score', 0):g} / {extra.get('max_score', 0):g}")
    console.print(table)
    if extra.get("grader_fault"):
        console.print("GRADER FAULT: the grader itself failed; nothing was charged.")
    if extra.get("review"):
        console.print(f"{len(extra['review'])} item(s) routed to the TA for review.")
    report = results_path.parent / "report.html"
    console.print(f"results: {results_path}")
    if report.exists():
        console.print(f"report:  {report}")
