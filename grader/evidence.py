"""What a graded run leaves behind: the validated, parent-side record the checks score.

The sandbox's parent side builds these from the worker's JSON/.npy output after validating
every value; checks read only these, never the worker's files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grader.recordings.model import Cloud
from grader.spill import SpillDict


@dataclass
class StudentError:
    """An exception (or a kill) in student code, located at the student's own line."""

    kind: str  # "exception", "timeout", "memory", "crash", "exit", "killed"
    message: str  # one line, e.g. "ZeroDivisionError: division by zero"
    file: str | None = None  # relative to the submission root
    line: int | None = None
    text: str | None = None  # the source line
    traceback: list[dict[str, Any]] = field(default_factory=list)  # {file, line, func, text}

    def short(self) -> str:
        where = f" at {self.file}:{self.line}" if self.file and self.line else ""
        return f"{self.message}{where}"


@dataclass
class MarkerData:
    """One visualization_msgs/Marker as published (validated numbers only)."""

    topic: str
    ns: str
    id: int
    type: int  # Marker.CYLINDER == 3, TEXT_VIEW_FACING == 9, ...
    action: int  # ADD 0, DELETE 2, DELETEALL 3
    frame_id: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]  # x, y, z, w
    scale: tuple[float, float, float]
    color: tuple[float, float, float, float]  # r, g, b, a
    text: str = ""


@dataclass
class PublishedCloud:
    """A PointCloud2 the node published, with what its header claimed and what decoded."""

    topic: str
    frame_id: str
    height: int
    width: int
    point_step: int
    row_step: int
    data_len: int
    fields: list[dict[str, Any]]
    cloud: Cloud | None  # None when it could not be decoded
    problem: str | None = None  # why it is malformed, if it is
    # What the checks worked out from this cloud once (e.g. its rows matched to the input);
    # its arrays are kept in the grade's spill files (grader.spill), not in the heap.
    derived: dict[str, Any] = field(default_factory=SpillDict, repr=False, compare=False)


@dataclass
class Publish:
    """Any message published, summarized (topic, ROS type name, a small JSON summary)."""

    topic: str
    type: str
    summary: dict[str, Any] = field(default_factory=dict)


@dataclass
class FrameRun:
    """What the node did with one input cloud."""

    index: int
    stamp_ns: int
    ok: bool
    seconds: float  # wall time of the callback, measured in the worker
    cpu_seconds: float = 0.0  # CPU time of the worker process (every thread) in the callback
    error: StudentError | None = None
    clouds: list[PublishedCloud] = field(default_factory=list)
    markers: list[MarkerData] = field(default_factory=list)
    publishes: list[Publish] = field(default_factory=list)
    logs: list[str] = field(default_factory=list)
    # Seconds of the callback the ROS stand-in spent in its own code: "setters" (message
    # field assignment), "publish", "point_cloud2" (the sensor_msgs_py helpers).
    ros_seconds: dict[str, float] = field(default_factory=dict)
    # Sequence elements the stand-in's setters checked in the callback that Humble's generated
    # setters check one Python step each (a bytes cloud: a step a byte). Checked the fast way
    # and not timed: the lag check charges them at the rubric's nominal rate
    # (grader.checks.timing.modelled_seconds), the same in every grade.
    checked: int = 0
    # Seconds of the callback the worker's thread was runnable but not running (another
    # process had the CPU, or a CPU quota held it back); None when the kernel did not say.
    run_delay: float | None = None
    # For a frame the callback returned from publishing nothing: whether the node answered
    # the same cloud fed again after a long pause (it skipped this one to keep up).
    answered_later: bool = False
    # The charged seconds of this frame in each timing run (the first is this one's): the
    # median is its cost. Empty outside the timing frames.
    costs: list[float] = field(default_factory=list)

    def clouds_on(self, topic: str) -> list[PublishedCloud]:
        return [c for c in self.clouds if c.topic == topic]

    @property
    def answered(self) -> bool:
        """Whether the node published anything for this cloud."""
        return bool(self.clouds or self.markers or self.publishes)

    @property
    def skipped(self) -> bool:
        """A cloud the node chose to skip to keep up: the callback returned normally with
        nothing published, and the node answered the same cloud when it came later."""
        return self.ok and not self.answered and self.answered_later

    @property
    def charged(self) -> float:
        """This run's seconds as charged: the node's own time, not the machine's load.

        The CPU time the process used (all its threads), but never more than the callback
        took on the clock (threads in parallel), plus what it waited by its own doing (a
        sleep, I/O, a lock: :attr:`waited`), which under ROS delays the next cloud as work
        does; the time it waited for a CPU (another process's, a quota's) is not charged. The
        wall time when no CPU time was measured.
        """
        if self.cpu_seconds <= 0:
            return self.seconds
        on_cpu = min(self.cpu_seconds, self.seconds) if self.seconds > 0 else self.cpu_seconds
        return on_cpu + self.waited
    @property
    def cost(self) -> float:
        """The frame's cost: the median charged seconds over the timing runs.

        The median, not the least: on a shared virtual machine a short callback (the
        reference's 0.2 s) now and then runs in a fast spell whole, a long one (a node's 1.5 s)
        never does, so the least of more runs favours the short one; under a 0.5-vCPU quota
        six reference runs' least put a node's scaled cost 29% above idle, three 11%, the
        median of six 3% below (``bench/timing_stability.py``). The median of each is what a
        run typically costs.
        """
        if not self.costs:
            return self.charged
        return float(np.median(self.costs))

    @property
    def waited(self) -> float:
        """Seconds of the callback the node waited by its own doing (sleep, I/O, a lock): off
        the CPU and not waiting for one; 0 when the wait for a CPU is unknown."""
        if self.run_delay is None or self.cpu_seconds <= 0:
            return 0.0
        return max(0.0, self.seconds - min(self.cpu_seconds, self.seconds) - self.run_delay)


