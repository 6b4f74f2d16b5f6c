"""What one grade's steps found, step by step: what the results' metadata and the report are made from."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from grader.checks.base import CheckResult
from grader.grade.recordings import GradedRecording, TimingFrames
from grader.grade.setting import Setting
from grader.grade.student_run import StudentRun
from grader.grade.submission import Intake, Scan
from grader.results import DeductionResult


@dataclass
class Outcome:
    """One grade's outcome: each step's output, as far as the grade went (a submission that
    could not be opened, or holds nothing to grade, stops after intake or the scan)."""

    setting: Setting
    intake: Intake
    scan: Scan = field(default_factory=Scan)
    recordings: dict[str, GradedRecording] = field(default_factory=dict)
    timing: TimingFrames = field(default_factory=TimingFrames)
    run: StudentRun = field(default_factory=StudentRun)
    checks: list[CheckResult] = field(default_factory=list)
    deductions: list[DeductionResult] = field(default_factory=list)
    review: list[dict[str, Any]] = field(default_factory=list)
    output: str = ""  # results.json's ``output``: the grade in a few sentences
