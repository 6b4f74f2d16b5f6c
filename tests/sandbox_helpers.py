"""Shared helpers of the sandbox tests: frame folders and jobs over tests/sandbox_cases."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from grader.recordings.cloud import encode_cloud
from grader.sandbox.protocol import FrameTask, Limits, SandboxJob

CASES = Path(__file__).parent / "sandbox_cases"
SKELETON = Path(__file__).resolve().parents[1] / "fixtures" / "submissions" / "skeleton" / "cylinder_node.py"


def write_frames(
    folder: Path, n: int = 4, height: int = 12, width: int = 16, step_ns: int = 500_000_000
) -> Path:
    """Write a frame-cache folder of ``n`` small organized clouds (2 Hz stamps)."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(7)
    for i in range(n):
        xyz = rng.uniform(-0.8, 0.8, (height * width, 3)).astype(np.float32)
        xyz[:, 2] += 1.5
        xyz[::9] = np.nan
        rgb = rng.integers(0, 256, (height * width, 3), dtype=np.uint8)
        m = encode_cloud(
            xyz,
            rgb,
            height=height,
            stamp_ns=1_700_000_000_000_000_000 + i * step_ns,
            frame_id="oakd_rgb_camera_optical_frame",
        )
        doc = {
            "stamp_ns": m.stamp_ns,
            "frame_id": m.frame_id,
            "height": m.height,
            "width": m.width,
            "fields": [
                {"name": f.name, "offset": f.offset, "datatype": f.datatype, "count": f.count}
                for f in m.fields
            ],
            "is_bigendian": False,
            "point_step": m.point_step,
            "row_step": m.row_step,
            "is_dense": m.is_dense,
        }
        (folder / f"{i:04d}.json").write_text(json.dumps(doc))
        np.save(folder / f"{i:04d}.npy", m.data)
    return folder


def make_job(
    tmp: Path, case: str, *, frames: int = 4, replace: dict[str, str] | None = None, **kw
) -> SandboxJob:
    """A job running ``tests/sandbox_cases/<case>.py`` as module ``node`` on ``frames`` frames."""
    ws = tmp / "ws"
    ws.mkdir(parents=True, exist_ok=True)
    src = SKELETON if case == "skeleton_node" else CASES / f"{case}.py"
    text = src.read_text()
    for old, new in (replace or {}).items():
        text = text.replace(old, new)
    (ws / "node.py").write_text(text)
    tasks = []
    if frames:
        tasks = [FrameTask("rec", write_frames(tmp / "frames", frames))]
    limits = kw.pop("limits", Limits(callback_seconds=5, submission_seconds=120))
    return SandboxJob(
        workspace=ws,
        module_file="node.py",
        module_name="node",
        import_roots=[ws],
        frame_tasks=tasks,
        limits=limits,
        **kw,
    )


def clear(folder: Path) -> None:
    shutil.rmtree(folder, ignore_errors=True)
