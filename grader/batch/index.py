"""``DIR/index.html``: the class at a glance, linking each student's report."""

from __future__ import annotations

import statistics
from collections import Counter
from html import escape
from pathlib import Path

import jinja2

from grader.batch.gradebook import FAULT, GRADED, TIMED_OUT, Outcome
from grader.rubric import Rubric

STATUS_TEXT = {GRADED: "graded", FAULT: "grader fault", TIMED_OUT: "timed out"}
TOP_FAILED = 10


def _fmt(x: float) -> str:
    return f"{x:.2f}".rstrip("0").rstrip(".") or "0"


def histogram_svg(scores: list[float], top: float, width: int = 640, height: int = 180) -> str:
    """An inline SVG bar chart of scores in one-point bins from 0 to ``top``.

    Args:
        scores: The scores.
        top: The highest possible score (bonus included).
        width: Pixels.
        height: Pixels.

    Returns:
        The ``<svg>`` element as text.
    """
    nbins = max(1, int(top + 0.999))
    counts = [0] * nbins
    for s in scores:
        counts[min(nbins - 1, max(0, int(s)))] += 1
    peak = max(counts) or 1
    pad, axis = 24, 20
    bw = (width - 2 * pad) / nbins
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height + axis}" '
             f'role="img" aria-label="score histogram">']
    for i, c in enumerate(counts):
        h = (height - 20) * c / peak
        x = pad + i * bw
        y = height - h
        lo, hi = i, i + 1
        label = f"{lo}–{hi}" + (" (inclusive)" if i == nbins - 1 else "")
        parts.append(f'<rect x="{x + 1:.1f}" y="{y:.1f}" width="{bw - 2:.1f}" height="{h:.1f}" '
                     f'fill="#4a7bd0"><title>{escape(label)}: {c}</title></rect>')
        if c:
            parts.append(f'<text x="{x + bw / 2:.1f}" y="{y - 4:.1f}" font-size="11" '
                         f'text-anchor="middle">{c}</text>')
        parts.append(f'<text x="{x + bw / 2:.1f}" y="{height + 14}" font-size="11" '
                     f'text-anchor="middle">{lo}</text>')
    parts.append(f'<line x1="{pad}" y1="{height}" x2="{width - pad}" y2="{height}" '
                 'stroke="#444"/></svg>')
    return "".join(parts)


def index_context(outcomes: list[Outcome], rubric: Rubric) -> dict:
    """The numbers the index shows (also used by tests)."""
    graded = [o for o in outcomes if o.status == GRADED]
    scores = [float(o.results.get("score", 0.0)) for o in graded]
    cats = []
    for c in rubric.categories:
        vals = [float((o.extra.get("categories") or {}).get(c.id, {}).get("score", 0.0))
                for o in graded]
        avg = sum(vals) / len(vals) if vals else 0.0
        cats.append({"id": c.id, "title": c.title, "bonus": c.bonus, "avg": _fmt(avg),
                     "max": _fmt(c.max_score),
                     "pct": round(100 * avg / c.max_score) if c.max_score else 0})
    failed: Counter = Counter()
    names = {}
    titles = {c.id: c.title for c in rubric.categories}
    for o in graded:
        for t in o.results.get("tests", []):
            if t.get("status") == "failed":
                tags = t.get("tags") or ["", t.get("name")]
                key = tags[-1]
                failed[key] += 1
                cat = tags[0] if tags else ""
                names[key] = (t.get("name", key), titles.get(cat, cat))
    rows, problems = [], []
    for o in sorted(outcomes, key=lambda o: (o.sub.student.name.lower(), o.sub.key)):
        r = {"name": o.sub.student.name, "key": o.sub.key, "user_id": o.sub.student.user_id,
             "status": o.status, "status_text": STATUS_TEXT[o.status], "late": o.sub.late,
             "score": _fmt(o.score) if o.score is not None else "—",
             "graded_file": o.extra.get("graded_file") or "",
             "checkoff": False, "reason": o.reason}
        rows.append(r)
        if o.status != GRADED:
            problems.append(r)
    return {
        "title": rubric.title,
        "max_score": _fmt(rubric.max_score),
        "counts": {"total": len(outcomes), GRADED: len(graded),
                   FAULT: sum(o.status == FAULT for o in outcomes),
                   TIMED_OUT: sum(o.status == TIMED_OUT for o in outcomes)},
        "stats": {"mean": _fmt(statistics.mean(scores)),
                  "median": _fmt(statistics.median(scores))} if scores else None,
        "histogram": histogram_svg(scores, rubric.max_score + rubric.bonus_score),
        "categories": cats,
        "failed": [{"id": k, "name": names[k][0], "category": names[k][1], "count": n}
                   for k, n in failed.most_common(TOP_FAILED)],
        "problems": problems,
        "rows": rows,
    }


def write_index(
    path: Path, outcomes: list[Outcome], rubric: Rubric, similarity: str | None = None,
    notes: list[str] | None = None,
) -> Path:
    """Write the class overview page.

    Args:
        path: ``DIR/index.html``.
        outcomes: One per submission.
        rubric: For titles and maxima.
        similarity: The similarity page's file name, when there is one.
        notes: Lines shown at the top (what the batch could not do).

    Returns:
        The path written.
    """
    ctx = index_context(outcomes, rubric)
    for r in ctx["rows"]:
        r["checkoff"] = (Path(path).parent / r["key"] / "checkoff.html").exists()
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(Path(__file__).parent / "templates")),
        autoescape=True,
    )
    html = env.get_template("index.html.j2").render(**ctx, similarity=similarity,
                                                     notes=notes or [])
    Path(path).write_text(html, encoding="utf-8")
    return Path(path)
