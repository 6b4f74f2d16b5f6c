"""Box filter, voxel grid and lag checks on hand-built evidence."""

from __future__ import annotations

import numpy as np
from evidence_factory import context, cylinder_marker, frame_run, frame_truth, published

from grader.checks.common import SKELETON_BOX, in_box
from grader.checks.preprocessing import (
    _probe_points,
    check_box_filter,
    check_lag,
    check_voxel_grid,
)
from grader.evidence import ProbeResult, RecordingRun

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
    assert res.details["stretch"] == 3.0
    assert res.score == 1.0 and "scaled" in res.output


def test_full_point_on_raw_times_survives_any_reference_speed():
    """Why the reference is timed only when raw times miss the lag point: scaling only helps."""
    rng = np.random.default_rng(11)
    for _ in range(40):
        base = float(rng.uniform(0.05, 2.5))
        ctx = _timing_ctx(base)
        for i, f in enumerate(ctx.run.recordings["timing:x"].frames):
            f.seconds = base * float(rng.uniform(0.5, 1.5)) if i % 3 else base
        raw = check_lag(ctx, {}).score
        for ref_seconds in (0.01, 0.15, 0.4, 2.0):
            ctx.timing_params["reference_nominal_seconds"] = 0.15
            ctx.reference_timing = RecordingRun(
                "timing:x", [frame_run(i, seconds=ref_seconds) for i in range(8)], 8)
            scaled = check_lag(ctx, {}).score
            assert scaled >= raw, (base, ref_seconds, raw, scaled)
            ctx.reference_timing = None
