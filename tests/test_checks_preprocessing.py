"""Box filter, voxel grid and lag checks on hand-built evidence."""

from __future__ import annotations

import numpy as np
import pytest
from evidence_factory import context, cylinder_marker, frame_run, frame_truth, published

from grader.checks.common import SKELETON_BOX
from grader.checks.preprocessing import (
    _probe_points,
    check_box_filter,
    check_lag,
    check_voxel_grid,
)
from grader.evidence import ProbeResult, RecordingRun
from grader.geometry import in_box

CFG = {"cfg": {"box_min": [-1.0, -0.6, 0.2], "box_max": [1.0, 0.6, 2.0], "voxel_size": 0.02}}


def boxed(ft, lo=SKELETON_BOX[0], hi=SKELETON_BOX[1]):
    pts = ft.cloud.xyz[np.isfinite(ft.cloud.xyz).all(axis=1)]
    return pts[in_box(pts, lo, hi)]


def voxelize(pts, v=0.02):
    keys = np.floor(pts / v).astype(np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    out = np.zeros((inv.max() + 1, 3))
    np.add.at(out, inv, pts)
    return (out / np.bincount(inv)[:, None]).astype(np.float32)


def test_box_stage_published_exactly_passes():
    ft = [frame_truth(i, seed=i) for i in range(3)]
    frames = [frame_run(i, [published("pipeline/stage0_box", boxed(f))]) for i, f in enumerate(ft)]
    res = check_box_filter(context(frames, ft, config=CFG), {})
    assert res.score == 1.0, res.output
    assert "cfg.box_min" in res.output


def test_box_stage_with_points_outside_fails():
    ft = [frame_truth(0)]
    pts = ft[0].cloud.xyz[np.isfinite(ft[0].cloud.xyz).all(axis=1)]
    res = check_box_filter(context([frame_run(0, [published("s0", pts)])], ft, config=CFG), {})
    assert res.score == 0.0
    assert "No point" in res.output


def test_box_probe_mask_convention_passes_and_is_interpreted():
    ft = [frame_truth(0)]
    pts, _ = _probe_points(0)
    mask = in_box(pts, *SKELETON_BOX)
    probe = ProbeResult("box_filter", "box_filter", True, value=(mask,))
    res = check_box_filter(
        context([frame_run(0)], ft, config=CFG, probes={"box_filter": probe}), {}
    )
    assert res.score == 1.0
    assert any("mask" in i["how"] for i in res.interpretations)


def test_box_probe_none_scores_zero_with_the_reason():
    probe = ProbeResult("box_filter", "box_filter", True, value=None)
    res = check_box_filter(
        context([frame_run(0)], [frame_truth(0)], probes={"box_filter": probe}), {}
    )
    assert res.score == 0.0
    assert "skeleton's default box" in res.output


def test_voxel_stage_passes_and_random_subsample_fails():
    ft = [frame_truth(i, seed=i) for i in range(2)]
    good = [
        frame_run(i, [published("pipeline/stage1_voxel", voxelize(boxed(f)))])
        for i, f in enumerate(ft)
    ]
    assert check_voxel_grid(context(good, ft, config=CFG), {"count_tolerance": 0.02}).score == 1.0
    rng = np.random.default_rng(1)
    bad = []
    for i, f in enumerate(ft):
        b = boxed(f)
        bad.append(
            frame_run(i, [published("s", b[rng.choice(len(b), len(b) // 5, replace=False)])])
        )
    res = check_voxel_grid(context(bad, ft, config=CFG), {"count_tolerance": 0.02})
    assert res.score == 0.0, res.output


def _timing_ctx(seconds: float, work: bool = True):
    ft = [frame_truth(0)]
    marks = [cylinder_marker(0.1, 0.1, 1.2)] if work else []
    timing = RecordingRun(
        "timing:x", [frame_run(i, markers=marks, seconds=seconds) for i in range(8)], 8
    )
    ctx = context(
        [frame_run(0)],
        ft,
        extra_runs={"timing:x": timing},
        timing_recording="timing:x",
        timing_stamps=[1765000000_500000000 + i * 500_000_000 for i in range(8)],
        timing_params={"rate": 0.5, "queue_depth": 10, "simulate_seconds": 60},
    )
    return ctx


def test_lag_full_half_zero():
    params = {"full_fraction": 0.9, "half_fraction": 0.5}
    assert check_lag(_timing_ctx(0.3), params).score == 1.0
    assert check_lag(_timing_ctx(1.6), params).score == 0.5
    assert check_lag(_timing_ctx(4.0), params).score == 0.0


def test_lag_gives_nothing_to_a_node_that_does_nothing():
    res = check_lag(_timing_ctx(0.001, work=False), {})
    assert res.score == 0.0 and "no processing to time" in res.output


def test_lag_calibrates_on_a_slow_machine():
    ctx = _timing_ctx(1.6)
    ctx.timing_params["reference_nominal_seconds"] = 0.15
    ctx.reference_timing = RecordingRun(
        "timing:x", [frame_run(i, seconds=0.45) for i in range(8)], 8
    )
    res = check_lag(ctx, {})
    assert res.details["stretch"] == pytest.approx(3.0)
    assert res.score == 1.0 and "your times count 0.33x" in res.output


def test_lag_verdict_rests_on_the_cost_relative_to_the_reference():
    """The machine's speed scales the node and the reference alike: the verdict stays."""
    rng = np.random.default_rng(11)
    for _ in range(40):
        base, ref = float(rng.uniform(0.05, 2.5)), float(rng.uniform(0.05, 0.5))
        got = set()
        for machine in (0.5, 1.0, 2.0, 3.0):
            ctx = _timing_ctx(base * machine)
            ctx.timing_params["reference_nominal_seconds"] = 0.15
            ctx.reference_timing = RecordingRun(
                "timing:x", [frame_run(i, seconds=ref * machine) for i in range(8)], 8)
            got.add(check_lag(ctx, {}).score)
        assert len(got) == 1, (base, ref, got)


def test_lag_adds_the_modelled_checks_after_scaling():
    """Humble's element checks, charged at the rubric's rate, are the nominal machine's
    seconds: added to the scaled measured cost, not scaled themselves, and said first."""
    ctx = _timing_ctx(0.6)  # 0.3 s on the nominal machine: the reference takes 0.3 s here
    ctx.timing_params.update(reference_nominal_seconds=0.15, humble_check_ns_per_element=100.0)
    ctx.reference_timing = RecordingRun(
        "timing:x", [frame_run(i, seconds=0.3) for i in range(8)], 8)
    _set(ctx, checked=15_000_000)  # 15 MB a frame at 100 ns: 1.5 s
    res = check_lag(ctx, {})
    # 0.3 + 1.5 = 1.8 s a frame: half (1.44 s within the band is still half). Scaling the
    # modelled part too (0.3 + 0.75) or leaving it out would give the full point.
    assert res.score == 0.5
    assert res.details["modelled"] == [pytest.approx(1.5)] * 8
    lines = res.output.splitlines()
    assert lines[0].startswith("Measured: your callback's own work") and "600 ms" in lines[0]
    assert lines[1].startswith("Modelled: 15.0 MB a frame") and "1500 ms" in lines[1]
    assert lines[2].startswith("Fix: assign an array.array('B')")
    assert "median with the modelled time added 1800 ms, 12.0 times the reference's" in res.output
    assert "At --rate 0.5 a cloud arrives" in res.output
    # the same frames under Jazzy's setters: nothing checked, nothing charged
    _set(ctx, checked=0)
    assert check_lag(ctx, {}).score == 1.0


def test_lag_grades_of_one_median_get_one_verdict():
    """The playback runs each frame at the median cost of the frames that ended alike: a grade
    whose frames spread around the same median (its slow frames slower, its fast ones faster)
    gets the verdict of one whose frames all cost the median. Replayed frame by frame, the
    spread one lost the edge (its mean is 1.29 s, not 1.27 s)."""
    def lag(costs):
        ctx = _timing_ctx(1.0)
        for f, c in zip(ctx.run.recordings["timing:x"].frames, costs):
            f.seconds = f.cpu_seconds = c
        return check_lag(ctx, {})

    even = lag([1.27] * 8)
    spread = lag([1.0, 1.0, 1.0, 1.27, 1.27, 1.6, 1.6, 1.6])
    assert even.score == spread.score == 1.0 and "On the edge" in spread.output
    assert spread.details["seconds"]["typical"] == [pytest.approx(1.27)] * 8
    # A node that returns early on some clouds keeps both costs: like frames share a median.
    ctx = _timing_ctx(1.0)
    frames = ctx.run.recordings["timing:x"].frames
    for f in frames[::2]:
        f.markers, f.publishes = [], []
        f.seconds = f.cpu_seconds = 0.01
    res = check_lag(ctx, {})
    assert res.details["groups"][:2] == ["silent", "answered"]
    assert res.details["seconds"]["typical"][:2] == [pytest.approx(0.01), pytest.approx(1.0)]


def _set(ctx, **kw):
    for f in ctx.run.recordings["timing:x"].frames:
        for k, v in kw.items():
            setattr(f, k, v)
    return ctx


def test_lag_charges_cpu_time_not_the_wait_for_a_cpu():
    # 3 s on the clock, 0.3 s of it on the CPU and the rest waiting for one (a loaded machine).
    ctx = _set(_timing_ctx(3.0), cpu_seconds=0.3, run_delay=2.7)
    res = check_lag(ctx, {})
    assert res.score == 1.0 and "median 300 ms" in res.output
    assert "your callback waited" not in res.output and not res.review
    # The same 2.7 s off the CPU not waiting for one is the node's own wait (a sleep): it
    # delays the next cloud under ROS as work does, so it is charged, and said.
    ctx = _set(_timing_ctx(3.0), cpu_seconds=0.3, run_delay=0.0)
    res = check_lag(ctx, {})
    assert res.score == 0.0 and "median 3000 ms" in res.output
    assert "a median 2700 ms a frame your callback waited" in res.output
    assert res.review and "off the CPU" in res.review[0]["why"]


def test_lag_charges_threads_no_more_than_the_clock():
    # Four threads busy for 0.5 s: 2 s of CPU time, charged as the 0.5 s it took.
    res = check_lag(_set(_timing_ctx(0.5), cpu_seconds=2.0), {})
    assert res.details["durations"] == [0.5] * 8 and res.score == 1.0


def test_lag_keeps_the_median_of_the_runs():
    # One run slowed by the machine does not cost the point; one lucky run does not earn it.
    ctx = _set(_timing_ctx(1.6), costs=[1.6, 0.3, 0.35])
    ctx.run.recordings["timing:x"].runs = 3
    res = check_lag(ctx, {})
    assert res.score == 1.0 and "the median of 3 runs" in res.output
    assert res.details["durations"] == [0.35] * 8
    lucky = _set(_timing_ctx(1.6), costs=[1.6, 1.5, 0.3])
    lucky.run.recordings["timing:x"].runs = 3
    assert check_lag(lucky, {}).details["durations"] == [1.5] * 8


def test_lag_on_the_edge_gives_the_higher_verdict():
    # 1.4 s a frame: the backlog grows at one cloud a second, so half a point.
    far = check_lag(_set(_timing_ctx(1.4), costs=[1.4, 1.6]), {})
    assert far.score == 0.5 and "On the edge" not in far.output
    # 1.2 s: within the measurement's spread (20%) of keeping up, so the full point.
    res = check_lag(_set(_timing_ctx(1.2), costs=[1.2, 1.236]), {})
    assert res.score == 1.0 and "On the edge" in res.output, res.output
    assert res.details["seconds"]["on_edge"] is True
    assert res.details["seconds"]["spread"] == pytest.approx(0.03, abs=0.001)
    assert "its runs in this one disagree by 3%" in res.output
    assert "the measurement spreads by 20% between grades" in res.output
    # The band does not move with how much the runs disagree: where it starts is fixed.
    assert check_lag(_set(_timing_ctx(1.4), costs=[1.4, 2.4]), {}).score == 0.5
    # The half threshold has its edge too (2.05 s answers under half of the clouds).
    assert check_lag(_set(_timing_ctx(2.45), costs=[2.45]), {}).score == 0.5
    assert check_lag(_set(_timing_ctx(2.6), costs=[2.6]), {}).score == 0.0


def test_lag_counts_skipped_clouds_as_not_answered():
    ctx = _timing_ctx(0.1)
    for f in ctx.run.recordings["timing:x"].frames[1::2]:
        f.markers, f.publishes, f.answered_later = [], [], True  # silent; answered when fed again
    res = check_lag(ctx, {})
    assert res.details["skipped_frames"] == [1, 3, 5, 7]
    assert res.details["simulation"]["processed_fraction"] == 1.0
    assert 0.5 <= res.details["simulation"]["answered_fraction"] < 0.55
    assert res.score == 0.5 and "skipped 4 of 8 timing clouds" in res.output
    # Silent on those frames however they come (answered_later False): not a skip, not here.
    for f in ctx.run.recordings["timing:x"].frames[1::2]:
        f.answered_later = False
    assert check_lag(ctx, {}).score == 1.0
