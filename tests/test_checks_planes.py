"""Plane removal check on real numpy scenes (a floor, walls, a table and cylinders)."""

from __future__ import annotations

import numpy as np
import pytest

from grader.checks.base import CheckContext
from grader.checks.planes import (
    DEFAULTS,
    FrameOutcome,
    PlaneMeasurement,
    RecordingOutcomes,
    frame_verdict,
    measure_planes,
    plane_probe_input,
    plane_probes,
    plane_removal,
    plane_verdict,
)
from grader.checks.steps import ProbeSummary
from grader.evidence import (
    FrameRun,
    MarkerData,
    ProbeResult,
    PublishedCloud,
    RecordingRun,
    RunEvidence,
    StudentError,
)
from grader.recordings.decoded import FrameTruth, RecordingTruth
from grader.recordings.model import Cloud
from grader.recordings.truth import Cylinder, Plane, TruthFrame

FLOOR_Y = 0.30
R = 0.055
PARAMS = {"removed_fraction": 0.90, "kept_fraction": 0.90, "grid": 0.04}


# ----------------------------------------------------------------------------- scene helpers
# (imported by the other check tests)


def _cylinder_points(x: float, z: float, rng: np.random.Generator, n: int = 1500) -> np.ndarray:
    ang = np.arctan2(-z, -x) + rng.uniform(-np.pi / 2, np.pi / 2, n)
    y = rng.uniform(FLOOR_Y - 0.40, FLOOR_Y, n)
    pts = np.column_stack([x + R * np.cos(ang), y, z + R * np.sin(ang)])
    return pts + rng.normal(0, 0.002, pts.shape)


def scene(
    cylinders: list[tuple[str, float, float]] | None = None,
    *,
    wall_z: float | None = None,
    table: bool = False,
    seed: int = 0,
    index: int = 0,
) -> FrameTruth:
    """One input frame: a floor at y = 0.30, optional wall and table, upright cylinders."""
    rng = np.random.default_rng(seed)
    if cylinders is None:
        cylinders = [("red", -0.3, 1.0), ("green", 0.3, 1.4)]
    parts, planes, cyls = [], [Plane("floor", [0.0, 1.0, 0.0, -FLOOR_Y])], []
    zmax = wall_z if wall_z is not None else 2.6
    n = 9000
    parts.append(
        np.column_stack(
            [
                rng.uniform(-1.2, 1.2, n),
                FLOOR_Y + rng.normal(0, 0.003, n),
                rng.uniform(0.3, zmax, n),
            ]
        )
    )
    if wall_z is not None:
        planes.append(Plane("wall", [0.0, 0.0, 1.0, -wall_z]))
        parts.append(
            np.column_stack(
                [
                    rng.uniform(-1.2, 1.2, 9000),
                    rng.uniform(-0.7, FLOOR_Y - 0.01, 9000),
                    wall_z + rng.normal(0, 0.003, 9000),
                ]
            )
        )
    if table:
        planes.append(Plane("table", [0.0, 1.0, 0.0, 0.0]))
        parts.append(
            np.column_stack(
                [
                    rng.uniform(0.5, 0.9, 3000),
                    rng.normal(0, 0.003, 3000),
                    rng.uniform(0.6, 1.0, 3000),
                ]
            )
        )
    for color, x, z in cylinders:
        pts = _cylinder_points(x, z, rng)
        parts.append(pts)
        cyls.append(Cylinder(color, [x, FLOOR_Y - 0.20, z], [0.0, -1.0, 0.0], R, 0.40, len(pts)))
    xyz = np.vstack(parts).astype(np.float32)
    rgb = np.full((len(xyz), 3), 128, dtype=np.uint8)
    stamp = 1_000_000_000 + index * 500_000_000
    cloud = Cloud(xyz, rgb, 1, len(xyz), stamp_ns=stamp, frame_id="oakd_rgb_camera_optical_frame")
    return FrameTruth(index, stamp, cloud, TruthFrame(stamp, planes, cyls))


