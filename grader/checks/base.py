"""The check interface: context in, a scored result out."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from grader.evidence import RecordingRun, RunEvidence
from grader.recordings.decoded import RecordingTruth


@dataclass
class CheckResult:
    """One scored rubric item (becomes one Gradescope test)."""

    id: str  # rubric check id, e.g. "box_filter"
    category: str  # rubric category id, e.g. "preprocessing"
    name: str  # human title, e.g. "Box filter"
    score: float
    max_score: float
    output: str  # plain words: what was measured, the threshold, why this score
    details: dict[str, Any] = field(default_factory=dict)  # JSON-able evidence for the report
    review: list[dict[str, Any]] = field(default_factory=list)  # {"item", "why"} for the TA
    interpretations: list[dict[str, Any]] = field(default_factory=list)  # how returns were read

    @property
    def status(self) -> str:
        return "passed" if self.score >= self.max_score - 1e-9 else "failed"


@dataclass
class CheckContext:
    """Everything a check may look at. Built by the harness; read-only for checks."""

    run: RunEvidence  # the student's run (validated)
    truths: dict[str, RecordingTruth]  # graded recordings by name (inputs, truth, point labels)
    scan: dict[str, Any] = field(default_factory=dict)  # the static scan's report, as a dict
    reference_timing: RecordingRun | None = None  # the reference timed on the timing recording
    timing_recording: str | None = None  # name of the timing recording in run.recordings
    timing_stamps: list[int] = field(default_factory=list)  # header stamps of its frames
    public_only: bool = False  # self-check: no truth-dependent hidden detail in outputs
    seed: int = 0  # the rubric's seed: probe inputs are rebuilt from it
    timing_params: dict[str, Any] = field(default_factory=dict)  # the rubric's timing section


CheckFn = Callable[[CheckContext, dict[str, Any]], CheckResult]

# check id -> function; filled by each category module with @register.
REGISTRY: dict[str, CheckFn] = {}


def register(check_id: str) -> Callable[[CheckFn], CheckFn]:
    """Register a check function under its rubric id."""

    def deco(fn: CheckFn) -> CheckFn:
        REGISTRY[check_id] = fn
        return fn

    return deco
