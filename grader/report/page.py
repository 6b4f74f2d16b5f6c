"""Page building blocks of the report, the checkoff sheet and the truth review.

Templates, filters, the style sheet, source excerpts, the page header and atomic writes live
here so every page is built the same way; pages import this, never each other.
"""

from __future__ import annotations

import datetime as _dt
import math
from pathlib import Path
from typing import Any

import jinja2
from markupsafe import Markup

TEMPLATES = Path(__file__).resolve().parent / "templates"


def env() -> jinja2.Environment:
    """The jinja2 environment of the report's templates, with the number and code filters."""
    e = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATES)),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        trim_blocks=True,
        lstrip_blocks=True,
        undefined=jinja2.ChainableUndefined,
    )
    e.filters["num"] = num
    e.filters["codespans"] = codespans
    e.filters["pct"] = lambda x: "–" if _absent(x) else f"{float(x):.0%}"
    e.filters["cm"] = lambda x: "–" if _absent(x) else f"{float(x) * 100:.1f}"
    return e


def codespans(text: Any) -> Markup:
    """Escape text and show its `backtick` spans as code."""
    parts = str(text).split("`")
    out = []
    for i, p in enumerate(parts):
        esc = str(Markup.escape(p))
        out.append(f"<code>{esc}</code>" if i % 2 and i < len(parts) - 1 else
                   (esc if i % 2 == 0 else "`" + esc))
    return Markup("".join(out))


def _absent(x: Any) -> bool:
    return x is None or isinstance(x, jinja2.Undefined)


def num(x: Any, digits: int = 3) -> str:
    """A number as the pages print it (3 significant digits, yes/no, – when absent)."""
    if _absent(x):
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)):
        if isinstance(x, float) and not math.isfinite(x):
            return str(x)
        return f"{x:.{digits}g}" if isinstance(x, float) else str(x)
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(num(v, digits) for v in x) + "]"
    return str(x)


def excerpt(sources: dict[str, str], file: str | None, line: int | None, around: int = 3
            ) -> list[dict[str, Any]]:
    """Lines around ``file:line`` of the student's source, the line itself marked.

    Args:
        sources: Source text by relative path.
        file: The file.
        line: The 1-based line.
        around: Lines shown before and after.

    Returns:
        ``{n, text, hit}`` rows (empty when the source is not known).
    """
    if not file or not line or file not in sources:
        return []
    lines = sources[file].splitlines()
    if not 0 < int(line) <= len(lines):
        return []
    lo, hi = max(1, int(line) - around), min(len(lines), int(line) + around)
    return [{"n": n, "text": lines[n - 1], "hit": n == int(line)} for n in range(lo, hi + 1)]


def header(results: dict[str, Any]) -> dict[str, Any]:
    """Who and what: submission, hash, file, versions, date, score with bonus and deductions."""
    extra = results.get("extra_data", {}) or {}
    cats = extra.get("categories", {}) or {}
    bonus = sum(float(c.get("score", 0)) for c in cats.values() if c.get("bonus"))
    ded = [d for d in extra.get("deductions", []) or []]
    return {
        "submission": extra.get("submission") or "(unnamed submission)",
        "sha256": extra.get("submission_sha256"),
        "graded_file": extra.get("graded_file"),
        "engine": (extra.get("engine") or {}).get("name"),
        "grader_version": extra.get("grader_version"),
        "rubric": extra.get("rubric"),
        "rubric_version": extra.get("rubric_version"),
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "score": float(results.get("score", 0.0) or 0.0),
        "max_score": extra.get("max_score"),
        "bonus": bonus,
        "bonus_max": extra.get("bonus_max"),
        "deductions": sum(float(d.get("points", 0) or 0) for d in ded),
        "execution_time": results.get("execution_time"),
        "fault": bool(extra.get("grader_fault")),
    }


def style() -> Markup:
    """The pages' style sheet, to inline in a ``<style>`` element (pages stay one file)."""
    return Markup((TEMPLATES / "style.css").read_text(encoding="utf-8"))


def write(path: Path, text: str) -> None:
    """Write a page atomically (a reader never sees half of it)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
