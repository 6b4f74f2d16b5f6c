"""``grader checkoff``: the printable oral-checkoff sheet for one graded submission."""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml
from markupsafe import Markup

from grader.checkoff import CheckoffError
from grader.checkoff.facts import ROLE_CHECKS, ROLE_TITLES, Facts, extract_facts
from grader.checkoff.questions import Question, build_questions, load_bank, run_facts

SOURCE_CAP = 400_000
EXIT_OK, EXIT_USAGE, EXIT_FAULT = 0, 2, 3


def bank_path(results: dict[str, Any]) -> Path:
    """The question bank of the rubric the results were graded with."""
    from grader.resources import rubrics_dir
    from grader.rubric import RubricError, load_rubric

    rid = (results.get("extra_data") or {}).get("rubric") or "assignment1"
    try:
        rubric = load_rubric(rid)
        if rubric.questions is not None and Path(rubric.questions).is_file():
            return Path(rubric.questions)
    except RubricError:
        pass
    return rubrics_dir() / "assignment1" / "questions.yaml"


def code_map(facts: Facts, run: dict[str, Any]) -> list[dict[str, Any]]:
    """Each function: line range, length, and what the grader observed of it."""
    checks = run.get("checks") or {}
    rows = []
    for f in facts.functions:
        if f.name.startswith("__") and f.name != "__init__":
            continue
        observed = []
        flag = False
        if f.stub:
            observed.append("a stub left as pass")
            flag = True
        elif not f.called:
            observed.append("never called")
            flag = f.role is not None
        chk = ROLE_CHECKS.get(f.role or "")
        if chk and chk in checks and not f.stub:
            c = checks[chk]
            state = "passed" if c.get("status") == "passed" else "failed"
            observed.append(f"{chk} {state} ({c.get('score', 0):g}/{c.get('max', 0):g})")
            flag = flag or state == "failed"
        loops = [lp for lp in facts.loops if lp.get("function") == f.qualname]
        if loops:
            observed.append("Python loop over points on line " + ", ".join(
                str(lp["ref"].line) for lp in loops))
            flag = True
        rows.append({"qualname": f.qualname, "title": ROLE_TITLES.get(f.role or "", ""),
                     "file": f.file, "line": f.line, "end": f.end, "length": f.length,
                     "observed": "; ".join(observed) or "—", "flag": flag})
    return rows


def _excerpts(q: Question, sources: dict[str, str]) -> list[list[dict[str, Any]]]:
    from grader.report.render import excerpt

    out = []
    for r in q.refs:
        rows = excerpt(sources, r.file, r.line, around=1)
        if r.end > r.line and r.end - r.line <= 2:
            rows = [row for row in excerpt(sources, r.file, r.line, around=r.end - r.line + 1)
                    if r.line - 1 <= row["n"] <= r.end + 1]
        out.append(rows)
    return out


def write_sheet(results: dict[str, Any], run: dict[str, Any], sources: dict[str, str],
                out_dir: Path, *, submission_arg: str = "SUBMISSION", mismatch: str | None = None
                ) -> Path:
    """Write ``checkoff.html`` and ``checkoff-template.yaml`` into ``out_dir``.

    Args:
        results: The results document.
        run: Run facts (:func:`grader.checkoff.questions.run_facts`).
        sources: The submission's source text by relative path.
        out_dir: The results folder.
        submission_arg: How the sheet names the submission in the record command.
        mismatch: A warning shown on top (the submission is not the one graded).

    Returns:
        The sheet's path.

    Raises:
        CheckoffError: The question bank cannot be read.
    """
    from grader.report.render import TEMPLATES, _env, _write, header

    extra = results.get("extra_data") or {}
    facts = extract_facts(sources, extra.get("graded_file"))
    bank = load_bank(bank_path(results))
    questions = build_questions(facts, run, bank, sources)
    qs = [{**q.to_dict(), "refs": q.refs, "excerpts": _excerpts(q, sources)} for q in questions]
    html = _env().get_template("checkoff.html.j2").render(
        h=header(results), functions=code_map(facts, run), loops=facts.loops, questions=qs,
        style=Markup((TEMPLATES / "style.css").read_text(encoding="utf-8")),
        submission_arg=submission_arg, results_arg=str(out_dir), mismatch=mismatch,
        recorded=extra.get("oral_checkoff"),
    )
    out_dir = Path(out_dir)
    path = out_dir / "checkoff.html"
    _write(path, html)
    template = {
        "submission_sha256": extra.get("submission_sha256"),
        "by": "",
        "deduct": 0,
        "note": "",
        "questions": [{"id": q.id, "mark": "explained | partly | not", "note": ""} for q in questions],
    }
    _write(out_dir / "checkoff-template.yaml",
           "# Fill in and record with: grader checkoff record SUBMISSION --file THIS_FILE\n"
           + yaml.safe_dump(template, sort_keys=False, allow_unicode=True))
    _write(out_dir / "checkoff-questions.json",
           json.dumps([q.to_dict() for q in questions], indent=1))
    return path


