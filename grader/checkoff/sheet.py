"""``grader checkoff``: the printable oral-checkoff sheet for one graded submission."""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml

from grader.checkoff import CheckoffError
from grader.checkoff.facts import ROLE_CHECKS, ROLE_TITLES, Facts, extract_facts
from grader.checkoff.questions import Question, build_questions, load_bank, run_facts
from grader.report.page import env, excerpt, header, style, write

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
    out = []
    for r in q.refs:
        rows = excerpt(sources, r.file, r.line, around=1)
        if r.end > r.line and r.end - r.line <= 2:
            rows = [row for row in excerpt(sources, r.file, r.line, around=r.end - r.line + 1)
                    if r.line - 1 <= row["n"] <= r.end + 1]
        out.append(rows)
    return out


_FRAME_OF = re.compile(r"(?:([\w:.-]+) frame (\d+))|(?:frame (\d+) of ([\w:.-]+))")


def frame_picture(q: Question, pictures: dict[str, Any] | None) -> dict[str, Any] | None:
    """The picture of the frame a question names ("rgbd_bag_2 frame 3"), if one was made."""
    if not pictures:
        return None
    rows = {(p["recording"], int(p["frame"])): p
            for p in (pictures.get("lost") or []) + (pictures.get("rest") or [])}
    for m in _FRAME_OF.finditer(f"{q.text} {q.listen}"):
        rec, frame = (m.group(1), m.group(2)) if m.group(1) else (m.group(4), m.group(3))
        pic = rows.get((rec, int(frame)))
        if pic is not None:
            return pic
    return None


def write_sheet(results: dict[str, Any], run: dict[str, Any], sources: dict[str, str],
                out_dir: Path, *, submission_arg: str = "SUBMISSION", mismatch: str | None = None,
                pictures: dict[str, Any] | None = None) -> Path:
    """Write ``checkoff.html`` and ``checkoff-template.yaml`` into ``out_dir``.

    Args:
        results: The results document.
        run: Run facts (:func:`grader.checkoff.questions.run_facts`).
        sources: The submission's source text by relative path.
        out_dir: The results folder.
        submission_arg: How the sheet names the submission in the record command.
        mismatch: A warning shown on top (the submission is not the one graded).
        pictures: The report's frame pictures; a question about a frame shows its picture.

    Returns:
        The sheet's path.

    Raises:
        CheckoffError: The question bank cannot be read.
    """
    extra = results.get("extra_data") or {}
    facts = extract_facts(sources, extra.get("graded_file"))
    bank = load_bank(bank_path(results))
    questions = build_questions(facts, run, bank, sources)
    qs = [{**q.to_dict(), "refs": q.refs, "excerpts": _excerpts(q, sources),
           "picture": frame_picture(q, pictures)} for q in questions]
    html = env().get_template("checkoff.html.j2").render(
        h=header(results), functions=code_map(facts, run), loops=facts.loops, questions=qs,
        style=style(),
        submission_arg=submission_arg, results_arg=str(out_dir), mismatch=mismatch,
        recorded=extra.get("oral_checkoff"),
    )
    out_dir = Path(out_dir)
    path = out_dir / "checkoff.html"
    write(path, html)
    template = {
        "submission_sha256": extra.get("submission_sha256"),
        "by": "",
        "deduct": 0,
        "note": "",
        "questions": [{"id": q.id, "mark": "explained | partly | not", "note": ""} for q in questions],
    }
    write(out_dir / "checkoff-template.yaml",
           "# Fill in and record with: grader checkoff record SUBMISSION --file THIS_FILE\n"
           + yaml.safe_dump(template, sort_keys=False, allow_unicode=True))
    write(out_dir / "checkoff-questions.json",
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


def _saved_pictures(out_dir: Path) -> dict[str, Any] | None:
    from grader.report.render import REPORT_DATA

    try:
        view = json.loads((Path(out_dir) / REPORT_DATA).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return view.get("pictures") if isinstance(view, dict) else None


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
                           mismatch=mismatch, pictures=_saved_pictures(out_dir))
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
