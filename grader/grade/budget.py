"""Whose time is whose in a student's run: the node's budget, each job's share of it, what is given back."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from grader.timing_runs import REPEAT_SECONDS

TIMING_SHARE = 1 / 3  # of the submission's budget the timing run may use at most
# Of the submission's budget, what the probes (method calls on test points, a fresh node) may
# use at most: seconds for a sound node, so only a method that hangs ever meets it.
PROBE_SHARE = 0.2
# Of the time left after the timing and probe runs, what the sample is planned on; the rest
# covers the worker's start and frames slower than the timing ones (a plan too big for the node
# only cuts its last frames).
BUDGET_SHARE = 0.85
FEWER_SHARE = 0.95  # the same, for one frame a recording: one worker start, no spread
PROBE_FLOOR = 1.0  # seconds the probes, and the recordings, get however little is left


@dataclass
class RecordingsTime:
    """The seconds of the recordings' job: ``left`` of the budget when it starts (the frames'
    deadlines are shares of it), ``plan`` and ``fewer`` what a sample of every recording, or one
    frame each, is planned to fit in, and ``job`` the job's limit."""

    left: float
    plan: float
    fewer: float
    job: float


@dataclass
class Budget:
    """The node's time budget for one student run, and the time given back to it.

    The node has ``seconds`` on the clock from ``origin`` for its three jobs: the timing frames
    (at most :data:`TIMING_SHARE`), the probes (at most :data:`PROBE_SHARE`, never more than is
    left) and the recordings (what is left). Two stretches inside the run are not the node's and
    are given back: the wait for a batch's timing turn (the other grades' nodes coming to a
    hold: ``origin`` moves by it) and the grader's own measuring (the reference's timing runs
    and the student's timing frames run again: ``measuring``). The time a batch held the
    recordings' worker between frames is given back by the sandbox itself (``held``, said
    here). What each job was given is kept in ``given`` (:meth:`to_dict`).
    """

    seconds: float
    origin: float
    clock: Callable[[], float] = time.monotonic
    turn_wait: float = 0.0
    measuring: float = 0.0
    held: float = 0.0
    given: dict[str, float] = field(default_factory=dict)

    @classmethod
    def start(cls, seconds: float, clock: Callable[[], float] = time.monotonic) -> Budget:
        """A budget of ``seconds`` from now on ``clock``."""
        return cls(seconds, clock(), clock)

    def spent(self) -> float:
        """The node's seconds used so far: the clock's since ``origin``, less the measuring."""
        return self.clock() - self.origin - self.measuring

    def left(self) -> float:
        """The node's seconds not used yet (below zero when overrun)."""
        return self.seconds - self.spent()

    def waited_for_turn(self, seconds: float) -> None:
        """Give back the wait for the batch's timing turn (not the node's time)."""
        self.turn_wait += seconds
        self.origin += seconds

    def measured(self, seconds: float) -> None:
        """Give back the grader's own measuring (the reference, the repeated timing runs)."""
        self.measuring += seconds

    def timing(self) -> float:
        """The timing run's seconds: capped, so a node too slow even for the timing frames
        leaves time for a sample."""
        return self._give("timing", TIMING_SHARE * self.seconds)

    def repeats(self) -> float:
        """What the timing runs after the first may take, for the student and the reference
        each (the grader's measuring, given back: at most the timing run's own share)."""
        return self._give("repeats", min(REPEAT_SECONDS, TIMING_SHARE * self.seconds))

    def slowest_timing_frame(self) -> float:
        """The seconds a frame is planned at when not one timing frame finished within the
        timing run's cap (and none hung): at least that long."""
        return TIMING_SHARE * self.seconds

    def probes(self) -> float:
        """The probes' seconds: their share, at most what is left, at least a second."""
        return self._give("probes", max(PROBE_FLOOR, min(PROBE_SHARE * self.seconds,
                                                         self.left())))

    def recordings(self) -> RecordingsTime:
        """The recordings' seconds, from what is left now."""
        left = self.left()
        out = RecordingsTime(left, BUDGET_SHARE * left, FEWER_SHARE * left,
                             max(PROBE_FLOOR, left))
        self._give("recordings", out.job)
        return out

    def _give(self, job: str, seconds: float) -> float:
        self.given[job] = seconds
        return seconds

    def to_dict(self) -> dict[str, Any]:
        """What the budget gave each job and what it gave back, and why (``extra_data.budget``)."""
        return {
            "node_seconds": round(self.seconds, 3),
            "given": {k: round(v, 3) for k, v in self.given.items()},
            "given_back": {"timing_turn": round(self.turn_wait, 3),
                           "measuring": round(self.measuring, 3),
                           "held": round(self.held, 3)},
            "why": {
                "timing": f"at most {TIMING_SHARE:.0%} of the node's seconds, so a node too "
                          "slow even for the timing frames leaves time for a sample",
                "repeats": f"at most {REPEAT_SECONDS:g} s, each for the node and the reference: "
                           "the grader's measuring, given back",
                "probes": f"at most {PROBE_SHARE:.0%} of the node's seconds, so a hanging "
                          "method leaves the frames time",
                "recordings": "what is left; the sample is planned on "
                              f"{BUDGET_SHARE:.0%} of it ({FEWER_SHARE:.0%} for one frame a "
                              "recording), the rest covers the worker's start",
                "timing_turn": "a batch's wait for its timing turn is not the node's",
                "measuring": "the reference's timing runs and the node's own repeated timing "
                             "runs are the grader's measurement",
                "held": "a batch held the worker between frames while another grade timed "
                        "its node (given back by the sandbox)",
            },
        }