def voxel(xyz: np.ndarray, size: float = 0.02) -> np.ndarray:
    """A student's voxel grid: the mean of the points in each voxel."""
    keys = np.floor(xyz / size).astype(np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    sums = np.zeros((inv.max() + 1, 3))
    np.add.at(sums, inv, xyz)
    return sums / np.bincount(inv)[:, None]


def in_box(xyz: np.ndarray) -> np.ndarray:
    lo, hi = np.array([-1.0, -0.6, 0.2]), np.array([1.0, 0.6, 2.0])
    return np.all((xyz >= lo) & (xyz <= hi), axis=1)


def published(topic: str, xyz: np.ndarray) -> PublishedCloud:
    xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    n = len(xyz)
    return PublishedCloud(
        topic, "oakd_rgb_camera_optical_frame", 1, n, 16, 16 * n, 16 * n, [], Cloud(xyz, None, 1, n)
    )


def cylinder_marker(
    x: float,
    z: float,
    r: float = R,
    *,
    ns: str = "cylinders",
    mid: int = 0,
    color=(1.0, 0.0, 0.0, 0.8),
    text: str = "",
    topic: str = "viz/detections",
) -> MarkerData:
    return MarkerData(
        topic,
        ns,
        mid,
        3,
        0,
        "oakd_rgb_camera_optical_frame",
        (x, 0.0, z),
        (0.7071, 0.0, 0.0, 0.7071),
        (2 * r, 2 * r, 0.4),
        color,
        text,
    )


def delete_all(topic: str = "viz/detections") -> MarkerData:
    return MarkerData(
        topic,
        "",
        0,
        0,
        3,
        "",
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0, 1.0),
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0, 0.0),
    )


def frame_run(ft: FrameTruth, clouds=(), markers=(), error: StudentError | None = None) -> FrameRun:
    return FrameRun(
        ft.index,
        ft.stamp_ns,
        error is None,
        0.1,
        error=error,
        clouds=list(clouds),
        markers=list(markers),
    )


def context(
    truth_frames: list[FrameTruth], runs: list[FrameRun], name: str = "rec", probes=None, **run_kw
) -> CheckContext:
    run = RunEvidence(imported=True, constructed=True, **run_kw)
    run.recordings[name] = RecordingRun(name, runs, frames_total=len(truth_frames))
    if probes:
        run.probes.update(probes)
    return CheckContext(run=run, truths={name: RecordingTruth(name, f"/x/{name}", truth_frames)})


def good_removal(ft: FrameTruth) -> np.ndarray:
    """What a correct node publishes after plane removal: box, voxels, no floor or table."""
    xyz = ft.cloud.xyz.astype(np.float64)
    xyz = voxel(xyz[in_box(xyz)])
    keep = np.abs(xyz[:, 1] - FLOOR_Y) > 0.02
    keep &= ~(
        (np.abs(xyz[:, 1]) < 0.02)
        & (xyz[:, 0] > 0.45)
        & (xyz[:, 0] < 0.95)
        & (xyz[:, 2] > 0.55)
        & (xyz[:, 2] < 1.05)
    )
    return xyz[keep]


# ----------------------------------------------------------------------------- tests


def test_correct_removal_passes_and_picks_the_right_topic() -> None:
    frames = [scene(seed=i, index=i, table=(i == 1)) for i in range(3)]
    runs = []
    for ft in frames:
        box = voxel(ft.cloud.xyz[in_box(ft.cloud.xyz)].astype(float))
        runs.append(
            frame_run(
                ft,
                [
                    published("pipeline/stage0_box", box),
                    published("pipeline/stage1_no_planes", good_removal(ft)),
                ],
            )
        )
    res = plane_removal(context(frames, runs), PARAMS)
    assert res.score == pytest.approx(3.0)
    assert res.details["recordings"]["rec"]["topic"] == "pipeline/stage1_no_planes"
    assert "pipeline/stage1_no_planes" in res.output
    assert res.details["recordings"]["rec"]["topics"]["pipeline/stage0_box"] == 0