def read_results(out_dir: Path) -> dict[str, Any]:
    """Read ``results.json`` from a results folder.

    Raises:
        CheckoffError: It is missing or not JSON.
    """
    path = Path(out_dir) / "results.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise CheckoffError(f"{path}: no results here; run `grader run SUBMISSION --out "
                            f"{out_dir}` first") from exc
    except (OSError, json.JSONDecodeError) as exc:
        raise CheckoffError(f"{path}: cannot read: {exc}") from exc


def submission_sources(submission: Path, tmp: Path) -> tuple[dict[str, str], str | None, str]:
    """Open a submission the way ``grader run`` does and read its Python sources.

    Returns:
        ``(sources, graded_file, sha256)``.
    """
    from grader.intake import IntakeError, open_submission
    from grader.intake.locate import locate

    try:
        ws = open_submission(submission, tmp / "ws")
    except IntakeError as exc:
        raise CheckoffError(f"cannot open {submission}: {exc}") from exc
    located = locate(ws)
    sources: dict[str, str] = {}
    total = 0
    for p in sorted(ws.root.rglob("*.py")):
        rel = p.relative_to(ws.root).as_posix()
        try:
            text = p.read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        total += len(text)
        if total > SOURCE_CAP * 4:
            break
        sources[rel] = text[:SOURCE_CAP]
    return sources, located.graded_file, ws.sha256


def cli_checkoff(args: argparse.Namespace) -> int:
    """``grader checkoff SUBMISSION [--results DIR]``: write ``DIR/checkoff.html``."""
    out_dir = Path(args.results)
    sub = Path(args.submission)
    if not sub.exists():
        print(f"grader checkoff: {sub}: no such file or folder", file=sys.stderr)
        return EXIT_USAGE
    tmp = Path(tempfile.mkdtemp(prefix="grader-checkoff-"))
    try:
        results = read_results(out_dir)
        sources, graded, sha = submission_sources(sub, tmp)
        extra = results.get("extra_data") or {}
        mismatch = None
        if extra.get("submission_sha256") and sha != extra["submission_sha256"]:
            mismatch = (f"This submission (sha256 {sha[:12]}…) is not the one graded in "
                        f"{out_dir} (sha256 {str(extra['submission_sha256'])[:12]}…). "
                        "Regrade it before holding the checkoff.")
            print(f"grader checkoff: warning: {mismatch}", file=sys.stderr)
        if graded and not extra.get("graded_file"):
            results.setdefault("extra_data", {})["graded_file"] = graded
        data = out_dir / "checkoff-data.json"
        try:
            run = json.loads(data.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            run = run_facts(results, {"sources": sources})
        path = write_sheet(results, run, sources, out_dir, submission_arg=str(sub),
                           mismatch=mismatch)
    except CheckoffError as exc:
        print(f"grader checkoff: {exc}", file=sys.stderr)
        return EXIT_USAGE
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if (out_dir / "report.html").exists():
        from grader.report.render import rerender

        rerender(out_dir)  # so the report links the sheet
    print(f"checkoff sheet: {path}")
    return EXIT_OK
