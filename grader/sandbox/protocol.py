"""The job description and the value encoding shared by the parent and the worker."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from grader.evidence import ProbeSpec

# Caps shared by both sides: the worker does not write more, the parent does not read more.
MAX_EVENT_LINE = 4 * 1024 * 1024  # one events.jsonl line
MAX_ARRAY_BYTES = 128 * 1024 * 1024  # one .npy written by the worker
MAX_CLOUD_BYTES = 96 * 1024 * 1024  # one published cloud's data
MAX_STR = 2000  # student strings (marker text, log lines, reprs)
MAX_ITEMS = 10000  # list/dict entries in one encoded value
MAX_DEPTH = 12  # nesting of an encoded value
INLINE_ARRAY = 16  # numbers in a probe call's array sent inside job.json instead of as a .npy
MAX_LOGS_PER_FRAME = 200
MAX_MARKERS_PER_FRAME = 2000
MAX_PUBLISHES_PER_FRAME = 500
# Guard events that describe the sandbox's own setup, not the student's code (each attempt
# sends them again; the results keep them in extra_data.isolation).
SETUP_NOTES = frozenset({"network", "mounts", "privileges", "limits", "processes", "view",
                         "engine"})


@dataclass
class Limits:
    """Resource limits of one submission's run."""

    submission_seconds: float = 600.0  # the whole job, all restarts included
    callback_seconds: float = 120.0  # one callback / timer / probe / import / construct
    memory_mb: int = 3072  # RLIMIT_AS of the worker
    open_files: int = 256
    max_restarts: int = 3
    output_mb: int = 256  # everything the worker writes under out/
    # Set (the timing run): once a frame (its callback and timers) of the job has finished, a
    # later one is stopped as a hang after HANG_FACTOR times the slowest finished so far, never
    # sooner than this nor later than callback_seconds (own_speed_limit). None: always
    # callback_seconds; the first frame keeps it too, so a slow but honest node is not hung.
    hang_floor_seconds: float | None = None
    # False (the timing run): a hang (a call stopped by a time limit, in the worker or by a
    # kill) ends the run with no restart; the frames left are not run.
    restart_after_hang: bool = True


# A frame still running this many times the node's planned time for it when the budget runs
# out is charged as a hang; a frame stopped sooner was only slow, and is cut (not judged).
HANG_FACTOR = 5.0


def own_speed_limit(slowest: float | None, floor: float | None, limit: float) -> float:
    """Seconds a call of a frame may run before it is stopped as a hang, the worker's alarm
    and the parent's kill alike (:attr:`Limits.hang_floor_seconds`).

    Args:
        slowest: The wall seconds of the job's slowest frame that finished (None: none yet).
        floor: :attr:`Limits.hang_floor_seconds` (None: the node's speed is not used).
        limit: The rubric's callback limit (``callback_seconds``).

    Returns:
        ``limit`` until a frame finished, then :data:`HANG_FACTOR` times ``slowest``, at least
        ``floor`` and at most ``limit``.
    """
    if floor is None or slowest is None:
        return limit
    return min(limit, max(floor, HANG_FACTOR * slowest))


@dataclass
class FrameTask:
    """One frame-cache folder fed through the node's PointCloud2 subscription."""

    name: str
    frames_dir: Path
    max_frames: int | None = None
    frames: list[int] | None = None  # a sample: feed only these frame positions, in order
    timers: bool = True  # fire the node's timers on simulated time between frames
    rate: float = 0.5  # playback rate: arrival = (stamp - first stamp) / rate
    # Seconds after the job's start by which this task must be done (the parent's share of
    # the time budget for it, cumulative over the tasks before it); past it, the frames left
    # are cut by the budget: not run, and not the node's failure. None: the job's deadline.
    until_seconds: float | None = None
    # The node's planned seconds for one of these frames (from its timing run). A frame that
    # cannot finish before the deadline at that speed is not started (cut), and one the budget
    # stops after HANG_FACTOR times that is charged as a hang. None: the fastest frame of this
    # job so far is the estimate, and a frame the budget stops is always cut.
    expected_seconds: float | None = None


@dataclass
class SandboxJob:
    """Everything the worker needs to run one submission (and nothing truth-related)."""

    workspace: Path  # the submission's working copy (the worker's cwd)
    module_file: str  # relative to workspace
    module_name: str
    import_roots: list[Path] = field(default_factory=list)
    node_class: str | None = None
    pipeline_class: str | None = None
    pipeline_module: str | None = None
    # Modules of the submission the node imports that define skeleton helpers at module level.
    helper_modules: list[str] = field(default_factory=list)
    frame_tasks: list[FrameTask] = field(default_factory=list)
    probes: list[ProbeSpec] = field(default_factory=list)
    seed: int = 0
    limits: Limits = field(default_factory=Limits)
    banned_modules: list[str] = field(default_factory=list)
    forbidden_paths: list[Path] = field(default_factory=list)
    drop_privileges: bool = True
    engine: str = "standin"  # the ROS engine: the stand-in or real rclpy (grader.sandbox.engines)
    ros_distro: str = "humble"  # the rubric's distribution: Humble checks every field setter
    # More read-only paths inside the worker's allowlist root (an engine's own libraries, its
    # ament index; runner adds them from grader.sandbox.engines).
    read_only_binds: list[Path] = field(default_factory=list)
    # "allowlist": a fresh root holding only what the worker needs (root only); "blocklist":
    # the host's tree with the forbidden paths hidden (weaker; the only choice without root).
    view: str = "allowlist"