@dataclass
class RecordingRun:
    """A recording fed through the node: per-frame results in input order."""

    name: str
    frames: list[FrameRun] = field(default_factory=list)
    frames_total: int = 0  # frames the recording has; len(frames) may be fewer (time-out)
    stopped: StudentError | None = None  # why the run stopped early, if it did
    # Positions not run because the time budget ran out (a frame cut mid-callback too): the
    # grader's sample was too big, so they are not judged rather than charged.
    cut: list[int] = field(default_factory=list)
    runs: int = 1  # times the frames were run (the timing frames: each cost the median of them)


@dataclass
class ObjectValue:
    """A returned object that is not a number, string, array or container (probe values)."""

    type: str  # the class name
    repr: str  # its repr(), capped
    attrs: dict[str, Any] = field(default_factory=dict)  # public attributes, decoded


@dataclass
class ProbeResult:
    """A direct call of a pipeline method on controlled input."""

    name: str  # probe id, e.g. "box_filter"
    method: str  # the method actually called (after resolving renames)
    ok: bool
    value: Any = None  # decoded return: arrays as np.ndarray, tuples as tuple, ...
    error: StudentError | None = None
    seconds: float = 0.0
    note: str = ""  # how the call was made / resolved


@dataclass
class GuardEvent:
    """Something the worker's guards blocked or observed (evidence for the TA)."""

    what: str  # "import-banned", "socket", "subprocess", "write-outside", "read-forbidden", ...
    detail: str
    file: str | None = None
    line: int | None = None
    blocked: bool = True


@dataclass
class RunEvidence:
    """Everything the sandboxed run produced for one submission."""

    imported: bool = False
    import_error: StudentError | None = None
    constructed: bool = False
    construct_error: StudentError | None = None
    node_class: str | None = None
    pipeline_class: str | None = None
    config: dict[str, Any] = field(default_factory=dict)  # JSON-able cfg values read off the node
    subscriptions: list[dict[str, Any]] = field(default_factory=list)  # {topic, type, depth}
    publishers: list[dict[str, Any]] = field(default_factory=list)  # {topic, type, depth}
    timers: list[dict[str, Any]] = field(default_factory=list)  # {period}
    recordings: dict[str, RecordingRun] = field(default_factory=dict)
    probes: dict[str, ProbeResult] = field(default_factory=dict)
    guards: list[GuardEvent] = field(default_factory=list)
    stdout_tail: str = ""
    wall_seconds: float = 0.0
    # Seconds its worker waited between frames while another grade of a batch was timed.
    held_seconds: float = 0.0
    restarts: int = 0
    stopped: StudentError | None = None  # whole-run limit hit


@dataclass
class ProbeSpec:
    """A method-level call the checks want made inside the worker.

    ``methods`` are candidate names tried in order on the target (renamed helpers: e.g.
    ``["find_plane_ransac", "ransac_plane", "segment_plane"]``); the worker records which one it
    called. ``args``/``kwargs`` hold JSON-able values and numpy arrays (sent as .npy).
    ``target``: "pipeline" (the node's pipeline object, or the pipeline class constructed with
    the module's config), "node", or "module" (module-level functions).
    """

    name: str
    methods: list[str]
    args: list[Any] = field(default_factory=list)
    kwargs: dict[str, Any] = field(default_factory=dict)
    target: str = "pipeline"
    seed: int = 0  # reseeded before the call, so a randomized method is repeatable
    # When set, the method is called once per entry (each a list of positional args) and the
    # value is the list of results, so 1,000 scalar rgb_to_hsv calls cost one round trip.
    calls: list[list[Any]] | None = None
