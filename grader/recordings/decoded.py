"""A recording as the grader decoded it: its frames' clouds, truth and point labels, in order."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grader.recordings.derivedcache import FrameStore
from grader.recordings.model import Cloud
from grader.recordings.pointindex import PointIndex
from grader.recordings.truth import TruthFrame
from grader.spill import SpillDict


@dataclass
class FrameTruth:
    """One input frame as the parent knows it: decoded cloud, truth and point labels."""

    index: int
    stamp_ns: int
    cloud: Cloud
    truth: TruthFrame | None
    plane_index: np.ndarray | None = None  # int16 per point: index into truth.planes or -1
    cylinder_index: np.ndarray | None = None  # int16 per point: index into truth.cylinders or -1
    point_index: PointIndex | None = None  # the finite rows keyed by their bits (made on first use)
    finite: int | None = None  # how many points are finite (counted while decoding)
    # Per-frame structures the checks share (box masks, grid cells), computed once; their
    # arrays are kept in the grade's spill files (grader.spill), not in the heap.
    derived: dict[Any, Any] = field(default_factory=SpillDict, repr=False, compare=False)
    # Where those structures are kept for the next grade (a cached recording's frames only).
    store: FrameStore | None = field(default=None, repr=False, compare=False)


@dataclass
class RecordingTruth:
    """A recording as graded: frames with truth, in order."""

    name: str
    path: str
    frames: list[FrameTruth]
    full_resolution: bool = False
