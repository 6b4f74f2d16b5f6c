"""The checks step: every rubric check scored on the evidence and the frames judged."""

from __future__ import annotations

import time

from grader.checks.base import REGISTRY, CheckContext, CheckResult
from grader.evidence import RunEvidence
from grader.grade.judged import graded_truths
from grader.grade.recordings import GradedRecording, TimingFrames
from grader.grade.setting import Setting
from grader.grade.student_run import StudentRun
from grader.grade.submission import Scan


def run_checks(setting: Setting, scan: Scan, run: StudentRun,
               recordings: dict[str, GradedRecording], timing: TimingFrames,
               ) -> list[CheckResult]:
    """Score every check of the rubric, in rubric order.

    Args:
        setting: The grade's setting (``opts.on_check`` is called with each result).
        scan: The scan.
        run: The student's run.
        recordings: The recordings graded on.
        timing: The timing frames.

    Returns:
        The results, each score within its check's points.

    Raises:
        KeyError: A rubric check has no implementation.
    """
    t0 = time.monotonic()
    ctx = _context(setting, scan, run, recordings, timing)
    results = []
    for spec in setting.rubric.checks(setting.opts.public_only):
        fn = REGISTRY.get(spec.id)
        if fn is None:
            raise KeyError(f"rubric check {spec.id!r} has no implementation")
        setting.progress.step("check", spec.name)
        t1 = time.monotonic()
        res = fn(ctx, dict(spec.params))
        setting.timed(f"check:{spec.id}", t1)
        res.id, res.category, res.max_score = spec.id, spec.category, spec.points
        res.name = spec.name
        res.score = float(min(max(res.score, 0.0), spec.points))
        results.append(res)
        on_check = getattr(setting.opts, "on_check", None)
        if on_check is not None:  # e.g. Gradescope's partial results.json
            on_check(res)
    setting.timed("checks", t0)
    return results


def _context(setting: Setting, scan: Scan, run: StudentRun,
             recordings: dict[str, GradedRecording], timing: TimingFrames) -> CheckContext:
    rubric = setting.rubric
    ref = run.reference.evidence
    ref_timing = ref.recordings.get(timing.name) if ref is not None and timing.name else None
    return CheckContext(
        run=run.evidence or RunEvidence(),
        truths=graded_truths(run, recordings),
        scan=scan.report,
        reference_timing=ref_timing,
        timing_recording=timing.name,
        timing_stamps=timing.stamps,
        public_only=setting.opts.public_only,
        seed=rubric.seed,
        timing_params={**rubric.timing, "ros": rubric.ros,
                       "reference_skipped": run.reference.skipped},
    )


def zero_checks(setting: Setting, why: str) -> list[CheckResult]:
    """Every check at zero, with why nothing was graded."""
    return [
        CheckResult(spec.id, spec.category, spec.name, 0.0, spec.points, f"Not graded: {why}")
        for spec in setting.rubric.checks(setting.opts.public_only)
    ]
