"""The limits each job of a student's run gets: the rubric's, capped by the budget, the hang bound."""

from __future__ import annotations

import dataclasses
from typing import Any

from grader.grade.budget import Budget
from grader.grade.setting import Setting
from grader.sampling import HANG_FLOOR_SECONDS, hang_floor, hang_seconds, hung_on_timing


def node_limits(setting: Setting) -> Any:
    """The rubric's limits for the node's jobs (``sandbox.runner.Limits``): its time at most
    the options' cap, its memory what the container leaves the worker."""
    from grader.sandbox.runner import Limits

    lim = setting.rubric.limits
    budget = float(lim.get("submission_seconds", 600))
    cap = getattr(setting.opts, "submission_seconds", None)
    return Limits(
        submission_seconds=budget if cap is None else min(budget, float(cap)),
        callback_seconds=float(lim.get("callback_seconds", 120)),
        memory_mb=setting.container.worker_memory_mb(int(lim.get("memory_mb", 3072))),
        open_files=int(lim.get("open_files", 256)),
        max_restarts=int(lim.get("max_restarts", 3)),
        output_mb=int(lim.get("output_mb", 256)),
    )


def capped(limits: Any, seconds: float | None) -> Any:
    """``limits`` with the job's time at most ``seconds`` (None: as it is)."""
    if seconds is None:
        return limits
    return dataclasses.replace(limits, submission_seconds=min(limits.submission_seconds,
                                                              seconds))


def timing_limits(limits: Any, budget: Budget) -> Any:
    """The timing run's limits: the node's, its time the budget's timing share (capped, so a
    node too slow even for the timing frames leaves time for a sample); past its first frame a
    hang is stopped by the node's own speed, and not restarted."""
    return dataclasses.replace(limits, submission_seconds=budget.timing(),
                               hang_floor_seconds=HANG_FLOOR_SECONDS, restart_after_hang=False)


def probe_limits(limits: Any, budget: Budget) -> Any:
    """The probe run's limits: the node's, its time the budget's probe share."""
    return dataclasses.replace(limits, submission_seconds=budget.probes())


def recordings_limits(limits: Any, seconds: float, planned: list[float],
                      timing_rec: Any) -> Any:
    """The recordings' run's limits: ``seconds`` on the clock, and the hang bound.

    Args:
        limits: The node's limits.
        seconds: The job's seconds (``RecordingsTime.job``).
        planned: Each recording's planned seconds a frame (none when unplanned).
        timing_rec: The timing frames as run (``RecordingRun``), or None.

    Returns:
        The limits. The hang bound is measured against the node's own speed: a node that took
        100 s on a timing frame (a slow node on a loaded machine) is not hung at 120 s. A node
        that hung on a timing frame has its floor lowered (``sampling.hang_floor``). When
        every timing frame hung, the recordings' frames are stopped at the floor, with no
        restart, and the run has time for two (a node that takes the alarm would otherwise
        hang the floor's time on every frame of every recording).
    """
    rest = dataclasses.replace(limits, submission_seconds=seconds)
    floor = hang_floor(timing_rec)
    if planned:
        return dataclasses.replace(rest, callback_seconds=hang_seconds(
            max(planned), rest.callback_seconds, floor))
    if hung_on_timing(timing_rec):
        hang = hang_seconds(None, rest.callback_seconds, floor)
        return dataclasses.replace(rest, max_restarts=0, callback_seconds=hang,
                                   submission_seconds=min(rest.submission_seconds, 2 * hang))
    return rest
