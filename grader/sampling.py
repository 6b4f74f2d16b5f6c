"""Frame sampling for a node too slow to process every frame within the submission's budget."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

BUDGET_SHARE = 0.75  # of the time left after the timing run; the rest covers probes and startup
TIMING_SHARE = 1 / 3  # of the submission's budget the timing run may use at most
MAX_STRIDE = 1 << 10


@dataclass
class SamplePlan:
    """Which frames of each recording the node is fed, and why.

    ``stride`` 1 means every frame. Otherwise each recording is fed the frames at positions
    ``0, stride, 2*stride, ...`` and its last frame: an even spread, at least two frames.
    """

    stride: int
    per_frame_seconds: float  # the node's median callback on the timing frames
    estimate_seconds: float  # every frame of every graded recording at that speed
    budget_seconds: float
    frames: dict[str, list[int]] = field(default_factory=dict)  # positions fed, per recording
    totals: dict[str, int] = field(default_factory=dict)  # frames in each recording

    @property
    def sampled(self) -> bool:
        return self.stride > 1

    def reason(self) -> str:
        """The decision in one sentence, for results.json and the report."""
        est = f"{self.estimate_seconds:.0f} s"
        if not self.sampled:
            return (f"Every frame was run: at a median {self.per_frame_seconds:.2f} s a frame "
                    f"the recordings take about {est}, within the {self.budget_seconds:.0f} s "
                    "left of the submission's time budget.")
        return (f"Your node took a median {self.per_frame_seconds:.2f} s a frame on the timing "
                f"frames, so every frame of the graded recordings would take about {est}, more "
                f"than the {self.budget_seconds:.0f} s left of the submission's time budget. "
                f"It was run on one frame in {self.stride} of each recording (frames 0, "
                f"{self.stride}, {2 * self.stride}, ... and the last); "
                "planes, cylinders, labels and ROS output are judged on those frames only, and "
                "frames not run cost nothing. Slowness is charged once, by the lag check.")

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
            "why": why,
            "seconds": {"per_frame": round(self.per_frame_seconds, 3),
                        "estimate": round(self.estimate_seconds, 1),
                        "budget": round(self.budget_seconds, 1)},
        }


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
                budget_seconds: float) -> SamplePlan:
    """Choose the stride from a measured speed: the smallest power of two whose sample fits.

    The estimate is bucketed onto powers of two, so machine noise moves the decision only
    when the estimate sits near a bucket edge, and then only to a neighbouring, nested sample
    (a node that is right, or wrong, on every frame scores the same either way).

    Args:
        per_frame_seconds: The node's median callback seconds on the timing frames.
        totals: Frames per graded recording.
        scale: Per recording, the cost of one of its frames over a timing frame's.
        budget_seconds: Seconds the recordings may take.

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
                      totals=dict(totals))
    if plan.sampled:
        plan.frames = {name: sample_positions(n, stride) for name, n in totals.items()}
    return plan
