"""How many grades a batch runs side by side, from the machine's or container's CPUs and memory."""

from __future__ import annotations

import math
from dataclasses import dataclass

from grader.container import RECOMMENDED_MB, ContainerLimits

# What one grade is planned to need: the memory Gradescope's container is advised to have
# for a grade (grader.container.RECOMMENDED_MB: the reference, a node publishing five
# full-size clouds and a slow node all completed in half of it).
JOB_MEMORY_MB = RECOMMENDED_MB
# The batch's own process (it decodes the recordings once before any grade starts, then only
# waits on its children).
BATCH_OWN_MB = 128


@dataclass(frozen=True)
class JobPlan:
    """Grades side by side and each one's share of the machine."""

    jobs: int  # grades at work at once (one a CPU)
    fits: int  # the most that fit
    memory_mb: int  # each grade's share of the memory (its grader and its worker)
    cpus: float  # each job's share of the CPUs
    limits: ContainerLimits
    forced: bool = False  # more than fit, asked for with --force
    # Grades side by side at most, counting those that wait for another's timing (their CPU
    # is free, so another grade may use it): as many as the memory fits, up to twice the jobs.
    most: int = 0

    def describe(self) -> str:
        """The plan and why, in one line (the batch's first line of output)."""
        lim = self.limits
        where = (f"cgroup {lim.cgroup}" if lim.memory_bytes is not None
                 else "the machine's: no memory limit")
        head = (f"grader batch: {self.jobs} job(s) side by side"
                + (" (--force: more than fit)" if self.forced else "")
                + f": {lim.cpus:g} CPU(s) and {lim.available_mb} MB memory ({where}) fit "
                + str(self.fits))
        extra = (f", up to {self.most} side by side while some wait for another's timing"
                 if self.most > self.jobs else "")
        return (f"{head} (one a CPU: {_by_cpu(lim)}; one per {JOB_MEMORY_MB} MB: "
                f"{_by_memory(lim)}){extra}; each grade gets {self.memory_mb} MB and "
                f"{self.cpus:g} CPU")


def _by_cpu(limits: ContainerLimits) -> int:
    # A grade times its node on a core of its own: whole CPUs only.
    return max(1, math.floor(limits.cpus + 1e-9))


def _by_memory(limits: ContainerLimits) -> int:
    return max(1, (limits.available_mb - BATCH_OWN_MB) // JOB_MEMORY_MB)


def fitting_jobs(limits: ContainerLimits) -> int:
    """The most grades that fit side by side: one a whole CPU (a grade times its node on a
    core of its own) and one per :data:`JOB_MEMORY_MB` of memory, at least one."""
    return min(_by_cpu(limits), _by_memory(limits))


def plan_jobs(limits: ContainerLimits, asked: int | None, submissions: int,
              force: bool = False) -> JobPlan:
    """Plan the batch's jobs.

    Args:
        limits: The machine's or container's limits (:func:`grader.container.read_limits`).
        asked: ``--jobs N``, or None for ``auto``.
        submissions: Grades to run (no more jobs than that are planned).
        force: Run ``asked`` even when it does not fit.

    Returns:
        The plan: its memory and CPUs are split evenly between the jobs.

    Raises:
        ValueError: ``asked`` does not fit and ``force`` is not set; the message names the
            number that would.
    """
    fits = fitting_jobs(limits)
    if asked is not None and asked > fits and not force:
        raise ValueError(
            f"--jobs {asked} does not fit: {limits.describe()} leave room for {fits} grade(s) "
            f"side by side (one a CPU, {JOB_MEMORY_MB} MB each); use --jobs {fits}, or "
            "--force to run more anyway")
    jobs = asked if asked is not None else min(fits, max(1, submissions))
    # One job alone never waits on another's timing (no hold), so it has no extra grade.
    most = jobs if jobs < 2 else max(jobs, min(2 * jobs, _by_memory(limits), submissions))
    share = max(1, (limits.available_mb - BATCH_OWN_MB) // most)
    return JobPlan(jobs=jobs, fits=fits, memory_mb=share, cpus=round(limits.cpus / jobs, 3),
                   limits=limits, forced=asked is not None and asked > fits, most=most)
