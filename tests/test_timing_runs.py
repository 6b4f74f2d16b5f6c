"""How callbacks are measured: CPU time, waits, repeated timing runs and skipped clouds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from sandbox_helpers import make_job

from grader.sandbox.runner import run_job
from grader.timing_runs import first_run, repeat_timing, spread


def _answered(rec):
    return [f.answered for f in rec.frames]


def test_a_cloud_skipped_to_keep_up_is_told_from_one_with_nothing_to_say(tmp_path):
    skip = run_job(make_job(tmp_path / "a", "timing_node", frames=4,
                            node_class="SkipEveryOtherNode")).recordings["rec"]
    assert _answered(skip) == [True, False, True, False]
    # Fed again after a pause, the throttled node answers: a skip, a throughput matter.
    assert [f.skipped for f in skip.frames] == [False, True, False, True]
    quiet = run_job(make_job(tmp_path / "b", "timing_node", frames=4,
                             node_class="QuietOnOddNode")).recordings["rec"]
    assert _answered(quiet) == [True, False, True, False]
    # Silent however late the cloud comes: not a skip, judged as published nothing.
    assert not any(f.skipped for f in quiet.frames)
    assert all(f.ok for f in quiet.frames)


def test_a_node_that_never_publishes_is_not_asked_twice(tmp_path):
    job = make_job(tmp_path, "timing_node", frames=3, node_class="NeverNode")
    again = dataclasses.replace(job.frame_tasks[0], name="rec2")
    ev = run_job(dataclasses.replace(job, frame_tasks=[job.frame_tasks[0], again]))
    rec = ev.recordings["rec"]
    assert all(f.ok for f in rec.frames)
    assert not any(f.answered or f.answered_later or f.skipped for f in rec.frames)
    # No retry between the tasks: the next task's first callback is the node's fourth call.
    assert any("call 4" in line for line in ev.recordings["rec2"].frames[0].logs)


def test_a_sleep_is_the_nodes_own_wait_apart_from_the_wait_for_a_cpu(tmp_path):
    rec = run_job(make_job(tmp_path, "timing_node", frames=2,
                           node_class="SleepyNode")).recordings["rec"]
    for f in rec.frames:
        assert f.seconds >= 0.3 and f.cpu_seconds < 0.2, (f.seconds, f.cpu_seconds)
        assert f.run_delay is not None  # the kernel says how long it waited for a CPU
        # The sleep is the node's own wait: charged (it delays the next cloud under ROS).
        assert f.waited == pytest.approx(0.3, abs=0.1)
        assert f.charged == pytest.approx(f.seconds - f.run_delay, abs=0.02)


def test_repeated_timing_runs_keep_the_first_runs_evidence(tmp_path):
    """Each run is a fresh worker: a node that counts its calls answers the same frames in
    every run, and the evidence graded is the first run's with every run's costs."""
    job = make_job(tmp_path, "timing_node", frames=4, node_class="CountingNode")

    def once(n, cap):
        tasks = [t if n is None else dataclasses.replace(t, max_frames=n)
                 for t in job.frame_tasks]
        return run_job(dataclasses.replace(job, frame_tasks=tasks))

    subject = first_run(once)
    rec = subject.first.recordings["rec"]
    before = _answered(rec)
    assert before == [True, False, True, False]
    repeat_timing([subject], "rec", seconds=60.0, runs=3)
    assert rec.runs == 3 and _answered(rec) == before
    for f in rec.frames:
        assert len(f.costs) == 3 and f.cost == pytest.approx(float(np.median(f.costs))) and f.costs[0] == f.charged
    assert spread(rec) >= 0.0


def test_a_slow_nodes_later_runs_are_cut_to_what_fits(tmp_path):
    job = make_job(tmp_path, "timing_node", frames=4, node_class="SleepyNode")
    fed = []

    def once(n, cap):
        fed.append(n)
        tasks = [t if n is None else dataclasses.replace(t, max_frames=n)
                 for t in job.frame_tasks]
        return run_job(dataclasses.replace(job, frame_tasks=tasks))

    subject = first_run(once)
    start = subject.took - sum(f.seconds for f in subject.first.recordings["rec"].frames)
    # Room for about two frames of 0.3 s after a worker's start in the repeat budget.
    repeat_timing([subject], "rec", seconds=start + 0.75, runs=2)
    assert fed[0] is None and fed[1] is not None and 1 <= fed[1] < 4


def test_the_runs_of_subjects_with_more_repeats_are_spread_among_the_others():
    from grader.timing_runs import schedule

    # The reference (five more runs) between each of the node's three.
    order = schedule([3, 5])
    assert sorted(order) == [0, 0, 0, 1, 1, 1, 1, 1]
    assert order[0] == 1 and order[-1] == 1
    assert all(order[i:i + 3] != [0, 0, 0] for i in range(len(order)))
    assert schedule([2, 2]) == [0, 1, 0, 1]
    assert schedule([0, 2]) == [1, 1]