def test_floor_left_in_fails_every_frame() -> None:
    frames = [scene(seed=i, index=i) for i in range(2)]
    runs = [
        frame_run(ft, [published("stage", voxel(ft.cloud.xyz[in_box(ft.cloud.xyz)].astype(float)))])
        for ft in frames
    ]
    res = plane_removal(context(frames, runs), PARAMS)
    assert res.score == 0.0
    assert "removed" in res.output and "frame 0" in res.output


def test_proportional_frames_and_a_crash_with_the_error_line() -> None:
    frames = [scene(seed=i, index=i) for i in range(5)]
    err = StudentError(
        "exception",
        "AttributeError: 'CylinderPipeline' object has no attribute 'last'",
        "node.py",
        88,
    )
    runs = [
        frame_run(frames[0], [published("t", good_removal(frames[0]))]),
        frame_run(frames[1], [published("t", good_removal(frames[1]))]),
        # frame 2 raised after publishing a good cloud: what it published counts
        frame_run(frames[2], [published("t", good_removal(frames[2]))], error=err),
        # frame 3: no cloud at all
        frame_run(frames[3], []),
        # frame 4 raised before publishing anything: the error is the reason
        frame_run(frames[4], [], error=err),
    ]
    res = plane_removal(context(frames, runs), PARAMS)
    assert res.score == pytest.approx(3.0 * 3 / 5)
    assert "frame 4: the node raised an error on this frame" in res.output
    assert "node.py:88" in res.output
    assert "frame 3: nothing was published on t" in res.output


def test_the_stage_named_after_plane_removal_is_judged() -> None:
    ft = scene(seed=3)
    xyz = good_removal(ft)
    kept_plane = voxel(ft.cloud.xyz[in_box(ft.cloud.xyz)].astype(float))  # nothing removed
    pubs = [published("/a/stage1_no_planes", kept_plane), published("/a/stage3_candidates", xyz)]
    res = plane_removal(context([ft], [frame_run(ft, pubs)]), PARAMS)
    assert res.score == 0.0
    assert "read /a/stage1_no_planes" in res.output
    # Without a stage named for it, the best passing topic is read, as before.
    pubs = [published("/a/stage1_voxel", kept_plane), published("/a/candidates", xyz)]
    res = plane_removal(context([ft], [frame_run(ft, pubs)]), PARAMS)
    assert res.score == 3.0
    assert "read /a/candidates" in res.output


def test_cylinders_removed_too_fails() -> None:
    ft = scene()
    xyz = good_removal(ft)
    # A node that also drops everything below y = 0.1 loses half of each cylinder.
    res = plane_removal(
        context([ft], [frame_run(ft, [published("t", xyz[xyz[:, 1] < 0.1])])]), PARAMS
    )
    assert res.score == 0.0
    assert "cylinders only" in res.output


def test_wall_dominant_scene_removing_the_wall_fails() -> None:
    ft = scene(wall_z=1.6, cylinders=[("blue", 0.0, 1.2)])
    xyz = voxel(ft.cloud.xyz[in_box(ft.cloud.xyz)].astype(float))
    wrong = xyz[np.abs(xyz[:, 2] - 1.6) > 0.02]  # took the wall for the plane
    res = plane_removal(context([ft], [frame_run(ft, [published("t", wrong)])]), PARAMS)
    assert res.score == 0.0
    assert "removed the wall instead of the floor" in res.output
    right = plane_removal(
        context([ft], [frame_run(ft, [published("t", good_removal(ft))])]), PARAMS
    )
    assert right.score == pytest.approx(3.0)


def test_nan_points_are_ignored_and_said() -> None:
    ft = scene()
    xyz = good_removal(ft)
    xyz = np.vstack([xyz, np.full((7, 3), np.nan), [[np.inf, 0, 1]]])
    res = plane_removal(context([ft], [frame_run(ft, [published("t", xyz)])]), PARAMS)
    assert res.score == pytest.approx(3.0)
    assert "8 NaN/infinite" in res.output


def test_never_imported_scores_zero_with_the_import_error() -> None:
    ft = scene()
    run = RunEvidence(
        imported=False,
        import_error=StudentError(
            "exception", "ModuleNotFoundError: No module named 'open3d'", "node.py", 3
        ),
    )
    res = plane_removal(
        CheckContext(run=run, truths={"rec": RecordingTruth("rec", "", [ft])}), PARAMS
    )
    assert res.score == 0.0
    assert "never ran" in res.output and "open3d" in res.output


