"""What to grade and how: the options one grade runs with (``grader run``, batch, check)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from grader.progress import Progress
from grader.rubric import Rubric


@dataclass
class GradeOptions:
    """What to grade and how."""

    submission: Path
    out: Path
    rubric: Rubric
    bags: Path | None = None
    quick: bool = False  # the bundled 320x180 recordings instead of the 1280x720 default
    commit: str | None = None
    public_only: bool = False  # self-check: public checks, no reference
    use_reference: bool = True  # time the reference beside the student
    frame_cache: Path | None = None  # shared frame cache (batch); default: the user cache
    forbidden_extra: list[Path] = field(default_factory=list)  # e.g. other submissions
    progress: Progress | None = None
    label: str | None = None  # the submission's display name
    on_check: Any = None  # called with each CheckResult as it is scored (partial output)
    # Caps the rubric's limits.submission_seconds (Gradescope: a share of its own deadline).
    submission_seconds: float | None = None
    engine: str | None = None  # the ROS engine (grader.sandbox.engines); None: the rubric's
    # The container's limits (grader.container.ContainerLimits); None: read from the cgroup.
    container: Any = None