def frame_files(frames_dir: Path) -> list[Path]:
    """The ``NNNN.json`` headers of a frame-cache folder, in frame order.

    Args:
        frames_dir: A frame-cache folder.

    Returns:
        The header files sorted by their frame number.
    """
    items = []
    for p in frames_dir.glob("*.json"):
        if p.stem.isdigit():
            items.append((int(p.stem), p))
    return [p for _, p in sorted(items)]


def encode_probe_args(spec: ProbeSpec, folder: Path, prefix: str) -> dict[str, Any]:
    """Turn a probe's args/kwargs into JSON, writing arrays as .npy files in ``folder``.

    Args:
        spec: The probe.
        folder: Where the .npy inputs go (inside the job folder).
        prefix: File name prefix, unique per probe.

    Returns:
        ``{"args": [...], "kwargs": {...}}`` in the worker's value encoding.
    """
    import numpy as np

    counter = [0]

    def enc(v: Any, depth: int = 0, inline: bool = False) -> Any:
        if depth > MAX_DEPTH:
            raise ValueError("probe argument nested too deeply")
        if inline and isinstance(v, np.ndarray) and v.size <= INLINE_ARRAY and v.dtype.kind in "biuf":
            # A few numbers (one colour of 1,000 calls) in the job's JSON, not a file each.
            return {"__array__": v.tolist(), "dtype": str(v.dtype)}
        if isinstance(v, np.ndarray):
            name = f"{prefix}_{counter[0]}.npy"
            counter[0] += 1
            np.save(folder / name, np.ascontiguousarray(v), allow_pickle=False)
            return {"__npy__": name, "shape": list(v.shape), "dtype": str(v.dtype)}
        if isinstance(v, np.generic):
            return v.item()
        if isinstance(v, tuple):
            return {"__tuple__": [enc(x, depth + 1) for x in v]}
        if isinstance(v, list):
            return [enc(x, depth + 1) for x in v]
        if isinstance(v, dict):
            return {str(k): enc(x, depth + 1) for k, x in v.items()}
        if v is None or isinstance(v, (bool, int, float, str)):
            return v
        raise ValueError(f"probe argument of type {type(v).__name__} cannot be sent")

    out = {"args": [enc(a) for a in spec.args], "kwargs": {k: enc(v) for k, v in spec.kwargs.items()}}
    if spec.calls is not None:
        out["calls"] = [[enc(a, inline=True) for a in call] for call in spec.calls]
    return out


def job_to_json(job: SandboxJob, probes_encoded: list[dict[str, Any]], scratch: Path) -> str:
    """Serialize a job for the worker.

    Args:
        job: The job.
        probes_encoded: Per probe, the output of :func:`encode_probe_args`.
        scratch: The job's writable scratch folder.

    Returns:
        The text of ``job.json``.
    """
    data = {
        "workspace": str(job.workspace),
        "module_file": job.module_file,
        "module_name": job.module_name,
        "import_roots": [str(p) for p in job.import_roots],
        "node_class": job.node_class,
        "pipeline_class": job.pipeline_class,
        "pipeline_module": job.pipeline_module,
        "helper_modules": [str(m) for m in job.helper_modules],
        "frame_tasks": [
            {
                "name": t.name,
                "frames_dir": str(t.frames_dir),
                "max_frames": t.max_frames,
                "frames": None if t.frames is None else [int(k) for k in t.frames],
                "timers": bool(t.timers),
                "rate": float(t.rate),
            }
            for t in job.frame_tasks
        ],
        "probes": [
            {
                "name": p.name,
                "methods": list(p.methods),
                "target": p.target,
                "seed": int(p.seed),
                **enc,
            }
            for p, enc in zip(job.probes, probes_encoded)
        ],
        "seed": int(job.seed),
        "limits": {
            "submission_seconds": float(job.limits.submission_seconds),
            "callback_seconds": float(job.limits.callback_seconds),
            "memory_mb": int(job.limits.memory_mb),
            "open_files": int(job.limits.open_files),
            "output_mb": int(job.limits.output_mb),
            "hang_floor_seconds": job.limits.hang_floor_seconds,
        },
        "banned_modules": list(job.banned_modules),
        "engine": job.engine,
        "ros_distro": job.ros_distro,
        "forbidden_paths": [str(p) for p in job.forbidden_paths],
        "drop_privileges": bool(job.drop_privileges),
        "read_only_binds": [str(p) for p in job.read_only_binds],
        "view": job.view,
        "scratch": str(scratch),
    }
    return json.dumps(data, indent=1)


def loads_line(line: bytes) -> Any:
    """Parse one events line; NaN/Infinity are accepted (student values may hold them).

    Args:
        line: One line without the newline.

    Returns:
        The parsed JSON value.

    Raises:
        ValueError: The line is not JSON.
    """
    return json.loads(line.decode("utf-8", errors="replace"), parse_constant=_constant)


def _constant(name: str) -> float:
    return {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}[name]
