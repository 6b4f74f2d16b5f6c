"""Graded submissions built by hand for the report and checkoff tests: real checks, real results."""

from __future__ import annotations

import colorsys
import dataclasses
from pathlib import Path

import numpy as np
from evidence_factory import STAMP0, cylinder_marker, frame_run, frame_truth, published

from grader.checks import cylinders, labeling, planes, preprocessing, ros_integration  # noqa: F401
from grader.checks.base import REGISTRY, CheckContext
from grader.checks.labeling import HSV_ARRAYS, HSV_SCALAR, hsv_probe_colors
from grader.evidence import (
    FrameRun,
    GuardEvent,
    ProbeResult,
    Publish,
    RecordingRun,
    RunEvidence,
    StudentError,
)
from grader.geometry import in_box
from grader.recordings.decoded import RecordingTruth
from grader.results import DeductionResult, build_results
from grader.rubric import load_rubric

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = (ROOT / "reference" / "cylinder_node.py").read_text(encoding="utf-8")
SKELETON = (ROOT / "fixtures" / "submissions" / "skeleton" / "cylinder_node.py").read_text(
    encoding="utf-8")
BOX = (np.array([-1.0, -0.6, 0.2]), np.array([1.0, 0.6, 2.0]))
CFG = {"cfg": {"box_min": BOX[0].tolist(), "box_max": BOX[1].tolist(), "voxel_size": 0.02}}
TIMING = "timing:rgbd_bag_1"
SCENARIOS = ("reference", "skeleton", "fail_preprocessing", "fail_planes", "fail_cylinders",
             "fail_labels", "fail_ros", "crash", "hang", "banned", "half_cylinders")


def line_of(source: str, needle: str) -> int:
    """1-based line of the first line containing ``needle``."""
    for i, ln in enumerate(source.splitlines(), 1):
        if needle in ln:
            return i
    raise AssertionError(f"{needle!r} not in source")


def _finite(ft):
    xyz = ft.cloud.xyz
    return xyz[np.isfinite(xyz).all(axis=1)]


