"""The reference's timing: the yardstick the lag check divides the node's cost by, measured alike."""

from __future__ import annotations

import dataclasses
import shutil
from dataclasses import dataclass
from pathlib import Path

from grader.evidence import RunEvidence
from grader.grade.jobs import first_frames, reference_job, timing_tasks
from grader.grade.limits import capped, node_limits
from grader.grade.recordings import TimingFrames
from grader.grade.setting import Setting
from grader.resources import reference_dir
from grader.timing_runs import REFERENCE_RUNS, Subject, first_run

NO_REFERENCE = "No reference solution here: timing uses the plain 0.5x budget."


@dataclass
class ReferenceTiming:
    """The reference's first timing run (``subject``, None when not timed), and why not."""

    subject: Subject | None = None
    skipped: str | None = None  # why it was not timed (to the lag check and the results)
    note: str | None = None  # for the TA: no reference here to time

    @property
    def evidence(self) -> RunEvidence | None:
        """The reference's first timing run's evidence, when it was timed."""
        return self.subject.first if self.subject is not None else None


def reference_file() -> Path:
    """The reference solution the grader times beside the node."""
    return reference_dir() / "cylinder_node.py"


def time_reference(setting: Setting, timing: TimingFrames,
                   timing_ev: RunEvidence) -> ReferenceTiming:
    """Time the reference once on the timing frames, when the lag check needs it.

    The lag check judges the node's cost against the reference's, measured alike on the same
    frames. It is not timed for a node that timed no frame or did no work (nothing earns the
    point then), nor without a lag check or a reference.

    Args:
        setting: The grade's setting.
        timing: The timing frames.
        timing_ev: The student's first timing run.

    Returns:
        The reference's first timing run, or why it was not timed.
    """
    from grader.checks.preprocessing import did_work
    from grader.sandbox.runner import run_job

    opts = setting.opts
    if not any(c.id == "lag" for c in setting.rubric.checks(opts.public_only)):
        return ReferenceTiming(skipped="the rubric has no lag check")
    rec = timing_ev.recordings.get(timing.name or "")
    if rec is None or not rec.frames or not did_work(rec):
        return ReferenceTiming(skipped="no processing to time")
    if timing.frames_dir is None or not opts.use_reference:
        return ReferenceTiming()
    ref = reference_file()
    if not ref.is_file():
        return ReferenceTiming(note=NO_REFERENCE)
    ws = setting.tmp / "reference"
    ws.mkdir(mode=0o700)  # never readable by a student's (nobody) process
    shutil.copy2(ref, ws / "cylinder_node.py")
    job = reference_job(setting, ws, timing_tasks(setting, timing), node_limits(setting))
    setting.progress.step("reference", "timing the reference on the same frames")
    tasks = job.frame_tasks
    subject = first_run(lambda n, cap: run_job(dataclasses.replace(
        job, frame_tasks=first_frames(tasks, n), limits=capped(job.limits, cap))),
        runs=REFERENCE_RUNS)
    return ReferenceTiming(subject)


def missing_reference(setting: Setting, timing: TimingFrames) -> bool:
    """Whether the results must say there is no reference to time (said whether or not it
    was needed: the edition has no reference to scale by)."""
    return (timing.frames_dir is not None and setting.opts.use_reference
            and not reference_file().is_file())
