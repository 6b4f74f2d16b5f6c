"""Measure the cost of a frame's picture (overlay, draw, JPEG) on 1280x720 organized clouds.

Each kind the grader makes is timed alone (a wide picture of a frame that lost points, a
thumbnail, a truth-review picture), then ``run_pictures`` as the report calls it; CPU ms are
checked against the 30 ms budget.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from grader.evidence import FrameRun, MarkerData, PublishedCloud, RecordingRun, RunEvidence
from grader.pictures.camera import fit_camera
from grader.pictures.frames import (
    THUMB,
    WIDE,
    encode,
    graded_overlay,
    run_pictures,
    truth_overlay,
)
from grader.recordings.decoded import FrameTruth, RecordingTruth
from grader.recordings.labels import label_points
from grader.recordings.model import OAKD_FRAME, Cloud
from grader.recordings.scenes import build_scene, poses, render

BOX = (np.array([-1.0, -0.6, 0.2]), np.array([1.0, 0.6, 2.0]))
BUDGET_MS = 30.0  # issue 10: a picture costs at most this much CPU a frame to make


def frames(n: int, seed: int) -> list[tuple[FrameTruth, FrameRun]]:
    """``n`` full-resolution frames of the rgbd_bag_2 scene, each with a plausible student run.

    The student's plane stage is the frame's voxelized non-plane points inside the box, its
    candidates those near a cylinder, and one upright marker stands on each cylinder.
    """
    scene = build_scene("rgbd_bag_2", seed)
    out = []
    for i, pose in enumerate(poses("rgbd_bag_2", n, seed)):
        r = render(scene, pose, i, seed)
        cloud = Cloud(r.xyz, r.rgb, r.height, r.width, r.stamp_ns, OAKD_FRAME)
        pl, cy = label_points(r.xyz, r.truth)
        ft = FrameTruth(i, r.stamp_ns, cloud, r.truth, pl, cy)
        fin = np.isfinite(r.xyz).all(axis=1)
        inbox = fin & np.all((r.xyz >= BOX[0]) & (r.xyz <= BOX[1]), axis=1)
        stage = r.xyz[inbox & (pl < 0)]
        stage = np.unique(np.floor(stage / 0.02), axis=0).astype(np.float32) * 0.02
        cand = r.xyz[inbox & (cy >= 0)][::10]
        clouds = [_cloud("pipeline/stage1_no_planes", stage),
                  _cloud("pipeline/stage3_candidates", cand)]
        markers = [MarkerData("viz/detections", c.color, k, 3, 0, OAKD_FRAME, tuple(c.center),
                              (0.7071, 0.0, 0.0, 0.7071), (2 * c.radius, 2 * c.radius, c.height),
                              (1.0, 0.0, 0.0, 0.8)) for k, c in enumerate(r.truth.cylinders)]
        out.append((ft, FrameRun(i, r.stamp_ns, True, 0.1, clouds=clouds, markers=markers)))
    return out


def _cloud(topic: str, xyz: np.ndarray) -> PublishedCloud:
    # Contiguous, as decode_cloud gives a published cloud's points.
    n = len(xyz)
    return PublishedCloud(topic, OAKD_FRAME, 1, n, 16, 16 * n, 16 * n, [],
                          Cloud(np.ascontiguousarray(xyz, np.float32), None, 1, n, 0, OAKD_FRAME))


def grade_inputs(data: list[tuple[FrameTruth, FrameRun]]
                 ) -> tuple[dict, RunEvidence, dict[str, RecordingTruth]]:
    """What the report hands :func:`run_pictures`: results whose checks lost points on every
    other frame (those get a wide picture, the rest thumbnails), the run and the recording."""
    lost = [{"frame": ft.index, "misses": [0],
             "truth": [{"color": c.color, "x": float(c.center[0]), "z": float(c.center[2])}
                       for c in ft.truth.cylinders]}
            for ft, _ in data[::2]]
    results = {"tests": [
        {"name": "Cylinders", "score": 5.0, "max_score": 10.0,
         "extra_data": {"check": "cylinder_f1", "details": {"recordings": {"bench": {
             "frames": lost}}}}},
        {"name": "Planes", "score": 10.0, "max_score": 10.0,
         "extra_data": {"check": "plane_removal", "details": {"recordings": {"bench": {
             "topic": "pipeline/stage1_no_planes"}}}}},
        {"name": "Box", "score": 5.0, "max_score": 5.0,
         "extra_data": {"check": "box_filter", "details": {"box": {
             "min": BOX[0].tolist(), "max": BOX[1].tolist()}}}},
    ]}
    evidence = RunEvidence(imported=True, constructed=True,
                           recordings={"bench": RecordingRun("bench", [fr for _, fr in data],
                                                             len(data))})
    truths = {"bench": RecordingTruth("bench", "", [ft for ft, _ in data], True)}
    return results, evidence, truths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=20261212)
    ap.add_argument("--budget", type=float, default=BUDGET_MS,
                    help="CPU ms a picture may cost (the issue's 30)")
    args = ap.parse_args()
    data = frames(args.frames, args.seed)
    cam = fit_camera(data[0][0].cloud)
    why = ["Cylinders: missed the red cylinder at x -0.40, z 1.30"]
    out = {"input": f"{cam.width}x{cam.height}", "frames": len(data),
           "load_average_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count()}
    for label, width in (("graded_wide", WIDE), ("graded_thumb", THUMB), ("truth_review", WIDE)):
        times, cpu, sizes = [], [], []
        for _ in range(args.repeat):
            for ft, fr in data:
                t0, c0 = time.perf_counter(), time.process_time()
                if label == "truth_review":
                    ov = truth_overlay(ft, ["a flag"], cam)
                else:
                    ov = graded_overlay(ft, fr, cam, plane_topic="pipeline/stage1_no_planes",
                                        candidate_topic="pipeline/stage3_candidates", box=BOX,
                                        cylinders={"misses": [0]}, why=why, max_width=width)
                _, w, h, n = encode(ft, ov, cam, width)
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
                sizes.append(n)
        out[label] = _row(times, cpu, sizes, f"{w}x{h}")
    # The whole of what a report's Frames section costs: run_pictures as render calls it
    # (faults read off results, topics found, camera fitted, every frame pictured).
    results, evidence, truths = grade_inputs(data)
    times, cpu = [], []
    for _ in range(args.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        pics = run_pictures(results, evidence, truths)
        times.append((time.perf_counter() - t0) / len(data))
        cpu.append((time.process_time() - c0) / len(data))
    rows = pics["lost"] + pics["rest"]
    out["run_pictures"] = _row(times, cpu, [p["bytes"] for p in rows],
                               f"{len(pics['lost'])} wide + {len(pics['rest'])} thumbnails")
    t0 = time.perf_counter()
    for ft, _ in data:
        fit_camera(ft.cloud)
    out["fit_camera_ms"] = round((time.perf_counter() - t0) / len(data) * 1000, 1)
    out["budget_cpu_ms"] = args.budget
    out["over_budget"] = [k for k in ("graded_wide", "graded_thumb", "truth_review", "run_pictures")
                          if out[k]["cpu_ms_per_frame_median"] > args.budget]
    print(json.dumps(out, indent=1))


def _row(times: list[float], cpu: list[float], sizes: list[int], picture: str) -> dict:
    # CPU time beside wall time: on a shared machine the wall clock also counts waiting.
    return {"ms_per_frame_median": round(float(np.median(times)) * 1000, 1),
            "ms_per_frame_max": round(float(np.max(times)) * 1000, 1),
            "cpu_ms_per_frame_median": round(float(np.median(cpu)) * 1000, 1),
            "cpu_ms_per_frame_max": round(float(np.max(cpu)) * 1000, 1),
            "picture": picture, "kB_median": round(float(np.median(sizes)) / 1024, 1)}


if __name__ == "__main__":
    main()
