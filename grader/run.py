"""``grader run``: one submission from intake to ``results.json``."""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from grader import __version__
from grader.cache import in_use
from grader.checks.base import CheckResult
from grader.errors import GraderError
from grader.evidence import RunEvidence
from grader.options import GradeOptions
from grader.progress import Progress
from grader.results import (
    build_results,
    fault_results,
    write_results,
)
from grader.rubric import RubricError, load_rubric
from grader.spill import spilling

EXIT_OK, EXIT_USAGE, EXIT_FAULT = 0, 2, 3


@dataclass
class Graded:
    """The outcome of grading one submission."""

    results: dict[str, Any]
    results_path: Path
    checks: list[CheckResult]
    evidence: RunEvidence | None
    context: dict[str, Any]
    grader_fault: bool


def _check_modules() -> None:
    # Importing a category module registers its checks.
    from grader.checks import (  # noqa: F401
        cylinders,
        labeling,
        planes,
        preprocessing,
        ros_integration,
    )


def grade(opts: GradeOptions) -> Graded:
    """Grade one submission and write ``results.json`` (and the report) into ``opts.out``.

    Args:
        opts: The options.

    Returns:
        What was graded. A grader fault is caught and written as a fault result.
    """
    from grader.grade import steps  # the heavy imports live there

    started = time.monotonic()
    progress = opts.progress or Progress.for_stream(sys.stderr)
    opts.out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="grader-run-"))
    # Traversable, not listable: a worker that drops to nobody must reach its workspace here.
    tmp.chmod(0o711)
    meta: dict[str, Any] = {
        "submission": opts.label or opts.submission.name,
        "graded_file": None,
        "submission_sha256": None,
    }
    try:
        # The grade's large arrays (published clouds, what the checks derive per frame) live
        # in files under tmp, mapped, until the report is written (grader.spill).
        # The cache is held while the grade reads it: `grader cache prune` waits for it.
        with in_use(), spilling(tmp):
            graded = _grade(opts, steps, tmp, progress, meta, started)
            _render_report(graded, opts)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return graded


def _grade(opts: GradeOptions, steps: Any, tmp: Path, progress: Progress,
           meta: dict[str, Any], started: float) -> Graded:
    """The grade's steps and ``results.json``; a grader fault written as a fault result."""
    from grader.grade.meta import extra_meta, report_context

    try:
        _check_modules()
        outcome = steps.grade_submission(opts, tmp, progress, meta)
        doc = build_results(
            opts.rubric,
            outcome.checks,
            outcome.deductions,
            meta=meta | extra_meta(outcome),
            review=outcome.review,
            output=outcome.output,
            execution_time=time.monotonic() - started,
        )
        from grader.checkoff.record import apply_recorded

        doc = apply_recorded(doc, opts.out)  # a regrade keeps the TA's recorded checkoff
        path = write_results(doc, opts.out)
        graded = Graded(doc, path, outcome.checks, outcome.run.evidence,
                        report_context(outcome), False)
    except Exception as exc:  # the grader broke: say so, charge nothing
        why = f"{type(exc).__name__}: {exc}"
        tb = traceback.format_exc()
        doc = fault_results(opts.rubric, why, meta | {"grader_traceback": tb.splitlines()[-12:]})
        doc["execution_time"] = round(time.monotonic() - started, 4)
        path = write_results(doc, opts.out)
        graded = Graded(doc, path, [], None, {"fault": tb}, True)
    return graded


def _render_report(graded: Graded, opts: GradeOptions) -> None:
    try:
        from grader.pages import write_pages
    except ImportError:
        return
    try:
        write_pages(graded.results, graded.context, opts.out)
    except Exception as exc:  # a report bug must never lose the grade already written
        (opts.out / "report-error.txt").write_text(
            f"report rendering failed: {type(exc).__name__}: {exc}\n{traceback.format_exc()}",
            encoding="utf-8",
        )


def engine_problem(opts: GradeOptions) -> str | None:
    """Why the engine ``opts`` asks for (or its rubric's) cannot run here, or None."""
    from grader.sandbox.engines import EngineError, check_engine

    try:
        check_engine(opts.engine or opts.rubric.engine)
    except EngineError as exc:
        return str(exc)
    return None


def cli_run(args: argparse.Namespace) -> int:
    """``grader run SUBMISSION [--out DIR] [--rubric FILE] [--bags DIR] [--quick] [--commit REV]``."""
    src = Path(args.submission)
    if not src.exists():
        print(f"grader run: {src}: no such file or folder", file=sys.stderr)
        return EXIT_USAGE
    if args.commit and not src.is_dir():
        print(f"grader run: --commit needs a git checkout folder, got {src}", file=sys.stderr)
        return EXIT_USAGE
    if Path(args.out).exists() and not Path(args.out).is_dir():
        print(f"grader run: --out {args.out}: exists and is not a folder", file=sys.stderr)
        return EXIT_USAGE
    if args.bags and not Path(args.bags).is_dir():
        print(f"grader run: --bags {args.bags}: not a folder", file=sys.stderr)
        return EXIT_USAGE
    try:
        rubric = load_rubric(args.rubric)
    except RubricError as exc:
        print(f"grader run: {exc}", file=sys.stderr)
        return EXIT_USAGE
    opts = GradeOptions(
        submission=src,
        out=Path(args.out),
        rubric=rubric,
        bags=Path(args.bags) if args.bags else None,
        quick=bool(getattr(args, "quick", False)),
        commit=args.commit,
        public_only=bool(getattr(args, "public_only", False)),
        use_reference=not getattr(args, "no_reference", False),
        frame_cache=Path(args.frame_cache) if getattr(args, "frame_cache", None) else None,
        forbidden_extra=[Path(p).resolve() for p in getattr(args, "forbid", [])],
        label=getattr(args, "label", None),
        engine=getattr(args, "engine", None),
    )
    mem, cpus = getattr(args, "share_memory_mb", None), getattr(args, "share_cpus", None)
    if mem is not None and cpus is not None:
        from grader.container import read_limits

        # One of a batch's grades side by side: its share, not the whole container.
        opts.container = read_limits().share(mem, cpus)
    why = engine_problem(opts)
    if why:
        print(f"grader run: {why}", file=sys.stderr)
        return EXIT_USAGE
    try:
        graded = grade(opts)
    except GraderError as exc:
        print(f"grader run: {exc}", file=sys.stderr)
        return EXIT_FAULT
    from grader.summary import print_summary

    print_summary(graded.results, graded.results_path, sys.stdout)
    if opts.frame_cache is None:  # a batch's child shares its batch's cache: never pruned here
        from grader.cache import mb, prune_after_grade

        res = prune_after_grade(None)  # only when $GRADER_CACHE_MAX sets a cap
        if res is not None and res.removed:
            print(f"cache: {mb(res.before)} -> {mb(res.after)} (kept within {mb(res.cap)})")
    return EXIT_FAULT if graded.grader_fault else EXIT_OK


__all__ = ["GradeOptions", "Graded", "grade", "cli_run", "__version__"]