def test_empty_evidence_and_no_truth_frames() -> None:
    res = plane_removal(
        CheckContext(run=RunEvidence(imported=True, constructed=True), truths={}), PARAMS
    )
    assert res.score == 0.0 and res.review
    ft = scene()
    ft.truth = None
    res = plane_removal(context([ft], []), PARAMS)
    assert "no truth frames" in res.output


def test_plane_probe_is_reported_not_scored() -> None:
    ft = scene()
    pts, floor = plane_probe_input(0)
    probe = ProbeResult(
        "find_plane_ransac", "find_plane_ransac", True, (np.array([0.0, -1.0, 0.0]), 0.30, floor)
    )
    res = plane_removal(
        context(
            [ft],
            [frame_run(ft, [published("t", good_removal(ft))])],
            probes={"find_plane_ransac": probe},
        ),
        PARAMS,
    )
    assert res.score == pytest.approx(3.0)
    assert res.details["probe"]["convention"] == "(normal, d, mask)"
    assert res.details["probe"]["angle_error_deg"] == pytest.approx(0.0, abs=1e-6)
    assert res.details["probe"]["d_error"] == pytest.approx(0.0, abs=1e-6)
    assert "(normal, d, mask)" in res.output


def test_plane_probes_are_deterministic() -> None:
    a, b = plane_probes(7), plane_probes(7)
    assert a[0].name == "find_plane_ransac" and "find_plane_ransac" in a[0].methods
    assert np.array_equal(a[0].args[0], b[0].args[0])
    assert 2900 <= len(a[0].args[0]) <= 3300


