"""The student's run in three phases (timing, probes, recordings), each job's time from one ``Budget``."""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from grader.container import memory_failures
from grader.evidence import ProbeSpec, RunEvidence
from grader.grade import reference
from grader.grade.budget import Budget, RecordingsTime
from grader.grade.jobs import (
    first_frames,
    probe_specs,
    recording_tasks,
    student_job,
    timing_tasks,
)
from grader.grade.limits import (
    capped,
    node_limits,
    probe_limits,
    recordings_limits,
    timing_limits,
)
from grader.grade.merge import budget_cut, merge_probes, merge_timing, never_started
from grader.grade.recordings import GradedRecording, TimingFrames, first_frame_colours
from grader.grade.setting import Setting
from grader.grade.submission import Intake
from grader.sampling import SamplePlan
from grader.sandbox.protocol import frame_files
from grader.timing_runs import Subject, first_run, repeat_timing


@dataclass
class StudentRun:
    """What the student's run gave the checks and the report.

    ``evidence`` is the recordings' run with the timing and probe runs' merged in (None when
    the node was never run); ``budget_cut`` per recording the positions the time budget cut
    (not judged); ``container_review`` the frames lost to the container's memory, for a TA.
    """

    evidence: RunEvidence | None = None
    reference: reference.ReferenceTiming = field(default_factory=reference.ReferenceTiming)
    sampling: SamplePlan | None = None
    budget_cut: dict[str, list[int]] = field(default_factory=dict)
    container_review: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # for the TA (the review)
    budget: Budget | None = None


@dataclass
class _Timed:
    """The timing phase: the student's first timing run (None: no timing frames) and the
    reference's."""

    student: RunEvidence | None = None
    reference: reference.ReferenceTiming = field(default_factory=reference.ReferenceTiming)


def run_student(setting: Setting, intake: Intake, recordings: dict[str, GradedRecording],
                timing: TimingFrames) -> StudentRun:
    """Run the node: the timing frames, the probes, then the recordings (a sample if slow).

    The timing run measures the node's speed; from it :func:`grader.sampling.plan_sample`
    decides whether every frame of the recordings fits in what is left of the submission's
    budget, or which even sample does. The probes (method calls on test points) run in a job
    of their own before the recordings, so a node too slow for its frames still has every
    method graded; each recording gets its share of the time left, so one that runs slower
    than planned cannot take the frames of the next.

    Args:
        setting: The grade's setting.
        intake: The submission, its node located.
        recordings: The recordings graded on.
        timing: The timing frames.

    Returns:
        The run.
    """
    t0 = time.monotonic()
    limits = node_limits(setting)
    budget = Budget(limits.submission_seconds, t0)
    run = _phases(setting, intake, recordings, timing, limits, budget)
    setting.timed("student", budget.origin)
    if reference.NO_REFERENCE not in run.notes and reference.missing_reference(setting, timing):
        run.notes.append(reference.NO_REFERENCE)
    return run


def _phases(setting: Setting, intake: Intake, recordings: dict[str, GradedRecording],
            timing: TimingFrames, limits: Any, budget: Budget) -> StudentRun:
    oom_kills = setting.container.oom_kills()
    timed = _timing(setting, intake, timing, limits, budget)
    run = StudentRun(reference=timed.reference, budget=budget,
                     notes=[timed.reference.note] if timed.reference.note else [])
    rec_tasks = recording_tasks(setting, recordings)
    probes = probe_specs(setting)
    if timed.student is not None and not (timed.student.imported and timed.student.constructed):
        # Import and construction would fail the same way again (and a hang twice).
        run.reference = reference.ReferenceTiming(skipped="no processing to time")
        run.evidence = never_started(timed.student, rec_tasks, probes)
        return run
    probe_ev = _probes(setting, intake, probes, limits, budget)
    timing_rec = timed.student.recordings.get(timing.name or "") if timed.student else None
    seconds = budget.recordings()
    run.sampling, rec_tasks = _plan(setting, recordings, rec_tasks, timing, timing_rec,
                                    budget, seconds)
    planned = [t.expected_seconds for t in rec_tasks if t.expected_seconds]
    rest = recordings_limits(limits, seconds.job, planned, timing_rec)
    ev = _recordings(setting, intake, rec_tasks, rest, run.sampling)
    if probe_ev is not None:
        ev = merge_probes(ev, probe_ev)
    run.evidence = merge_timing(ev, timed.student, timing.name)
    budget.held = ev.held_seconds
    if ev.held_seconds >= 1.0:
        run.notes.append(
            f"Side by side in a batch, this node waited {ev.held_seconds:.0f} s between "
            "frames while other grades timed theirs; the wait is given back to its time "
            "budget and is in no callback's time.")
    run.budget_cut = budget_cut(ev, rec_tasks)
    if run.sampling is not None:
        run.sampling.cut = dict(run.budget_cut)
    run.container_review = memory_failures(run.evidence, setting.container, limits.memory_mb,
                                           oom_kills)
    return run


@contextlib.contextmanager
def _timing_turn(setting: Setting, budget: Budget) -> Iterator[None]:
    """In a batch, the timing section's turn: the other grades' workers wait between frames
    while this node is timed (grader.sandbox.hold), so its CPU times are taken beside no other
    node's frames. The wait for the turn is given back to the budget."""
    from grader.sandbox.hold import Hold

    hold = Hold.from_env()
    if hold is None:
        yield
        return
    setting.progress.step("timing", "waiting for the batch's other grades to hold")
    with hold.timing() as waited:
        budget.waited_for_turn(waited)
        yield


