"""``grader truth make``: a truth sidecar for a recording from the reference solution."""

from __future__ import annotations

import importlib.util
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from grader.recordings import RecordingError
from grader.recordings.cloud import decode_cloud
from grader.recordings.model import DEFAULT_TOPIC, OAKD_FRAME
from grader.recordings.truth import Cylinder, Plane, Truth, TruthFrame, save_truth, truth_path_for
from grader.resources import package_dir, reference_dir

if TYPE_CHECKING:
    import argparse

    from grader.recordings.model import CloudMessage

REFERENCE_FILE = "cylinder_node.py"
# Top-level module names the ROS 2 stand-in provides; dropped from sys.modules after loading
# so the grader's own process keeps no stand-in in its import table.
_ROS_ROOTS = (
    "rclpy", "sensor_msgs", "sensor_msgs_py", "visualization_msgs", "geometry_msgs",
    "std_msgs", "builtin_interfaces", "nav_msgs", "rcl_interfaces", "shape_msgs", "tf2_msgs",
)
_STANDIN_MODULE = "_grader_reference_node"
_loaded: ModuleType | None = None


def stand_in_dir() -> Path:
    """Return the folder of the ROS 2 stand-in packages (``grader/sandbox/ros``)."""
    return package_dir() / "sandbox" / "ros"


def reference_file() -> Path:
    """Return the reference node's path.

    Raises:
        RecordingError: The reference is not part of this installation (student edition).
    """
    path = reference_dir() / REFERENCE_FILE
    if not path.is_file():
        raise RecordingError(f"{path}: the reference solution is not installed")
    return path


def load_reference(path: Path | None = None) -> ModuleType:
    """Import the reference node file with the ROS 2 stand-in on ``sys.path``.

    ``sys.path`` is restored and the stand-in's modules are removed from ``sys.modules``
    afterwards (the loaded module keeps its own references to them), so nothing else in the
    process sees the stand-in.

    Args:
        path: The node file; defaults to :func:`reference_file`.

    Returns:
        The module (``PipelineConfig``, ``CylinderPipeline``, ``CylinderProcessorNode``, ...).

    Raises:
        RecordingError: The file is missing or fails to import.
    """
    global _loaded
    if path is None and _loaded is not None:
        return _loaded
    target = reference_file() if path is None else Path(path)
    saved_path = list(sys.path)
    saved_mods = {
        k: v for k, v in sys.modules.items() if k.split(".")[0] in _ROS_ROOTS
    }
    sys.path.insert(0, str(stand_in_dir()))
    try:
        spec = importlib.util.spec_from_file_location(_STANDIN_MODULE, target)
        if spec is None or spec.loader is None:
            raise RecordingError(f"{target}: cannot be imported")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except RecordingError:
        raise
    except Exception as exc:  # the reference failing to import is a grader fault to report
        raise RecordingError(f"{target}: import failed: {type(exc).__name__}: {exc}") from exc
    finally:
        sys.path[:] = saved_path
        for k in [k for k in sys.modules if k.split(".")[0] in _ROS_ROOTS]:
            del sys.modules[k]
        sys.modules.update(saved_mods)
    if path is None:
        _loaded = module
    return module


@dataclass
class FrameResult:
    """What the reference found in one frame."""

    detections: list  # ((center, axis, radius), rgb, name)
    planes: list  # (normal, d, n_inliers), normal along +y
    seconds: float


def run_frame(module: ModuleType, msg: CloudMessage, pipeline: object | None = None) -> FrameResult:
    """Run the reference pipeline on one message (decode to detections, no ROS).

    Args:
        module: From :func:`load_reference`.
        msg: The cloud.
        pipeline: A ``CylinderPipeline`` to reuse (default: a new one).

    Returns:
        The detections and removed planes.
    """
    t0 = time.perf_counter()
    cloud = decode_cloud(msg)
    if cloud.rgb is None:
        raise RecordingError(f"frame {msg.index}: the cloud has no colour field")
    ok = cloud.finite()
    pts = cloud.xyz[ok]
    colors = cloud.rgb[ok] / 255.0
    if pipeline is None:
        pipeline = module.CylinderPipeline(module.PipelineConfig())
    detections = pipeline.process(pts, colors)
    return FrameResult(detections, list(pipeline.last_planes), time.perf_counter() - t0)


