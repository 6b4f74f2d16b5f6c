"""The short terminal summary printed after a run."""

from __future__ import annotations

from pathlib import Path
from typing import Any, TextIO

from rich.console import Console
from rich.table import Table


def _pts(x: Any) -> str:
    try:
        return f"{float(x):g}"
    except (TypeError, ValueError):
        return "?"


def print_summary(results: dict[str, Any], results_path: Path, stream: TextIO) -> None:
    """Print per-category scores, deductions and where the results and the report are.

    Colour and box drawing only on a terminal; plain text when ``stream`` is a pipe or a file.

    Args:
        results: The results document.
        results_path: Where ``results.json`` was written.
        stream: Where to print.
    """
    try:
        tty = stream.isatty()
    except (AttributeError, ValueError):
        tty = False
    console = Console(file=stream, soft_wrap=True, highlight=False, force_terminal=tty,
                      no_color=not tty, width=None if tty else 100)
    extra = results.get("extra_data", {}) or {}
    title = f"{extra.get('submission', '')}  ({extra.get('graded_file') or 'no graded file'})"
    if extra.get("grader_fault"):
        console.print(title)
        console.print("NOT GRADED: the grader itself failed; nothing was charged. "
                      "Regrade once the grader is fixed.")
        why = (extra.get("review") or [{}])[0].get("why")
        if why:
            console.print(f"grader error: {why}")
    else:
        table = Table(title=title)
        table.add_column("category")
        table.add_column("score", justify="right")
        for cat in (extra.get("categories") or {}).values():
            label = str(cat.get("title", ""))
            if cat.get("bonus") and "bonus" not in label.lower():
                label += " (bonus)"
            table.add_row(label, f"{_pts(cat.get('score', 0))} / {_pts(cat.get('max_score', 0))}")
        for d in extra.get("deductions", []) or []:
            table.add_row(f"deduction: {d.get('id')}", _pts(d.get("points")))
        table.add_row("total", f"{_pts(results.get('score', 0))} / {_pts(extra.get('max_score', 0))}",
                      style="bold")
        console.print(table)
    if extra.get("review"):
        console.print(f"{len(extra['review'])} item(s) routed to the TA for review (see the report).")
    console.print(f"results: {results_path}")
    out = results_path.parent
    if (out / "report.html").exists():
        console.print(f"report:  {out / 'report.html'}")
    elif (out / "report-error.txt").exists():
        console.print(f"report:  not written, see {out / 'report-error.txt'}")
    if (out / "checkoff.html").exists():
        console.print(f"checkoff sheet: {out / 'checkoff.html'}")