def _ransac_remove(
    p: np.ndarray, rng: np.random.Generator, *, vertical_only: bool, dist: float = 0.02
) -> np.ndarray:
    """A student's plane RANSAC: remove the best plane (with or without the normal check)."""
    best = None
    for _ in range(150):
        a, b, c = p[rng.choice(len(p), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) == 0:
            continue
        n /= np.linalg.norm(n)
        if vertical_only and abs(n[1]) < 0.85:
            continue
        inl = np.abs(p @ n - n @ a) < dist
        if best is None or inl.sum() > best.sum():
            best = inl
    return p[~best]


def test_rendered_wall_scene_right_and_wrong_ransac() -> None:
    from grader.recordings.scenes import render_recording

    fts, right, wrong = [], [], []
    rng = np.random.default_rng(1)
    for i, r in enumerate(render_recording("stress_wall", 20261212, n=2, step=4)):
        ft = FrameTruth(i, r.stamp_ns, Cloud(r.xyz, r.rgb, r.height, r.width, r.stamp_ns), r.truth)
        fts.append(ft)
        p = r.xyz[np.isfinite(r.xyz).all(axis=1)].astype(float)
        p = voxel(p[in_box(p)])
        right.append(frame_run(ft, [published("t", _ransac_remove(p, rng, vertical_only=True))]))
        wrong.append(frame_run(ft, [published("t", _ransac_remove(p, rng, vertical_only=False))]))
    assert any(pl.kind == "wall" for pl in fts[0].truth.planes)
    assert plane_removal(context(fts, right), PARAMS).score == pytest.approx(3.0)
    res = plane_removal(context(fts, wrong), PARAMS)
    assert res.score == 0.0
    assert "removed the wall instead of the floor" in res.output


def test_truth_cells_and_the_box_copy_shortcut_agree_with_the_set_tests(tmp_path) -> None:
    """Stored truth cells read back equal; the box's own rows are judged as the sets judge them."""
    from grader.checks import planes as P
    from grader.checks.common import input_match
    from grader.geometry import input_box
    from grader.recordings.derivedcache import FrameStore

    params = {**P.DEFAULTS, **PARAMS}
    for seed, table in ((0, False), (1, True)):
        plain = scene(seed=seed, table=table)
        want = P.truth_cells(plain, params)
        for _ in range(2):  # made and stored, then read back
            ft = scene(seed=seed, table=table)
            ft.store = FrameStore(tmp_path / f"d{seed}", 0)
            got = P.truth_cells(ft, params)
            for a, b in ((got.removable, want.removable), (got.cylinders, want.cylinders),
                         (got.walls, want.walls)):
                assert a.keys() == b.keys()
                assert all(np.array_equal(a[k], b[k]) for k in a)
        # The box stage published as the box's rows: the shortcut's outcome is the measured one.
        box = input_box(plain, *P.box_of(params))
        pc = published("pipeline/stage0_box", box.xyz)
        input_match(plain, pc, box)
        fr = frame_run(plain, [pc])
        short = P.judge_frame(plain, fr, None, "pipeline/stage0_box", want, params)
        measured = P.FrameOutcome(plain.index, True)
        _, _, pi, ci, pcells = P._published(plain, pc, params)
        P._measure(measured, want, pi, ci, pcells, params)
        assert (short.removed, short.kept, short.wall_kept, short.per_plane) == (
            measured.removed, measured.kept, measured.wall_kept, measured.per_plane)


# ----------------------------------------------------------------------------- measure, verdict


def test_frame_verdict_holds_each_share_to_its_fraction() -> None:
    p = {**DEFAULTS, **PARAMS}

    def judged(**shares):
        v = frame_verdict(FrameOutcome(0, True, **shares), p)
        return v.removed_ok, v.wall_ok, v.kept_ok, v.passed

    assert judged(removed=0.95, kept=0.9, wall_kept=0.5) == (True, True, True, True)
    assert judged(removed=0.89, kept=0.95) == (False, True, True, False)
    assert judged(removed=0.95, kept=0.89) == (True, True, False, False)
    assert judged(removed=0.2, wall_kept=0.1) == (False, False, True, False)
    assert judged() == (True, True, True, True)  # nothing to judge on this frame
    v = frame_verdict(FrameOutcome(0, True, removed=0.8), {**p, "removed_fraction": 0.75})
    assert v.passed and v.removed_fraction == 0.75


def test_measure_planes_reads_the_named_stage_and_counts_frames() -> None:
    frames = [scene(seed=i, index=i) for i in range(3)]
    runs = []
    for i, ft in enumerate(frames):
        box = voxel(ft.cloud.xyz[in_box(ft.cloud.xyz)].astype(float))
        after = good_removal(ft) if i < 2 else box  # the last frame leaves the floor in
        runs.append(frame_run(ft, [published("pipeline/stage0_box", box),
                                   published("pipeline/stage1_no_planes", after)]))
    m = measure_planes(context(frames, runs), {**DEFAULTS, **PARAMS})
    (r,) = m.recordings
    assert r.topic == "pipeline/stage1_no_planes"
    assert r.topics == {"pipeline/stage0_box": 0, "pipeline/stage1_no_planes": 2}
    assert (m.passed, m.frames, r.skipped, r.ran) == (2, 3, 0, True)
    ok, _, left_in = r.outcomes
    assert ok.removed >= 0.9 and ok.kept >= 0.9
    assert left_in.removed < 0.1 and not left_in.passed
    assert plane_verdict(m, {**DEFAULTS, **PARAMS}).score == 2.0
    assert plane_verdict(m, {**DEFAULTS, "points": 1.5}).score == 1.0


def test_plane_verdict_is_zero_and_unjudged_without_a_run_or_frames() -> None:
    probe = ProbeSummary("", {}, [], [])
    for m in (PlaneMeasurement(probe, "The node never ran."), PlaneMeasurement(probe),
              PlaneMeasurement(probe, recordings=[RecordingOutcomes("rec", None, [])])):
        v = plane_verdict(m, DEFAULTS)
        assert (v.score, v.max_score, v.judged) == (0.0, 3.0, False)
    m = PlaneMeasurement(probe, recordings=[
        RecordingOutcomes("rec", "t", [FrameOutcome(0, True), FrameOutcome(1, False),
                                       FrameOutcome(2, False)])
    ])
    assert plane_verdict(m, DEFAULTS).score == 1.0
