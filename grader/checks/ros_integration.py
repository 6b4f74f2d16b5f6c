"""ROS integration: well-formed stage clouds and upright CYLINDER markers for RViz."""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any

import numpy as np

from grader.checks.base import CheckContext, CheckResult, register
from grader.checks.common import not_run_reason
from grader.evidence import MarkerData, PublishedCloud

CYLINDER = 3
DATATYPE_SIZE = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}


def cloud_problem(pc: PublishedCloud, input_frame: str) -> str | None:
    """Why a published cloud is not well-formed for RViz, or None when it is."""
    if pc.problem:
        return pc.problem
    if pc.height * pc.width and pc.data_len != pc.row_step * pc.height:
        return f"len(data) = {pc.data_len} but row_step * height = {pc.row_step * pc.height}"
    if pc.row_step < pc.point_step * pc.width:
        return f"row_step {pc.row_step} < point_step {pc.point_step} × width {pc.width}"
    spans = []
    names = set()
    for f in pc.fields:
        size = DATATYPE_SIZE.get(int(f.get("datatype", 0)))
        if size is None:
            return f"field {f.get('name')!r} has an unknown datatype {f.get('datatype')}"
        end = int(f.get("offset", 0)) + size * max(1, int(f.get("count", 1)))
        if end > pc.point_step:
            return f"field {f.get('name')!r} ends at byte {end}, past point_step {pc.point_step}"
        spans.append((int(f.get("offset", 0)), end, f.get("name")))
        names.add(f.get("name"))
    spans.sort()
    for (_a0, a1, an), (b0, _b1, bn) in zip(spans, spans[1:]):
        if b0 < a1:
            return f"fields {an!r} and {bn!r} overlap"
    if not {"x", "y", "z"} <= names:
        return "no x, y and z fields"
    if pc.frame_id != input_frame:
        return f"frame_id {pc.frame_id!r}, not the input's {input_frame!r}"
    return None


def _input_frame(ctx: CheckContext, recording: str) -> str:
    truth = ctx.truths.get(recording)
    if truth and truth.frames:
        return truth.frames[0].cloud.frame_id or "oakd_rgb_camera_optical_frame"
    return "oakd_rgb_camera_optical_frame"


@register("stage_clouds")
def check_stage_clouds(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """At least one well-formed stage PointCloud2 in the input's frame."""
    res = CheckResult("stage_clouds", "ros_integration", "Stage clouds", 0.0, 0.5, "")
    why = not_run_reason(ctx.run)
    stats: dict[str, dict[str, Any]] = defaultdict(lambda: {"count": 0, "good": 0, "problem": None})
    for name, rec in ctx.run.recordings.items():
        frame_id = _input_frame(ctx, name)
        for fr in rec.frames:
            for pc in fr.clouds:
                st = stats[pc.topic]
                st["count"] += 1
                problem = cloud_problem(pc, frame_id)
                if problem is None:
                    st["good"] += 1
                elif st["problem"] is None:
                    st["problem"] = f"frame {fr.index} of {name}: {problem}"
    res.details["topics"] = {t: dict(s) for t, s in stats.items()}
    good = [t for t, s in stats.items() if s["count"] and s["good"] / s["count"] >= 0.9]
    lines = []
    if why:
        lines.append(f"Nothing published: {why}.")
    for topic, st in sorted(stats.items()):
        line = f"{topic}: {st['good']} of {st['count']} clouds well-formed"
        if st["problem"]:
            line += f" (first problem: {st['problem']})"
        lines.append(line + ".")
    if good:
        res.score = 0.5
        lines.append(f"Half point: {', '.join(sorted(good))} well-formed in the input's frame.")
    else:
        lines.append(
            "No point: publish at least one pipeline stage as a PointCloud2 whose fields "
            "fit point_step, len(data) == row_step * height, in the input's frame_id."
        )
    res.output = "\n".join(lines)
    return res


def marker_axis(q: tuple[float, float, float, float]) -> np.ndarray | None:
    """The marker's z axis in its frame, from an (x, y, z, w) quaternion."""
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        return None
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def cylinder_markers(ctx: CheckContext) -> list[tuple[str, int, MarkerData]]:
    """Every ADD CYLINDER marker published: (recording, frame index, marker)."""
    out = []
    for name, rec in ctx.run.recordings.items():
        if name == ctx.timing_recording:
            continue
        for fr in rec.frames:
            for m in fr.markers:
                if m.type == CYLINDER and m.action == 0:
                    out.append((name, fr.index, m))
    return out


@register("markers")
def check_markers(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """A MarkerArray of upright CYLINDER markers in the input frame."""
    tol = math.radians(float(params.get("upright_tolerance_deg", 10)))
    res = CheckResult("markers", "ros_integration", "Markers", 0.0, 0.5, "")
    why = not_run_reason(ctx.run)
    markers = cylinder_markers(ctx)
    types = {
        p.topic: p.type
        for rec in ctx.run.recordings.values()
        for fr in rec.frames
        for p in fr.publishes
    }
    upright = wrong_frame = lying = 0
    example_lying = None
    per_frame: dict[tuple[str, int], list[int]] = {}  # (recording, frame) -> [markers, bad]
    for name, idx, m in markers:
        axis = marker_axis(m.orientation)
        # A marker RViz cannot place (NaN/inf position or size) is not an upright cylinder.
        placed = all(math.isfinite(v) for v in (*m.position, *m.scale))
        is_up = placed and axis is not None and abs(axis[1]) >= math.cos(tol)
        frame_ok = m.frame_id == _input_frame(ctx, name)
        upright += int(is_up and frame_ok)
        wrong_frame += int(not frame_ok)
        if not is_up:
            lying += 1
            example_lying = example_lying or (name, idx, m)
        row = per_frame.setdefault((name, idx), [0, 0])
        row[0] += 1
        row[1] += int(not (is_up and frame_ok))
    n = len(markers)
    res.details = {
        "cylinder_markers": n,
        "upright": upright,
        "wrong_frame": wrong_frame,
        "lying": lying,
        "topics": {t: ty for t, ty in types.items() if "Marker" in ty},
        # Per frame, for the report's ledger of which frames cost the point.
        "marker_frames": [{"recording": r, "frame": i, "markers": c, "bad": b}
                          for (r, i), (c, b) in sorted(per_frame.items())],
    }
    lines = []
    if why:
        lines.append(f"Nothing published: {why}.")
    if n == 0:
        lines.append("No CYLINDER markers (type 3, action ADD) were published on any topic.")
    else:
        lines.append(f"{n} CYLINDER markers published; {upright} upright in the input frame.")
        if wrong_frame:
            lines.append(f"{wrong_frame} markers are not in the input's frame_id.")
        if lying and example_lying:
            _, idx, m = example_lying
            lines.append(
                f"{lying} markers are not upright (e.g. frame {idx}: orientation x,y,z,w = "
                f"{tuple(round(v, 3) for v in m.orientation)}). An identity orientation lays the "
                "cylinder along z (forward) in the optical frame; the skeleton's quaternion "
                "(x = w = 0.7071) stands it up along y."
            )
    arrays = [t for t, ty in types.items() if ty.endswith("MarkerArray")]
    if not arrays and n:
        res.interpretations.append(
            {"item": "markers", "how": "published as single Marker messages, read the same way"}
        )
    if n and upright / n >= 0.9:
        res.score = 0.5
        lines.append("Half point.")
    else:
        lines.append(
            "No point: publish a MarkerArray of CYLINDER markers in the input frame, "
            "standing upright (marker z along the camera's y)."
        )
    res.output = "\n".join(lines)
    return res