def _plane_kinds(planes: list) -> list[tuple[str, list[float]]]:
    """Name removed planes floor / table / ceiling and write them as the truth does.

    The floor is the lowest plane below the camera, any other plane below the camera is a
    table, a plane above the camera is a ceiling. Coefficients are flipped so that d >= 0
    (the normal points to the camera's side), the synthetic truth's convention.
    """
    below = [(-d, i) for i, (_n, d, _k) in enumerate(planes) if -d > 0]
    floor_i = max(below)[1] if below else None
    out = []
    for i, (normal, d, _k) in enumerate(planes):
        kind = "floor" if i == floor_i else ("table" if -d > 0 else "ceiling")
        n = np.asarray(normal, dtype=float)
        if d < 0:
            n, d = -n, -d
        out.append((kind, [round(float(v), 6) + 0.0 for v in (*n, d)]))
    return out


def _visible(xyz: np.ndarray, center: np.ndarray, axis: np.ndarray, radius: float,
             height: float) -> int:
    """Points of the frame within the cylinder (1.5 cm of slack for depth noise)."""
    rel = xyz - center
    along = rel @ axis
    rd = np.linalg.norm(rel - np.outer(along, axis), axis=1)
    return int(((rd <= radius + 0.015) & (np.abs(along) <= height / 2 + 0.01)).sum())


def truth_frame(module: ModuleType, msg: CloudMessage, pipeline: object | None = None) -> TruthFrame:
    """Build one truth frame from the reference's result on a message.

    Args:
        module: From :func:`load_reference`.
        msg: The cloud.
        pipeline: A ``CylinderPipeline`` to reuse.

    Returns:
        The frame (planes the reference removed, cylinders it found).
    """
    res = run_frame(module, msg, pipeline)
    cloud = decode_cloud(msg)
    xyz = cloud.xyz[cloud.finite()].astype(np.float64)
    height = 0.40
    cylinders = []
    for (center, axis, radius), _rgb, name in res.detections:
        c = np.asarray(center, dtype=float)
        a = np.asarray(axis, dtype=float)
        a = a / np.linalg.norm(a)
        if a[1] > 0:  # the truth's axis points up, which is -y in the optical frame
            a = -a
        cylinders.append(Cylinder(
            color=str(name),
            center=[round(float(v), 6) + 0.0 for v in c],
            axis=[round(float(v), 6) + 0.0 for v in a],
            radius=round(float(radius), 6),
            height=height,
            visible_points=_visible(xyz, c, a, float(radius), height),
        ))
    planes = [Plane(kind, coeffs) for kind, coeffs in _plane_kinds(res.planes)]
    return TruthFrame(int(msg.stamp_ns), planes, cylinders)


def make_truth(recording: Path, topic: str = DEFAULT_TOPIC, force: bool = False) -> Path:
    """Run the reference on every frame of a recording and write ``NAME.truth.json`` beside it.

    Args:
        recording: A rosbag2 folder, ``.mcap`` or ``.bag``.
        topic: The cloud topic.
        force: Overwrite an existing sidecar.

    Returns:
        The sidecar's path.

    Raises:
        RecordingError: The sidecar exists and ``force`` is not set, the recording cannot be
            read, or it has no message on ``topic``.
    """
    from grader.recordings.reader import read_clouds

    recording = Path(recording)
    out = truth_path_for(recording)
    if out.exists() and not force:
        raise RecordingError(
            f"{out} already exists; not overwriting it (use --force to replace it)"
        )
    module = load_reference()
    pipeline = module.CylinderPipeline(module.PipelineConfig())
    frames: list[TruthFrame] = []
    frame_id = OAKD_FRAME
    t0 = time.perf_counter()
    for msg in read_clouds(recording, topic):
        frame_id = msg.frame_id or frame_id
        fr = truth_frame(module, msg, pipeline)
        frames.append(fr)
        names = ", ".join(c.color for c in fr.cylinders) or "none"
        print(
            f"{recording.name}: frame {len(frames) - 1} stamp {msg.stamp_ns}: "
            f"{len(fr.cylinders)} cylinder(s) ({names}), {len(fr.planes)} plane(s)",
            file=sys.stderr, flush=True,
        )
    if not frames:
        raise RecordingError(f"{recording}: no messages on {topic}")
    save_truth(Truth(frames=frames, topic=topic, frame_id=frame_id, source="reference"), out)
    print(f"{recording.name}: {len(frames)} frames in {time.perf_counter() - t0:.1f} s -> {out}",
          file=sys.stderr, flush=True)
    return out


def cli_truth_make(args: argparse.Namespace) -> int:
    """Run ``grader truth make RECORDING [--topic T] [--force]``.

    Returns:
        0 when the sidecar was written, 2 when it exists (without --force) or the recording
        cannot be read.
    """
    try:
        make_truth(Path(args.recording), getattr(args, "topic", DEFAULT_TOPIC) or DEFAULT_TOPIC,
                   bool(getattr(args, "force", False)))
    except RecordingError as exc:
        print(f"grader truth make: {exc}", file=sys.stderr)
        return 2
    return 0