def _timing(setting: Setting, intake: Intake, timing: TimingFrames, limits: Any,
            budget: Budget) -> _Timed:
    """The timing phase: the student's timing run, then, for a node that started, the
    reference's, and both again taking turns (each frame's median cost)."""
    from grader.sandbox.runner import run_job

    tasks = timing_tasks(setting, timing)
    if not tasks:
        return _Timed()
    with _timing_turn(setting, budget):
        setting.progress.step("run", f"{intake.located.graded_file} on the timing frames")
        cap = timing_limits(limits, budget)
        student = first_run(
            lambda n, most: run_job(student_job(setting, intake, first_frames(tasks, n), [],
                                                capped(cap, most)),
                                    progress=setting.progress.frame))
        if not (student.first.imported and student.first.constructed):
            return _Timed(student.first)
        return _Timed(student.first, _measure(setting, timing, student, budget))


def _measure(setting: Setting, timing: TimingFrames, student: Subject,
             budget: Budget) -> reference.ReferenceTiming:
    """The reference's timing runs take turns with the student's, so the median of each is
    taken with the machine in the same states; both are measured before the rest. Those runs
    (the student's after its first, and the reference's) are the grader's measurement, as the
    reference's timing always was: given back to the node's budget."""
    t1 = time.monotonic()
    ref = reference.time_reference(setting, timing, student.first)
    subjects = [student] + ([ref.subject] if ref.subject is not None else [])
    setting.progress.step("timing", "the timing frames again: each frame's median cost")
    repeat_timing(subjects, timing.name or "", seconds=budget.repeats())
    if ref.subject is not None:
        setting.timed("reference", t1)
    budget.measured(time.monotonic() - t1)
    return ref


def _probes(setting: Setting, intake: Intake, probes: list[ProbeSpec], limits: Any,
            budget: Budget) -> RunEvidence | None:
    """The probe phase: the methods on test points, on a fresh node (as the recordings get
    one: a method that keeps state cannot carry what a probe left into the frames)."""
    from grader.sandbox.runner import run_job

    if not probes:
        return None
    setting.progress.step("run", f"{intake.located.graded_file}: its methods on test points")
    job = student_job(setting, intake, [], probes, probe_limits(limits, budget))
    return run_job(job, progress=setting.progress.frame)


def _plan(setting: Setting, recordings: dict[str, GradedRecording], rec_tasks: list,
          timing: TimingFrames, timing_rec: Any, budget: Budget,
          seconds: RecordingsTime) -> tuple[SamplePlan | None, list]:
    """The recordings' sample from the node's speed on the timing frames, and their tasks
    with each one's frames, deadline and planned seconds a frame (as they are: no speed)."""
    from grader.sampling import plan_sample, task_deadlines

    per_frame = _speed(setting, timing_rec, budget)
    if per_frame is None:
        return None, rec_tasks
    # Positions in the frame cache (a truth fix may exclude frames from the truth).
    counts = {t.name: len(frame_files(Path(t.frames_dir))) for t in rec_tasks}
    # A smaller frame is assumed to cost what a timing frame did (much of a node's work is
    # per voxel, not per point): a --quick grade may then judge a sample where every frame
    # would have fitted, which never costs points; a bigger one scales.
    timing_points = max(1, _points(timing.frames_dir))
    scale = {t.name: max(1.0, _points(t.frames_dir) / timing_points) for t in rec_tasks}
    sampling = plan_sample(per_frame, counts, scale, seconds.plan,
                           cover=first_frame_colours(recordings), fewer_budget=seconds.fewer)
    until = task_deadlines(sampling, scale, seconds.left)
    # A recording not even one frame of which fits is not fed (nor judged).
    rec_tasks = [t for t in rec_tasks if sampling.frames.get(t.name) != []]
    for t in rec_tasks:
        t.frames = sampling.frames.get(t.name)
        t.until_seconds = until.get(t.name)
        t.expected_seconds = per_frame * scale.get(t.name, 1.0)
    return sampling, rec_tasks


def _speed(setting: Setting, timing_rec: Any, budget: Budget) -> float | None:
    """The node's planned seconds a timing frame, on the clock (None: not known)."""
    from grader.checks.timing import check_rate
    from grader.sampling import hung_on_timing, timing_speed

    # The same measure as the lag check's (CPU time, the median of the timing runs), so the
    # frames judged do not move with the machine's load.
    per_frame = timing_speed(timing_rec, check_rate(setting.rubric.timing))
    if per_frame is not None:
        # Planned on CPU time (repeatable), spent in wall time: on a CPU quota (0.5 vCPU on
        # Gradescope) a second of the node's work takes two. The container's size is a
        # setting, not noise: this moves the judged frames between containers, never between
        # grades in one.
        return setting.container.wall_seconds(per_frame)
    if timing_rec is not None and timing_rec.cut and not hung_on_timing(timing_rec):
        # Not one timing frame finished within the timing run's cap: at least that long.
        return budget.slowest_timing_frame()
    return None


def _recordings(setting: Setting, intake: Intake, rec_tasks: list, limits: Any,
                sampling: SamplePlan | None) -> RunEvidence:
    """The recordings phase: the frames planned, a fresh node."""
    from grader.sandbox.runner import run_job

    setting.progress.step("run", f"{intake.located.graded_file} on {len(rec_tasks)} recordings"
                          + (" (a sample: too slow for every frame)"
                             if sampling and sampling.sampled else ""))
    return run_job(student_job(setting, intake, rec_tasks, [], limits),
                   progress=setting.progress.frame)


def _points(frames_dir: Path | None) -> int:
    """Points per frame of a frame-cache folder (its first header), 0 if unreadable."""
    if frames_dir is None:
        return 0
    heads = frame_files(Path(frames_dir))[:1]
    try:
        head = json.loads(heads[0].read_text("utf-8"))
        return int(head["height"]) * int(head["width"])
    except (IndexError, OSError, ValueError, KeyError, TypeError):
        return 0
