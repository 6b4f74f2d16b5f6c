"""One submission's grade, its steps in order: intake and scan, recordings, the run, checks, review."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from grader.grade import checking, deductions, recordings, student_run, submission
from grader.grade.meta import output_text
from grader.grade.outcome import Outcome
from grader.grade.setting import Setting

if TYPE_CHECKING:
    from grader.options import GradeOptions
    from grader.progress import Progress


def grade_submission(opts: GradeOptions, tmp: Path, progress: Progress,
                     meta: dict[str, Any]) -> Outcome:
    """Grade one submission, step by step.

    Args:
        opts: The options.
        tmp: The grade's temporary folder (the workspace and the worker's folders go there).
        progress: Where each step says what it does.
        meta: The results' metadata, given the submission's hash and graded file on intake.

    Returns:
        Each step's output, the checks scored and the deductions and review made.
    """
    setting = Setting.of(opts, tmp, progress)
    intake = submission.take_in(setting, meta)
    if not intake.opened:
        return _not_opened(setting, intake)
    scan = submission.scan_submission(setting, intake)
    if not intake.located.graded_file:
        return _nothing_to_grade(setting, intake, scan)
    graded = recordings.load_recordings(setting)
    timing = recordings.timing_frames(setting)
    run = student_run.run_student(setting, intake, graded, timing)
    checks = checking.run_checks(setting, scan, run, graded, timing)
    found = deductions.banned_libraries(setting.rubric, scan, run.evidence)
    review = deductions.review_items(scan, checks, run.evidence, run.notes, run.container_review)
    outcome = Outcome(setting, intake, scan, graded, timing, run, checks, found, review)
    outcome.output = output_text(outcome)
    return outcome


def _not_opened(setting: Setting, intake: submission.Intake) -> Outcome:
    """Every check at zero: the submission could not be opened."""
    checks = checking.zero_checks(setting, intake.error or "intake failed")
    return Outcome(setting, intake, checks=checks,
                   review=[{"item": "submission", "why": intake.error}],
                   output=f"The submission could not be opened: {intake.error}")


def _nothing_to_grade(setting: Setting, intake: submission.Intake,
                      scan: submission.Scan) -> Outcome:
    """Every check at zero: no node to grade was found (what the scan found still counts)."""
    why = intake.located.nothing_gradable or "nothing gradable was found"
    checks = checking.zero_checks(setting, why)
    found = deductions.banned_libraries(setting.rubric, scan, None)
    return Outcome(setting, intake, scan, checks=checks, deductions=found,
                   review=deductions.review_items(scan, checks, None, [], []),
                   output=f"Nothing to grade: {why}")
