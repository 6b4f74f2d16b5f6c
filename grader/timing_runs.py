"""The timing frames run more than once, each run a fresh worker, keeping each frame's median cost."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from grader.evidence import RecordingRun, RunEvidence
from grader.sampling import hung

MAX_RUNS = 4  # timing runs of a node: the first and up to three more
# The reference's: it is the yardstick every cost is divided by, and cheap (a second or two
# a run), so its median is taken over more runs than a node's; a fresh worker each.
REFERENCE_RUNS = 6
# Seconds the runs after the first may take, for the student and for the reference each: a
# good node's runs take a couple of seconds each, so its grade grows by well under 30 s; a
# node near the lag threshold (about 9 s a run) still gets three runs; a slow node's second
# run is cut to the frames that fit.
REPEAT_SECONDS = 20.0


RunOnce = Callable[[int | None, float | None], RunEvidence]


@dataclass
class Subject:
    """A node whose timing frames are run again: its first run and how to run it once more.

    ``run_once(n, cap)`` runs the timing job once on its first ``n`` frames (None: all)
    within ``cap`` seconds on the clock (None: the job's own limit); ``took`` is what the
    first run took on the clock.
    """

    first: RunEvidence
    run_once: RunOnce
    took: float
    runs: int = MAX_RUNS  # most runs in all, the first included


def first_run(run_once: RunOnce, runs: int = MAX_RUNS) -> Subject:
    """Run the timing job once and keep what it took; ``runs`` is the most runs in all."""
    t0 = time.monotonic()
    ev = run_once(None, None)
    return Subject(ev, run_once, time.monotonic() - t0, runs)


def schedule(repeats: list[int]) -> list[int]:
    """The order of the runs after the first: subject ``j`` runs ``repeats[j]`` more times,
    its runs spread evenly among the others' (a subject with twice the runs runs twice
    between two of another's), so each subject's median is taken over the same stretch of
    the machine's states.

    Args:
        repeats: Per subject, how many more runs.

    Returns:
        Subject indices, one per run, in order.
    """
    slots = [((i + 0.5) / n, j) for j, n in enumerate(repeats) for i in range(n)]
    return [j for _, j in sorted(slots)]


def repeat_timing(subjects: list[Subject], name: str, *, seconds: float = REPEAT_SECONDS,
                  runs: int | None = None) -> None:
    """Run each subject's timing frames up to its ``runs`` times, taking turns, and keep each
    frame's median charged cost (:attr:`FrameRun.cost`).

    The subjects (the student's node, then the reference) take turns, their runs spread
    evenly (:func:`schedule`), so both see the machine in the same states and the median of
    each is taken in like conditions. Every
    run is a fresh worker with a fresh node fed the same frames at the same simulated times,
    so a node that keeps state (a throttle, a frame counter) behaves as in its first run, and
    nothing a later run does reaches what is graded: the evidence stays the first run's, with
    each frame's charged seconds of every run (``FrameRun.costs``) where that frame ended the
    same way (no error, and published or not as in the first run). A subject whose first run
    hung is not run again: the hang is charged once, and would only hold the machine again.

    Args:
        subjects: The nodes, each with its first run done.
        name: The timing recording's name in the evidence.
        seconds: What the runs after the first may take on the clock, for each subject: a
            slow node's later runs are cut to the frames that fit.
        runs: Most runs of each subject in all (None: each subject's own ``runs``).
    """
    state = []
    for sub in subjects:
        rec = sub.first.recordings.get(name)
        if rec is None or not rec.frames:
            continue
        for f in rec.frames:
            f.costs = [f.charged] if f.ok else []
        if any(hung(f) for f in rec.frames):
            continue
        frame_wall = float(np.median([f.seconds for f in rec.frames]))
        start = max(0.0, sub.took - sum(f.seconds for f in rec.frames))  # worker start, end
        state.append({"sub": sub, "rec": rec, "wall": frame_wall, "start": start, "spent": 0.0})
    order = schedule([max(0, (sub_runs if runs is None else runs) - 1)
                      for sub_runs in (st["sub"].runs for st in state)])
    for j in order:
        st = state[j]
        rec, frame_wall = st["rec"], st["wall"]
        room = seconds - st["spent"] - st["start"]
        n = min(len(rec.frames), int(room // frame_wall) if frame_wall > 0 else len(rec.frames))
        if n < 1:
            continue
        t1 = time.monotonic()
        again = st["sub"].run_once(None if n >= len(rec.frames) else n,
                                   max(1.0, seconds - st["spent"]))
        st["spent"] += time.monotonic() - t1
        rec.runs += 1
        _add_costs(rec, again.recordings.get(name))


def _add_costs(rec: RecordingRun, again: RecordingRun | None) -> None:
    """Each frame's charged seconds in ``again``, where it ended as in ``rec``."""
    if again is None:
        return
    by_index = {f.index: f for f in again.frames}
    for f in rec.frames:
        g = by_index.get(f.index)
        if f.ok and g is not None and g.ok and g.answered == f.answered:
            f.costs.append(g.charged)


def spread(rec: RecordingRun | None) -> float:
    """The measurement's own relative spread: over the frames timed more than once, the median
    of how far apart their runs' charged seconds lie, over their median (the median is what
    is kept, and this is how sure of it the runs are); 0 when no frame was timed twice."""
    if rec is None:
        return 0.0
    out = []
    for f in rec.frames:
        if len(f.costs) > 1 and f.cost > 0:
            out.append((max(f.costs) - min(f.costs)) / f.cost)
    return float(np.median(out)) if out else 0.0
