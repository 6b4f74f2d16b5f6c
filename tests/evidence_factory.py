"""Build small but real evidence objects for check tests (no sandbox needed)."""

from __future__ import annotations

import numpy as np

from grader.checks.base import CheckContext
from grader.evidence import (
    FrameRun,
    MarkerData,
    Publish,
    PublishedCloud,
    RecordingRun,
    RunEvidence,
)
from grader.recordings.decoded import FrameTruth, RecordingTruth
from grader.recordings.model import OAKD_FRAME, Cloud
from grader.recordings.truth import Cylinder, Plane, TruthFrame

STAMP0 = 1765000000_500000000


def scene_points(seed: int = 0, n_floor: int = 6000, n_cyl: int = 1500):
    """A floor at y = 0.30 over a 4 m patch and one cylinder at (0.1, 0.1, 1.2)."""
    rng = np.random.default_rng(seed)
    floor = np.column_stack(
        [rng.uniform(-2, 2, n_floor), np.full(n_floor, 0.30), rng.uniform(0.1, 4.0, n_floor)]
    )
    theta = rng.uniform(np.pi * 0.6, np.pi * 1.4, n_cyl)  # the side facing the camera
    cyl = np.column_stack(
        [
            0.10 + 0.055 * np.sin(theta),
            rng.uniform(-0.10, 0.30, n_cyl),
            1.20 + 0.055 * np.cos(theta),
        ]
    )
    xyz = np.vstack([floor, cyl]).astype(np.float32)
    rgb = np.vstack([np.full((n_floor, 3), 120), np.tile([140, 160, 130], (n_cyl, 1))]).astype(
        np.uint8
    )
    nan = np.full((200, 3), np.nan, np.float32)
    xyz = np.vstack([xyz, nan])
    rgb = np.vstack([rgb, np.zeros((200, 3), np.uint8)])
    truth = TruthFrame(
        STAMP0,
        [Plane("floor", [0.0, -1.0, 0.0, 0.30])],
        [Cylinder("green", [0.10, 0.10, 1.20], [0.0, 1.0, 0.0], 0.055, 0.40, 1500)],
    )
    return xyz, rgb, truth


def frame_truth(index: int = 0, seed: int = 0) -> FrameTruth:
    xyz, rgb, truth = scene_points(seed)
    truth.stamp_ns = STAMP0 + index * 500_000_000
    cloud = Cloud(xyz, rgb, 1, len(xyz), truth.stamp_ns, OAKD_FRAME)
    plane = np.full(len(xyz), -1, np.int16)
    cyl = np.full(len(xyz), -1, np.int16)
    plane[:6000] = 0
    cyl[6000:7500] = 0
    return FrameTruth(index, truth.stamp_ns, cloud, truth, plane, cyl)


def published(topic: str, xyz: np.ndarray, frame_id: str = OAKD_FRAME, **kw) -> PublishedCloud:
    xyz = np.asarray(xyz, np.float32)
    n = len(xyz)
    fields = [{"name": c, "offset": 4 * i, "datatype": 7, "count": 1} for i, c in enumerate("xyz")]
    fields.append({"name": "rgb", "offset": 12, "datatype": 7, "count": 1})
    base = dict(
        topic=topic,
        frame_id=frame_id,
        height=1,
        width=n,
        point_step=16,
        row_step=16 * n,
        data_len=16 * n,
        fields=fields,
        cloud=Cloud(xyz, None, 1, n, 0, frame_id),
    )
    base.update(kw)
    return PublishedCloud(**base)


def cylinder_marker(
    x,
    y,
    z,
    r=0.055,
    q=(0.7071, 0.0, 0.0, 0.7071),
    topic="viz/detections",
    frame_id=OAKD_FRAME,
    ns="",
    text="",
    color=(0.0, 1.0, 0.0, 0.8),
) -> MarkerData:
    return MarkerData(topic, ns, 0, 3, 0, frame_id, (x, y, z), q, (2 * r, 2 * r, 0.4), color, text)


def context(
    frames: list[FrameRun],
    truths: list[FrameTruth],
    name: str = "rgbd_bag_0",
    config: dict | None = None,
    **kw,
) -> CheckContext:
    run = RunEvidence(imported=True, constructed=True, config=config or {})
    run.recordings[name] = RecordingRun(name, frames, len(frames))
    for extra_name, rec in kw.pop("extra_runs", {}).items():
        run.recordings[extra_name] = rec
    run.probes.update(kw.pop("probes", {}))
    return CheckContext(run=run, truths={name: RecordingTruth(name, name, truths)}, **kw)


def frame_run(index: int, clouds=(), markers=(), ok=True, seconds=0.05, error=None) -> FrameRun:
    pubs = [Publish(c.topic, "sensor_msgs/msg/PointCloud2") for c in clouds]
    pubs += [Publish(m.topic, "visualization_msgs/msg/MarkerArray") for m in markers]
    return FrameRun(
        index,
        STAMP0 + index * 500_000_000,
        ok,
        seconds,
        seconds,
        error,
        list(clouds),
        list(markers),
        pubs,
    )
