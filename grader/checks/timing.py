"""A discrete-event replay of ``ros2 bag play --rate r --loop`` into a keep-last subscription."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np


@dataclass
class Playback:
    """What the simulated node did with the replayed clouds."""

    period: float  # mean seconds between arrivals at this rate
    arrived: int
    processed: int
    dropped: int
    pending_at_end: int
    backlog_grows: bool
    queue_first_third: float
    queue_last_third: float
    processed_index: list[int] = field(default_factory=list)  # frame index per processed cloud
    # Processed clouds the node answered (published for): a cloud it skipped to keep up was
    # taken off the queue but never shown. Equal to ``processed`` when it skips none.
    answered: int = -1
    arrivals: list[float] = field(default_factory=list)
    starts: list[float] = field(default_factory=list)
    dropped_at: list[float] = field(default_factory=list)

    @property
    def processed_fraction(self) -> float:
        return self.processed / self.arrived if self.arrived else 0.0

    @property
    def answered_fraction(self) -> float:
        """The share of the clouds played that the node answered: what a TA watching RViz
        sees updated."""
        n = self.processed if self.answered < 0 else self.answered
        return n / self.arrived if self.arrived else 0.0

    def to_dict(self) -> dict:
        d = asdict(self)
        d["processed_fraction"] = round(self.processed_fraction, 4)
        d["answered_fraction"] = round(self.answered_fraction, 4)
        for key in ("arrivals", "starts", "dropped_at"):
            d[key] = [round(x, 4) for x in d[key][:400]]
        d["processed_index"] = d["processed_index"][:400]
        return d


def simulate_playback(
    stamps_ns: list[int], durations: list[float], *, rate: float, depth: int, seconds: float,
    skipped: list[bool] | None = None,
) -> Playback:
    """Replay recorded stamps in a loop for ``seconds`` of playback and run the callback.

    Arrivals follow the recorded stamps divided by ``rate`` (the player's schedule, stamps
    unchanged); the subscription keeps the newest ``depth`` messages and drops the oldest; the
    single-threaded executor takes the oldest kept message whenever the callback is free, and
    frame ``i`` costs ``durations[i]`` each time it comes round.

    Args:
        stamps_ns: Header stamps of the frames, in order.
        durations: Measured callback seconds per frame (same order).
        rate: Playback rate (0.5 for half speed).
        depth: Keep-last queue depth of the subscription.
        seconds: How long to replay.
        skipped: Per frame, whether the node skips that cloud to keep up (it returns at once
            and publishes nothing): processed, so it frees the queue, but not answered.

    Returns:
        The simulated outcome.
    """
    n = min(len(stamps_ns), len(durations))
    if n == 0:
        return Playback(0.0, 0, 0, 0, 0, False, 0.0, 0.0)
    rel = (np.asarray(stamps_ns[:n], dtype=np.int64) - int(stamps_ns[0])) / 1e9 / rate
    gaps = np.diff(rel)
    period = float(np.median(gaps)) if len(gaps) else 1.0 / (2.0 * rate)
    loop_len = float(rel[-1]) + period  # --loop restarts one period after the last message
    arrivals = _arrivals(rel, loop_len, seconds)
    processed, starts, dropped, qlen_at_arrival, queue = _executor(arrivals, durations, depth,
                                                                   seconds)
    third = max(1, len(qlen_at_arrival) // 3)
    q_first = float(np.mean(qlen_at_arrival[:third])) if qlen_at_arrival else 0.0
    q_last = float(np.mean(qlen_at_arrival[-third:])) if qlen_at_arrival else 0.0
    # A backlog "grows" when the queue is longer late in the replay than early on, or when
    # the queue overflowed at all: both mean the node falls behind the player.
    grows = bool(dropped) or (q_last - q_first) >= 1.0
    skip = list(skipped or [])
    answered = sum(1 for i in processed if not (i < len(skip) and skip[i]))
    return Playback(
        period=period,
        arrived=len(arrivals),
        processed=len(processed),
        answered=answered,
        dropped=len(dropped),
        pending_at_end=len(queue),
        backlog_grows=grows,
        queue_first_third=round(q_first, 3),
        queue_last_third=round(q_last, 3),
        processed_index=processed,
        arrivals=[a[0] for a in arrivals],
        starts=starts,
        dropped_at=dropped,
    )


def _arrivals(rel: np.ndarray, loop_len: float, seconds: float) -> list[tuple[float, int]]:
    """(arrival time, frame) of every message the player sends in ``seconds``, looping."""
    arrivals: list[tuple[float, int]] = []
    k = 0
    while True:
        base = k * loop_len
        if base > seconds:
            break
        for i in range(len(rel)):
            t = base + float(rel[i])
            if t <= seconds:
                arrivals.append((t, i))
        k += 1
    return arrivals


def _executor(arrivals: list[tuple[float, int]], durations: list[float], depth: int,
              seconds: float) -> tuple[list[int], list[float], list[float], list[int],
                                       list[tuple[float, int]]]:
    """The single-threaded executor over a keep-last queue of ``depth``: (frames processed,
    when each started, when each dropped message arrived, the queue's length at each
    arrival, what is left in the queue)."""
    queue: list[tuple[float, int]] = []
    busy_until = 0.0
    processed: list[int] = []
    dropped: list[float] = []
    starts: list[float] = []
    qlen_at_arrival: list[int] = []
    ai = 0
    while ai < len(arrivals) or queue:
        next_arrival = arrivals[ai][0] if ai < len(arrivals) else np.inf
        if queue and busy_until <= next_arrival:
            t0, idx = queue.pop(0)
            start = max(busy_until, t0)
            if start > seconds:
                break
            starts.append(start)
            processed.append(idx)
            busy_until = start + float(durations[idx])
            continue
        if ai >= len(arrivals):
            break
        t, idx = arrivals[ai]
        ai += 1
        queue.append((t, idx))
        if len(queue) > depth:
            dropped.append(queue.pop(0)[0])
        qlen_at_arrival.append(len(queue))
    return processed, starts, dropped, qlen_at_arrival, queue


ROS_PARTS = (("setters", "message field setters"), ("publish", "publish"),
             ("point_cloud2", "point_cloud2 helpers"))
FIX_SHARE = 0.2  # of the callback: from here the stand-in's own time is worth a fix line
# The rubric's timing key for the nominal machine's seconds of Humble's per-element setter
# check, in nanoseconds an element, and its value for a rubric without it (the one measured
# for rubrics/assignment1.yaml, which states it with the measurement).
CHECK_RATE_KEY = "humble_check_ns_per_element"
CHECK_RATE_NS = 180.0


def check_rate(timing: dict[str, Any]) -> float:
    """The nominal seconds an element that Humble's setters check one by one are charged.

    Args:
        timing: The rubric's timing section.

    Returns:
        Seconds an element.
    """
    return float(timing.get(CHECK_RATE_KEY, CHECK_RATE_NS)) * 1e-9


def modelled_seconds(frames: list[Any], rate: float) -> list[float]:
    """Per frame, the nominal seconds charged for what the stand-in emulates rather than runs:
    the elements Humble's setters would have checked in Python (``FrameRun.checked``) at
    ``rate``. Already on the nominal machine: added after the reference's scaling.

    Args:
        frames: ``evidence.FrameRun`` objects.
        rate: Seconds an element (:func:`check_rate`).

    Returns:
        Seconds a frame, in the frames' order.
    """
    return [int(getattr(f, "checked", 0)) * rate for f in frames]


def scaled_costs(durations: list[float], stretch: float,
                 modelled: list[float] | None = None) -> list[float]:
    """Per frame, the cost the lag verdict rests on: the measured seconds over the reference's
    stretch (this machine's to the nominal machine's), plus the modelled seconds, which are
    the nominal machine's already.

    Args:
        durations: Measured seconds a frame (``FrameRun.cost``).
        stretch: The reference's measured median over its budget (1: no reference).
        modelled: Nominal seconds a frame charged for what the stand-in emulates (None: none).

    Returns:
        Nominal seconds a frame.
    """
    model = modelled or [0.0] * len(durations)
    return [d / stretch + m for d, m in zip(durations, model)]


def ros_time(durations: list[float], ros_seconds: list[dict[str, float]], distro: str,
             modelled: list[float] | None = None, stretch: float = 1.0, checked: float = 0.0,
             rate: float = 0.0) -> tuple[list[str], dict[str, Any]]:
    """Say what Humble's element checks were charged, how much of the callback went to building
    and publishing messages, and the fix.

    The ROS stand-in times its own field setters, ``publish`` and the ``point_cloud2``
    helpers; under Humble, assigning a ``bytes`` value to ``msg.data`` runs a Python check of
    every byte, which the stand-in does not re-enact but counts: those are charged at the
    rubric's nominal rate (``modelled``). Jazzy skips the check.

    Args:
        durations: Callback seconds per timing frame, as measured here.
        ros_seconds: Per frame, the stand-in's seconds by part (``FrameRun.ros_seconds``).
        distro: The rubric's ``ros`` (humble or jazzy).
        modelled: Per frame, the nominal seconds charged for Humble's checks (None: none).
        stretch: The reference's measured over budgeted seconds: measured times over it are
            the nominal machine's.
        checked: The median elements a frame Humble's setters checked.
        rate: The rubric's nominal seconds an element.

    Returns:
        ``(lines, details)``: report lines and the medians, in nominal seconds.
    """
    if not durations:
        return [], {}
    model = list(modelled or [0.0] * len(durations))
    rows = list(ros_seconds) or [{}] * len(durations)
    parts = {k: float(np.median([float(r.get(k, 0.0)) / stretch + (m if k == "setters" else 0.0)
                                 for r, m in zip(rows, model)] or [0.0]))
             for k, _ in ROS_PARTS}
    total = float(np.median([sum(float(r.get(k, 0.0)) for k, _ in ROS_PARTS) / stretch + m
                             for r, m in zip(rows, model)] or [0.0]))
    med = float(np.median(scaled_costs(durations, stretch, model)))
    share = total / med if med > 0 else 0.0
    charged = float(np.median(model)) if model else 0.0
    # Measured times under "seconds", apart from what a regrade repeats exactly.
    details = {"distro": distro,
               "modelled": {"elements": int(checked), "rate_ns": round(rate * 1e9, 3),
                            "median": round(charged, 4)},
               "seconds": {"median": round(total, 4), "share": round(share, 4),
                           **{k: round(v, 4) for k, v in parts.items()}}}
    lines = []
    if charged > 0:
        lines.append(
            f"Modelled: {checked / 1e6:.1f} MB a frame (the median; {int(checked):,} elements) "
            f"checked one by one by Humble's sequence setters, charged at the rubric's rate of "
            f"{rate * 1e9:g} ns an element on the nominal machine: {charged * 1000:.0f} ms "
            "(the course's stated assumption; the grader checks them at C speed and does not "
            "time its own check).")
    if share >= FIX_SHARE and parts["setters"] >= parts["publish"] + parts["point_cloud2"]:
        lines.append(
            "Fix: assign an array.array('B') to msg.data (array.array('B', arr.tobytes())), or "
            "build the cloud with point_cloud2.create_cloud from a NumPy array"
            + (": Humble's setter checks every byte of a bytes value in Python."
               if distro == "humble" else "."))
    named = ", ".join(f"{label} {parts[k] * 1000:.0f} ms" for k, label in ROS_PARTS if parts[k])
    at = " at the nominal machine's speed" if stretch != 1.0 else ""
    lines.append(f"Of that median callback{at}, {total * 1000:.0f} ms ({share:.0%}) went to "
                 f"building and publishing messages in ROS 2 {distro.capitalize()}"
                 + (f" ({named})." if named else "."))
    return lines, details
