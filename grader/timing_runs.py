"""The timing frames run more than once, each run a fresh worker, keeping each frame's least cost."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from grader.evidence import RecordingRun, RunEvidence

MAX_RUNS = 3  # timing runs of a node: the first and up to two more
# Seconds the runs after the first may take, for the student and for the reference each: a
# good node's three runs take a few seconds each, so its grade grows by well under 30 s; a
# slow node's second run is cut to the frames that fit.
REPEAT_SECONDS = 12.0


def repeat_timing(run_once: Callable[[int | None, float | None], RunEvidence], name: str, *,
                  seconds: float = REPEAT_SECONDS, runs: int = MAX_RUNS) -> RunEvidence:
    """Run the timing frames up to ``runs`` times and keep each frame's least charged cost.

    Every run is a fresh worker with a fresh node fed the same frames at the same simulated
    times, so a node that keeps state (a throttle, a frame counter) behaves as in the first
    run, and nothing a later run does reaches what is graded: the evidence is the first run's,
    with each frame's charged seconds of every run (``FrameRun.costs``) where that frame ended
    the same way (no error, and published or not as in the first run).

    Args:
        run_once: ``run_once(n, cap)`` runs the timing job once on its first ``n`` frames
            (None: all) within ``cap`` seconds on the clock (None: the job's own limit).
        name: The timing recording's name in the evidence.
        seconds: What the runs after the first may take, on the clock.
        runs: Most runs in all.

    Returns:
        The first run's evidence, its timing frames' ``costs`` filled and ``runs`` counted.
    """
    t0 = time.monotonic()
    first = run_once(None, None)
    took = time.monotonic() - t0
    rec = first.recordings.get(name)
    if rec is None or not rec.frames:
        return first
    for f in rec.frames:
        f.costs = [f.charged] if f.ok else []
    frame_wall = float(np.median([f.seconds for f in rec.frames]))
    start = max(0.0, took - sum(f.seconds for f in rec.frames))  # a worker's start and end
    spent, done = 0.0, 1
    while done < runs:
        room = seconds - spent - start
        n = min(len(rec.frames), int(room // frame_wall) if frame_wall > 0 else len(rec.frames))
        if n < 1:
            break
        t1 = time.monotonic()
        again = run_once(None if n >= len(rec.frames) else n,
                         max(1.0, seconds - spent)).recordings.get(name)
        spent += time.monotonic() - t1
        done += 1
        _add_costs(rec, again)
    rec.runs = done
    return first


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
    of how far the second least of their charged seconds is above the least (the least is
    what is kept, and this is how sure of it the runs are); 0 when no frame was timed twice."""
    if rec is None:
        return 0.0
    out = []
    for f in rec.frames:
        c = sorted(f.costs)
        if len(c) > 1 and c[0] > 0:
            out.append((c[1] - c[0]) / c[0])
    return float(np.median(out)) if out else 0.0
