"""The grade's steps as the benches wrap them: ``grader.grade``'s step functions (or, in code
from before them, the ``grader.pipeline.Pipeline`` methods of the same steps)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

STEPS = ("intake", "scan", "load_recordings", "timing_frames", "run_student", "run_reference",
         "run_checks")


def holders() -> dict[str, tuple[Any, str]]:
    """Per step of :data:`STEPS`, the object and attribute the grade calls it by."""
    try:
        from grader.grade import checking, recordings, reference, student_run, submission
    except ImportError:  # the code before the grade's steps
        from grader.pipeline import Pipeline

        return {step: (Pipeline, step) for step in STEPS}
    return {"intake": (submission, "take_in"), "scan": (submission, "scan_submission"),
            "load_recordings": (recordings, "load_recordings"),
            "timing_frames": (recordings, "timing_frames"),
            "run_student": (student_run, "run_student"),
            "run_reference": (reference, "time_reference"),
            "run_checks": (checking, "run_checks")}


def wrap(step: str, make: Callable[[Callable], Callable]) -> None:
    """Put ``make(the step)`` where the grade calls ``step``."""
    holder, attr = holders()[step]
    setattr(holder, attr, make(getattr(holder, attr)))


def graded_frames(step_args: tuple, returned: Any) -> int:
    """Frames of the graded recordings, after ``load_recordings`` (its arguments, its return)."""
    recs = returned if isinstance(returned, dict) else step_args[0].recordings
    return sum(len(r.truth.frames) for r in recs.values())


def wrap_checks(make: Callable[[str, Callable], Callable]) -> None:
    """Put ``make(check id, the check)`` in place of every registered check as the checks
    step begins (the category modules register them on import)."""
    from grader.checks.base import REGISTRY

    def checks_step(fn: Callable) -> Callable:
        def wrapper(*a: Any, **k: Any) -> Any:
            for cid, check in list(REGISTRY.items()):
                REGISTRY[cid] = make(cid, check)
            return fn(*a, **k)
        return wrapper

    wrap("run_checks", checks_step)
