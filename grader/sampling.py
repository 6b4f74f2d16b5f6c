"""Frame sampling for a node too slow to process every frame within the submission's budget."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

# The shares of the submission's budget each job gets are grader.grade.budget's.
MAX_STRIDE = 1 << 10
# A frame (callback or timer) of the recordings' run is stopped as a hang after HANG_FACTOR
# times the node's planned time for it (grader.sandbox.protocol), never sooner than this: the
# node's speed is measured by then, so the rubric's callback limit (120 s, set for a node
# whose speed is unknown) would let one hang hold a batch's slot for minutes. 30 s is six
# times the slowest node the variants hold (bug_struct_decode, about 2.5 s a frame at
# 1280x720, so 5 s under load) and leaves a worker's import and construction time to spare.
HANG_FLOOR_SECONDS = 30.0
# The same floor for a node that hung on a timing frame: it has shown it can, and at 30 s each
# of its hangs (five, with the restarts, for one that loops on every other frame) held a batch's
# slot for minutes. 10 s is still 40 times the reference's frame at 1280x720 (about 0.25 s) and
# twice the slowest variant's under load; past 2 s a frame, five times the node's own time is
# the bound either way.
HUNG_NODE_FLOOR_SECONDS = 10.0


@dataclass
class SamplePlan:
    """Which frames of each recording the node is fed, and why.

    ``stride`` 1 means every frame. Otherwise each recording is fed the frames at positions
    ``0, stride, 2*stride, ...`` and its last frame: an even spread, at least two frames.
    When even two frames a recording do not fit (``fewer``), each recording is fed its first
    frame, and when those do not all fit, only the first recordings (in rubric order) are.
    """

    stride: int
    per_frame_seconds: float  # the node's median cost on the timing frames (timing_speed)
    estimate_seconds: float  # every frame of every graded recording at that speed
    budget_seconds: float
    frames: dict[str, list[int]] = field(default_factory=dict)  # positions fed, per recording
    totals: dict[str, int] = field(default_factory=dict)  # frames in each recording
    scale: dict[str, float] = field(default_factory=dict)  # a frame's cost over a timing frame's
    fewer: bool = False  # fewer than two frames a recording: two did not fit
    # Positions fed but cut because the budget ran out first (not judged), per recording.
    cut: dict[str, list[int]] = field(default_factory=dict)

    @property
    def sampled(self) -> bool:
        return self.stride > 1 or self.fewer

    @property
    def fits(self) -> bool:
        """Whether the frames planned fit the budget at the measured speed."""
        return self.planned_seconds() <= self.budget_seconds

    def planned_seconds(self) -> float:
        """Estimated seconds of the frames planned."""
        if not self.sampled:
            return self.estimate_seconds
        return sum(len(v) * self.per_frame_seconds * self.scale.get(k, 1.0)
                   for k, v in self.frames.items())

    def reason(self) -> str:
        """The decision in a few sentences, for results.json and the report."""
        return self._planned() + self._cut_words()

    def _cut_words(self) -> str:
        if not self.cut:
            return ""
        n = sum(len(v) for v in self.cut.values())
        where = "; ".join(f"{k} {', '.join(map(str, v))}" for k, v in self.cut.items())
        return (f" The time budget ran out before {n} of those frames ({where}): they were "
                "cut, not judged, and cost nothing.")

    def _planned(self) -> str:
        est = f"{self.estimate_seconds:.0f} s"
        if not self.sampled:
            return (f"Every frame was run: at a median {self.per_frame_seconds:.2f} s of CPU a frame "
                    f"the recordings take about {est}, within the {self.budget_seconds:.0f} s "
                    "left of the submission's time budget.")
        head = (f"Your node used a median {self.per_frame_seconds:.2f} s of CPU a frame on the timing "
                f"frames, so every frame of the graded recordings would take about {est}, more "
                f"than the {self.budget_seconds:.0f} s left of the submission's time budget. ")
        tail = ("Planes, cylinders, labels and ROS output are judged on those frames only, and "
                "frames not run cost nothing. Slowness is charged once, by the lag check.")
        if not self.fewer:
            return head + (f"It was run on one frame in {self.stride} of each recording "
                           f"(frames 0, {self.stride}, {2 * self.stride}, ... and the last). "
                           ) + tail
        skipped = [k for k, v in self.frames.items() if not v]
        which = ("the first frame of each recording" if not skipped else
                 "the first frame of " + ", ".join(k for k, v in self.frames.items() if v)
                 + f" only ({', '.join(skipped)} not run, not judged)")
        return head + ("Not even two frames a recording fit, so it was run on " + which
                       + ". ") + tail

    def to_dict(self) -> dict[str, Any]:
        """For results.json: the decision and why in words; the measured times apart, under
        ``seconds`` (a regrade repeats everything else exactly)."""
        why = ("every frame fits in the submission's time budget" if not self.sampled else
               "every frame would not fit in the submission's time budget at the node's speed "
               "on the timing frames; frames not run cost nothing, slowness is charged once, "
               "by the lag check")
        return {
            "sampled": self.sampled,
            "stride": self.stride,
            "frames": {k: list(v) for k, v in self.frames.items()},
            "fewer_than_two": self.fewer,
            "cut_by_budget": {k: list(v) for k, v in self.cut.items()},
            "why": why,
            "seconds": {"per_frame": round(self.per_frame_seconds, 3),
                        "estimate": round(self.estimate_seconds, 1),
                        "budget": round(self.budget_seconds, 1)},
        }


def hung(frame: Any) -> bool:
    """Whether a frame ended as a hang (stopped by a time limit), so it says how long the
    limit was, not how fast the node is."""
    return not frame.ok and frame.error is not None and frame.error.kind == "timeout"


def hung_on_timing(rec: Any) -> bool:
    """Whether every timing frame the node was fed hung (not one finished)."""
    return rec is not None and bool(rec.frames) and all(hung(f) for f in rec.frames)


def hung_on_a_timing_frame(rec: Any) -> bool:
    """Whether any timing frame the node was fed hung."""
    return rec is not None and any(hung(f) for f in rec.frames)


def hang_floor(rec: Any) -> float:
    """The least hang bound of the recordings' frames for a node whose timing frames ran as
    ``rec``: :data:`HUNG_NODE_FLOOR_SECONDS` once it hung on one, else
    :data:`HANG_FLOOR_SECONDS`."""
    return HUNG_NODE_FLOOR_SECONDS if hung_on_a_timing_frame(rec) else HANG_FLOOR_SECONDS


def hang_seconds(planned_seconds: float | None, limit: float,
                 floor: float = HANG_FLOOR_SECONDS) -> float:
    """When the recordings' run stops one of the node's frames as a hang.

    Args:
        planned_seconds: The node's planned seconds for its slowest frame (None: every
            timing frame hung, so the node is planned as hung).
        limit: The rubric's callback limit (``limits.callback_seconds``).
        floor: The least it may be (:func:`hang_floor`).

    Returns:
        :data:`HANG_FACTOR` times the planned seconds, at least ``floor`` (or the rubric's
        limit when that is shorter).
    """
    from grader.sandbox.protocol import HANG_FACTOR

    floor = min(floor, limit)
    return floor if planned_seconds is None else max(floor, HANG_FACTOR * planned_seconds)


def timing_speed(rec: Any, rate: float = 0.0) -> float | None:
    """The node's seconds a frame that sampling is planned on: the median over the timing
    frames of each frame's cost, the lag check's own measure (the CPU time of the callback,
    at most its wall time, the median of the timing runs, plus what the stand-in emulates
    charged at the rubric's rate), so the frames judged do not move with the machine's load.
    The plan's other input, the seconds the recordings may take, is the caller's (on the
    clock).

    Args:
        rec: The timing frames as run (``evidence.RecordingRun``).
        rate: Seconds an element Humble's setters check (``grader.checks.timing.check_rate``):
            the modelled time is planned as the node's own, as the lag check charges it.

    Returns:
        Seconds a frame, or None when no timing frame finished. A frame that hung is left
        out: its time is the limit's (before, one hung frame planned the node at 120 s a
        frame, and its recordings' hangs were let run for 600 s).
    """
    if rec is None or not rec.frames:
        return None
    costs = sorted(f.cost + f.checked * rate for f in rec.frames if not hung(f))
    if not costs:
        return None
    mid = len(costs) // 2
    return costs[mid] if len(costs) % 2 else (costs[mid - 1] + costs[mid]) / 2


def sample_positions(n: int, stride: int) -> list[int]:
    """The positions fed from a recording of ``n`` frames at ``stride``.

    Samples are nested: every position fed at stride ``2s`` is also fed at stride ``s``, so
    two grades that land on neighbouring strides judge one frame set inside the other.

    Args:
        n: Frames in the recording.
        stride: 1 (every frame) or a power of two.

    Returns:
        Sorted positions; every frame when ``stride`` is 1 or ``n`` <= 2.
    """
    if stride <= 1 or n <= 2:
        return list(range(n))
    return sorted(set(range(0, n, stride)) | {n - 1})


def plan_sample(per_frame_seconds: float, totals: dict[str, int], scale: dict[str, float],
                budget_seconds: float, cover: dict[str, set[str]] | None = None,
                fewer_budget: float | None = None) -> SamplePlan:
    """Choose the stride from a measured speed: the smallest power of two whose sample fits.

    The estimate is bucketed onto powers of two, so machine noise moves the decision only
    when the estimate sits near a bucket edge, and then only to a neighbouring, nested sample
    (a node that is right, or wrong, on every frame scores the same either way).

    Args:
        per_frame_seconds: The node's seconds a frame on the timing frames
            (:func:`timing_speed`: CPU time, not the machine's load).
        totals: Frames per graded recording.
        scale: Per recording, the cost of one of its frames over a timing frame's.
        budget_seconds: Seconds the recordings may take.
        cover: Per recording, what its first frame shows (the cylinder colours): when not
            every recording gets a frame, those that show the most not yet shown go first.
        fewer_budget: The seconds one frame a recording is planned against (default
            ``budget_seconds``): a single frame each needs less margin than a sample does.

    Returns:
        The plan.
    """
    def cost(stride: int) -> float:
        return sum(len(sample_positions(n, stride)) * per_frame_seconds * scale.get(name, 1.0)
                   for name, n in totals.items())

    est = cost(1)
    stride = 1
    # The smallest power of two whose sample fits; past the largest recording's length every
    # recording is down to its first and last frame, and nothing smaller is run.
    longest = max(totals.values(), default=1)
    while cost(stride) > budget_seconds and stride < min(MAX_STRIDE, max(1, longest)):
        stride *= 2
    plan = SamplePlan(stride, per_frame_seconds, est, max(budget_seconds, 0.0),
                      totals=dict(totals), scale=dict(scale))
    if plan.sampled:
        plan.frames = {name: sample_positions(n, stride) for name, n in totals.items()}
    if cost(stride) > budget_seconds and totals:
        # Not even two frames a recording: one each (the first, in every sample above), and
        # if those do not fit either, the first recordings' only; the first always runs.
        plan.fewer = True
        used = 0.0
        taken: set[str] = set()
        # On a quarter-octave grid, as the stride is on powers of two, so noise moves which
        # recordings run only near a bucket edge.
        bucket = 2.0 ** (round(4 * math.log2(max(per_frame_seconds, 1e-3))) / 4)
        room = budget_seconds if fewer_budget is None else fewer_budget
        for name in _cover_order(totals, cover or {}):
            one = bucket * scale.get(name, 1.0)
            if totals[name] > 0 and (not taken or used + one <= room):
                taken.add(name)
                used += one
        # Fed in rubric order, as every other plan is.
        plan.frames = {name: [0] if name in taken else [] for name in totals}
    return plan


def _cover_order(totals: dict[str, int], cover: dict[str, set[str]]) -> list[str]:
    """Recordings greedily by what their first frame adds to what is shown, ties in rubric
    order; those that add nothing after, in rubric order."""
    left, shown, out = list(totals), set(), []
    while left:
        best = max(left, key=lambda n: (len(cover.get(n, set()) - shown), -left.index(n)))
        if not cover.get(best, set()) - shown:
            break
        out.append(best)
        shown |= cover[best]
        left.remove(best)
    return out + left


def task_deadlines(plan: SamplePlan, scale: dict[str, float], seconds: float) -> dict[str, float]:
    """When each recording must be done, in seconds from the start of the recordings' run.

    The time is split in proportion to each recording's planned cost and accumulated in feed
    order, so time a recording leaves unused passes to the next ones, and one slower than
    planned loses its own last frames, never the next recording's. With one frame a recording
    (``plan.fewer``), each may run until only the planned time of those after it is left.

    Args:
        plan: The sample plan (its ``totals`` are in feed order).
        scale: Per recording, the cost of one of its frames over a timing frame's.
        seconds: The seconds the recordings' run may take.

    Returns:
        Per recording, its deadline; empty when the plan has no cost to split by.
    """
    costs = {name: len(plan.frames[name] if name in plan.frames
                       else sample_positions(n, plan.stride)) * scale.get(name, 1.0)
             for name, n in plan.totals.items()}
    total = sum(costs.values())
    if total <= 0 or seconds <= 0:
        return {}
    if plan.fewer:
        # One frame each: a frame cut is a recording lost, so each may use all the time but
        # what the ones after it are planned to need (the first is the surest to finish).
        per = plan.per_frame_seconds
        out, after = {}, sum(costs.values()) * per
        for name, c in costs.items():
            after -= c * per
            out[name] = max(seconds - after, 0.0)
        return out
    out, acc = {}, 0.0
    for name, c in costs.items():
        acc += c
        out[name] = seconds * acc / total
    return out
