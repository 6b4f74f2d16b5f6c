"""``grader checkoff record``: store the TA's oral-checkoff deduction and apply it to the grade."""

from __future__ import annotations

import argparse
import copy
import datetime as _dt
import math
import sys
from pathlib import Path
from typing import Any

import yaml

from grader.checkoff import CheckoffError
from grader.yamlfile import load_yaml

RECORD = "checkoff.yaml"
DEDUCTION_ID = "oral_checkoff"
MARKS = ("explained", "partly", "not")
EXIT_OK, EXIT_USAGE = 0, 2


def load_checkoff(out_dir: Path) -> dict[str, Any] | None:
    """The recorded checkoff beside the results, or None.

    Raises:
        CheckoffError: The file is there but malformed.
    """
    path = Path(out_dir) / RECORD
    if not path.is_file():
        return None
    try:
        doc = load_yaml(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise CheckoffError(f"{path}: cannot read the recorded checkoff: {exc}") from exc
    return validate(doc, str(path))


def validate(doc: Any, where: str = "checkoff") -> dict[str, Any]:
    """Check a checkoff record (or a filled template) and normalize it.

    ``deduct`` (or ``points``) is the size of the deduction: 2 and -2 both take two points off.

    Returns:
        ``{"points": -N, "note", "by", "date", "submission_sha256", "questions"}``.

    Raises:
        CheckoffError: A value is missing or of the wrong kind.
    """
    if not isinstance(doc, dict):
        raise CheckoffError(f"{where}: a checkoff record is a YAML mapping")
    raw = doc.get("deduct", doc.get("points"))
    try:
        n = float(raw if raw is not None else 0)
    except (TypeError, ValueError) as exc:
        raise CheckoffError(f"{where}: deduct must be a number of points, got {raw!r}") from exc
    if not math.isfinite(n):
        raise CheckoffError(f"{where}: deduct must be finite")
    questions = []
    for q in doc.get("questions") or []:
        if not isinstance(q, dict) or "id" not in q:
            raise CheckoffError(f"{where}: each question needs an id")
        mark = q.get("mark")
        if mark is not None and str(mark).strip() not in MARKS:
            mark = None  # the template's "explained | partly | not" left as is
        questions.append({"id": str(q["id"]), "mark": mark, "note": str(q.get("note") or "")})
    return {
        "points": -abs(n),
        "note": str(doc.get("note") or ""),
        "by": str(doc.get("by") or ""),
        "date": str(doc.get("date") or _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d")),
        "submission_sha256": doc.get("submission_sha256") or None,
        "questions": questions,
    }


def apply_checkoff(doc: dict[str, Any], record: dict[str, Any] | None) -> dict[str, Any]:
    """Return a copy of a results document with the oral-checkoff deduction applied.

    A previous oral-checkoff deduction is replaced, never added twice. A record made for a
    different submission (another sha256) is not applied; a review item says so.

    Args:
        doc: The results document.
        record: A validated record (:func:`validate`), or None.

    Returns:
        The new document (score recomputed from tests and deductions, floored at 0).
    """
    out = copy.deepcopy(doc)
    if record is None:
        return out
    extra = out.setdefault("extra_data", {})
    deds = [d for d in extra.get("deductions", []) if d.get("id") != DEDUCTION_ID]
    sha = extra.get("submission_sha256")
    if record.get("submission_sha256") and sha and record["submission_sha256"] != sha:
        extra.setdefault("review", []).append({
            "item": "oral checkoff", "kind": "checkoff",
            "why": f"a checkoff was recorded for another version of this submission "
                   f"(sha256 {str(record['submission_sha256'])[:12]}…); it was not applied"})
        extra["deductions"] = deds
        return out
    pts = float(record.get("points") or 0.0)
    reason = "Oral checkoff" + (f": {record['note']}" if record.get("note") else "")
    evidence = [{"source": "TA", "message": f"{q['id']}: {q.get('mark') or 'not marked'}"
                 + (f" — {q['note']}" if q.get("note") else "")}
                for q in record.get("questions") or []]
    if pts != 0.0 or record.get("note"):
        deds.append({"id": DEDUCTION_ID, "points": round(pts, 4), "reason": reason,
                     "evidence": evidence})
    extra["deductions"] = deds
    extra["oral_checkoff"] = {k: record.get(k) for k in ("points", "note", "by", "date")}
    if extra.get("grader_fault"):
        return out
    tests = sum(float(t.get("score", 0) or 0) for t in out.get("tests", []))
    total = tests + sum(float(d.get("points", 0) or 0) for d in deds)
    out["score"] = float(round(max(0.0, total), 4))
    line = f"Deduction {DEDUCTION_ID}: {pts:g} ({reason})"
    text = "\n".join(ln for ln in str(out.get("output", "")).splitlines()
                     if not ln.startswith(f"Deduction {DEDUCTION_ID}:"))
    out["output"] = (text + "\n" + line).strip() if pts else text
    return out


def save_checkoff(out_dir: Path, record: dict[str, Any]) -> Path:
    """Write ``checkoff.yaml`` atomically beside the results."""
    path = Path(out_dir) / RECORD
    tmp = path.with_name(f".{RECORD}.tmp")
    tmp.write_text("# The oral checkoff as recorded; a regrade keeps it.\n"
                   + yaml.safe_dump(record, sort_keys=False, allow_unicode=True), encoding="utf-8")
    tmp.replace(path)
    return path


def record_checkoff(out_dir: Path, record: dict[str, Any]) -> dict[str, Any]:
    """Store a record, apply it to ``results.json`` (atomically) and re-render the report.

    Returns:
        The new results document.

    Raises:
        CheckoffError: There is no readable results.json.
    """
    from grader.checkoff.sheet import read_results
    from grader.results import write_results

    results = read_results(out_dir)
    extra = results.get("extra_data") or {}
    if not record.get("submission_sha256"):
        record["submission_sha256"] = extra.get("submission_sha256")
    mx = extra.get("max_score")
    if isinstance(mx, (int, float)) and abs(record["points"]) > float(mx) + float(
            extra.get("bonus_max") or 0):
        raise CheckoffError(f"a deduction of {abs(record['points']):g} is more than the "
                            f"{mx:g} points the assignment is worth")
    save_checkoff(out_dir, record)
    new = apply_checkoff(results, record)
    write_results(new, Path(out_dir))
    if (Path(out_dir) / "report.html").exists():
        from grader.report.render import rerender

        rerender(Path(out_dir))
    return new


def cli_record(args: argparse.Namespace) -> int:
    """``grader checkoff record SUBMISSION [--results DIR] --deduct N --note TEXT | --file F``."""
    out_dir = Path(args.results)
    try:
        if args.file:
            try:
                doc = load_yaml(Path(args.file).read_text(encoding="utf-8"))
            except (OSError, yaml.YAMLError) as exc:
                raise CheckoffError(f"{args.file}: cannot read: {exc}") from exc
            record = validate(doc, args.file)
            if args.deduct is not None:
                record["points"] = -abs(float(args.deduct))
            if args.note:
                record["note"] = args.note
        elif args.deduct is None:
            print("grader checkoff record: give --deduct N (0 for none) or --file FILLED.yaml",
                  file=sys.stderr)
            return EXIT_USAGE
        else:
            record = validate({"deduct": args.deduct, "note": args.note})
        new = record_checkoff(out_dir, record)
    except CheckoffError as exc:
        print(f"grader checkoff record: {exc}", file=sys.stderr)
        return EXIT_USAGE
    extra = new.get("extra_data") or {}
    print(f"oral checkoff recorded: {record['points']:g} points; score now "
          f"{new.get('score', 0):g} / {extra.get('max_score', 0):g}")
    print(f"record:  {out_dir / RECORD}")
    print(f"results: {out_dir / 'results.json'}")
    return EXIT_OK


def apply_recorded(doc: dict[str, Any], out_dir: Path) -> dict[str, Any]:
    """Apply the checkoff recorded in ``out_dir`` (if any) to a fresh results document.

    ``grader run`` calls this before writing ``results.json``, so a regrade keeps the TA's
    deduction. A malformed record is not applied and becomes a review item.

    Args:
        doc: The results document just built.
        out_dir: The results folder.

    Returns:
        The document with the checkoff applied (or the review item added).
    """
    try:
        record = load_checkoff(out_dir)
    except CheckoffError as exc:
        out = copy.deepcopy(doc)
        out.setdefault("extra_data", {}).setdefault("review", []).append(
            {"item": "oral checkoff", "kind": "checkoff", "why": f"not applied: {exc}"})
        return out
    return apply_checkoff(doc, record)
