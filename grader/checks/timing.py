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
    arrivals: list[tuple[float, int]] = []
    k = 0
    while True:
        base = k * loop_len
        if base > seconds:
            break
        for i in range(n):
            t = base + float(rel[i])
            if t <= seconds:
                arrivals.append((t, i))
        k += 1
    queue: list[tuple[float, int]] = []
    busy_until = 0.0
    processed, dropped = [], []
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


ROS_PARTS = (("setters", "message field setters"), ("publish", "publish"),
             ("point_cloud2", "point_cloud2 helpers"))
FIX_SHARE = 0.2  # of the callback: from here the stand-in's own time is worth a fix line


def ros_time(durations: list[float], ros_seconds: list[dict[str, float]],
             distro: str) -> tuple[list[str], dict[str, Any]]:
    """Say how much of the callback went to building and publishing messages, and the fix.

    The ROS stand-in times its own field setters, ``publish`` and the ``point_cloud2``
    helpers; under Humble, assigning a ``bytes`` value to ``msg.data`` runs a Python check of
    every byte (about 1.5 s per 5 MB), which Jazzy skips.

    Args:
        durations: Callback seconds per timing frame.
        ros_seconds: Per frame, the stand-in's seconds by part (``FrameRun.ros_seconds``).
        distro: The rubric's ``ros`` (humble or jazzy).

    Returns:
        ``(lines, details)``: report lines and the medians, in seconds.
    """
    if not durations:
        return [], {}
    parts = {k: float(np.median([float(r.get(k, 0.0)) for r in ros_seconds] or [0.0]))
             for k, _ in ROS_PARTS}
    total = float(np.median([sum(float(r.get(k, 0.0)) for k, _ in ROS_PARTS)
                             for r in ros_seconds] or [0.0]))
    med = float(np.median(durations))
    share = total / med if med > 0 else 0.0
    # Measured times under "seconds", apart from what a regrade repeats exactly.
    details = {"distro": distro, "seconds": {"median": round(total, 4), "share": round(share, 4),
                                             **{k: round(v, 4) for k, v in parts.items()}}}
    named = ", ".join(f"{label} {parts[k] * 1000:.0f} ms" for k, label in ROS_PARTS if parts[k])
    lines = [f"Of that median callback, {total * 1000:.0f} ms ({share:.0%}) went to building and "
             f"publishing messages in ROS 2 {distro.capitalize()}"
             + (f" ({named})." if named else ".")]
    if share >= FIX_SHARE and parts["setters"] >= parts["publish"] + parts["point_cloud2"]:
        lines.append(
            "Fix: assign an array.array('B') to msg.data (array.array('B', arr.tobytes())), or "
            "build the cloud with point_cloud2.create_cloud from a NumPy array"
            + (": Humble's setter checks every byte of a bytes value in Python."
               if distro == "humble" else "."))
    return lines, details
