"""The 0.5x keep-last playback simulation."""

from __future__ import annotations

from grader.checks.timing import simulate_playback

STAMPS = [1765000000_500000000 + i * 500_000_000 for i in range(8)]


def sim(d, depth=10, seconds=60.0):
    return simulate_playback(STAMPS, [d] * 8, rate=0.5, depth=depth, seconds=seconds)


def test_arrivals_follow_stamps_divided_by_rate():
    p = sim(0.1, seconds=7.5)
    assert p.period == 1.0
    assert p.arrivals[:8] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]


def test_fast_node_keeps_up():
    p = sim(0.3)
    assert p.processed_fraction == 1.0 and not p.backlog_grows and p.dropped == 0


def test_slightly_slow_node_falls_behind_without_dropping_yet():
    p = sim(1.1)
    assert 0.85 < p.processed_fraction < 0.95
    assert p.backlog_grows


def test_slow_node_drops_the_oldest():
    p = sim(2.0)
    assert p.dropped > 0
    assert 0.45 < p.processed_fraction < 0.55
    # keep-last: what it processes late in the replay are recent frames, not stale ones
    assert p.starts[-1] - p.arrivals[-1] < 12.0


def test_depth_one_drops_more_than_depth_ten():
    assert sim(1.5, depth=1).dropped > sim(1.5, depth=10).dropped


def test_single_frame_and_empty():
    assert simulate_playback([], [], rate=0.5, depth=10, seconds=10).arrived == 0
    p = simulate_playback([0], [0.1], rate=0.5, depth=10, seconds=10)
    assert p.processed == p.arrived > 5