def voxelize(pts: np.ndarray, v: float = 0.02) -> np.ndarray:
    """Mean point per occupied voxel."""
    keys = np.floor(pts / v).astype(np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    out = np.zeros((inv.max() + 1, 3))
    np.add.at(out, inv, pts)
    return (out / np.bincount(inv)[:, None]).astype(np.float32)


def _good_frame(i: int, ft, *, marker_x=0.10, label="green", q=(0.7071, 0.0, 0.0, 0.7071),
                frame_id=None, box_pts=None, no_planes=None, seconds=0.05, marker_z=1.20
                ) -> FrameRun:
    pts = _finite(ft)
    boxed = pts[in_box(pts, *BOX)] if box_pts is None else box_pts
    cyl = ft.cloud.xyz[np.asarray(ft.cylinder_index) == 0]
    kw = {"frame_id": frame_id} if frame_id else {}
    clouds = [published("pipeline/stage0_box", boxed, **kw),
              published("pipeline/stage_voxel", voxelize(boxed), **kw),
              published("pipeline/stage1_no_planes", cyl if no_planes is None else no_planes, **kw)]
    marks = [cylinder_marker(marker_x, 0.10, marker_z, q=q, ns=label, text=label,
                             **({"frame_id": frame_id} if frame_id else {}))]
    fr = frame_run(i, clouds, marks, seconds=seconds)
    fr.publishes = [Publish(c.topic, "sensor_msgs/msg/PointCloud2",
                            {"width": c.width, "frame_id": c.frame_id}) for c in clouds]
    fr.publishes.append(Publish("viz/detections", "visualization_msgs/msg/MarkerArray",
                                {"markers": len(marks), "ns": label}))
    return fr


def _timing(seconds: float, n: int = 8, work: bool = True) -> RecordingRun:
    frames = []
    for i in range(n):
        clouds = [published("pipeline/stage0_box", np.zeros((10, 3)))] if work else []
        fr = frame_run(i, clouds, seconds=seconds)
        frames.append(fr)
    return RecordingRun(TIMING, frames, n)


def build(scenario: str, public_only: bool = False):
    """Grade a hand-built run with the real checks.

    Returns:
        ``(results, context)`` as ``grader run`` hands them to the report.
    """
    rubric = load_rubric()
    truths = [frame_truth(i, seed=i) for i in range(3)]
    source = REFERENCE
    graded = "cylinder_node.py"
    frames: list[FrameRun] = []
    timing_seconds = 0.12
    deductions: list[DeductionResult] = []
    ev = RunEvidence(imported=True, constructed=True, config=CFG,
                     node_class="CylinderProcessorNode", pipeline_class="CylinderPipeline",
                     subscriptions=[{"topic": "/oakd/points", "type": "sensor_msgs/msg/PointCloud2",
                                     "depth": 10}])
    stopped = None
    for i, ft in enumerate(truths):
        if scenario == "skeleton":
            fr = frame_run(i)
            fr.publishes = [Publish("viz/detections", "visualization_msgs/msg/MarkerArray",
                                    {"markers": 1})]
        elif scenario == "fail_preprocessing":
            fr = _good_frame(i, ft, box_pts=_finite(ft))
        elif scenario == "fail_planes":
            pts = _finite(ft)
            fr = _good_frame(i, ft, no_planes=pts[in_box(pts, *BOX)])
        elif scenario == "fail_cylinders":
            fr = _good_frame(i, ft, marker_x=0.60)
        elif scenario == "half_cylinders":
            # The axis on the surface: 4.5 cm toward the camera, a half-credit match each frame.
            fr = _good_frame(i, ft, marker_z=1.155)
        elif scenario == "fail_labels":
            fr = _good_frame(i, ft, label="red")
        elif scenario == "fail_ros":
            fr = _good_frame(i, ft, q=(0.0, 0.0, 0.0, 1.0))
            fr.clouds = [dataclasses.replace(c, data_len=3) for c in fr.clouds]
        elif scenario == "crash" and i >= 1:
            line = line_of(REFERENCE, "found.append(((center, axis, radius)")
            err = StudentError("exception", "AttributeError: 'CylinderPipeline' object has no "
                               "attribute 'last_found'", graded, line,
                               REFERENCE.splitlines()[line - 1].strip(),
                               [{"file": graded, "line": line, "func": "detect",
                                 "text": REFERENCE.splitlines()[line - 1].strip()}])
            fr = FrameRun(i, STAMP0 + i * 500_000_000, False, 0.2, 0.2, err)
        elif scenario == "hang" and i >= 1:
            continue
        else:
            fr = _good_frame(i, ft)
        frames.append(fr)
    if scenario == "skeleton":
        source, timing_seconds = SKELETON, 0.001
    if scenario == "fail_preprocessing":
        timing_seconds = 3.0
    if scenario == "hang":
        line = line_of(REFERENCE, "for _ in range(cfg.max_planes):")
        stopped = StudentError("timeout", "the callback ran past 20 s and was stopped", graded,
                               line, REFERENCE.splitlines()[line - 1].strip())
    if scenario == "banned":
        source = "import open3d as o3d\n" + REFERENCE
        graded = "banned_node.py"
        deductions.append(DeductionResult("banned_libraries", -5.0, "Banned library used: open3d", [
            {"file": graded, "line": 1, "column": 1, "text": "open3d", "rule": "banned-open3d",
             "source": "static scan", "message": "open3d is banned"}]))
        ev.guards.append(GuardEvent("import-banned", "open3d", graded, 1))
    rec = RecordingRun("rgbd_bag_0", frames, len(truths), stopped)
    ev.recordings["rgbd_bag_0"] = rec
    ev.recordings[TIMING] = _timing(timing_seconds, work=scenario != "skeleton")
    if scenario != "skeleton":
        rgb = hsv_probe_colors(rubric.seed, 1000)
        hsv = [(h * 360.0, s_, v) for h, s_, v in (colorsys.rgb_to_hsv(*c) for c in rgb)]
        ev.probes[HSV_SCALAR] = ProbeResult(HSV_SCALAR, "rgb_to_hsv", True, hsv)
        # The grader also tries array arguments; a scalar method fails on those, harmlessly.
        line = line_of(REFERENCE, "mx = max(r, g, b)")
        ev.probes[HSV_ARRAYS] = ProbeResult(HSV_ARRAYS, "rgb_to_hsv", False, error=StudentError(
            "exception", "ValueError: The truth value of an array is ambiguous", graded, line,
            "mx = max(r, g, b)"))
    ref_timing = _timing(0.15)
    truth = {"rgbd_bag_0": RecordingTruth("rgbd_bag_0", "rgbd_bag_0", truths)}
    stamps = [STAMP0 + k * 500_000_000 for k in range(8)]
    ctx = CheckContext(run=ev, truths=truth, scan={}, reference_timing=ref_timing,
                       timing_recording=TIMING, timing_stamps=stamps, public_only=public_only,
                       seed=rubric.seed, timing_params=dict(rubric.timing))
    checks = []
    for spec in rubric.checks(public_only):
        res = REGISTRY[spec.id](ctx, dict(spec.params))
        res.id, res.category, res.max_score, res.name = spec.id, spec.category, spec.points, spec.name
        res.score = float(min(max(res.score, 0.0), spec.points))
        checks.append(res)
    review = [{"kind": c.id, **r} for c in checks for r in c.review]
    results = build_results(
        rubric, checks, deductions,
        meta={"submission": f"{scenario}.zip", "graded_file": graded,
              "submission_sha256": f"{abs(hash(scenario)):064x}"[:64]},
        review=review, output="\n".join(f"{c.name}: {c.score:g}/{c.max_score:g}" for c in checks),
        execution_time=12.5,
    )
    scan = {"deducted": [], "review_findings": []}
    if scenario == "banned":
        scan["deducted"] = deductions[0].evidence
    context = {"evidence": ev, "reference_evidence": None, "truths": truth, "checks": checks,
               "scan": scan, "sources": {graded: source}, "timing_recording": TIMING,
               "timing_stamps": stamps, "timing": dict(rubric.timing),
               "public_only": public_only, "rubric": rubric}
    return results, context
