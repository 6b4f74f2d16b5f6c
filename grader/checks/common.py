"""Helpers the category checks share: config lookup, point matching, reading returned values."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from grader.evidence import FrameRun, PublishedCloud, RunEvidence
from grader.geometry import BoxView, frame_index, in_box, take_rows
from grader.recordings.decoded import FrameTruth
from grader.recordings.pointindex import PointMatch
from grader.recordings.pointindex import finite_rows as finite_rows  # re-exported
from grader.recordings.pointindex import row_keys as row_keys  # re-exported for the checks

SKELETON_BOX = (np.array([-1.0, -0.6, 0.2]), np.array([1.0, 0.6, 2.0]))
SKELETON_VOXEL = 0.02


def flatten_config(config: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"cfg": {"box_min": [..]}}`` -> ``{"cfg.box_min": [..]}``."""
    out: dict[str, Any] = {}
    for key, value in (config or {}).items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten_config(value, f"{name}."))
        else:
            out[name] = value
    return out


def _vec3(value: Any) -> np.ndarray | None:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None
    return arr if arr.shape == (3,) and np.isfinite(arr).all() else None


def config_value(config: dict[str, Any], names: Iterable[str]) -> tuple[str, Any] | None:
    """The first config entry whose last name component is one of ``names``."""
    flat = flatten_config(config)
    wanted = list(names)
    for want in wanted:
        for key in sorted(flat):
            if key.split(".")[-1].lower() == want:
                return key, flat[key]
    return None


def config_box(config: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, str] | None:
    """The submission's box (min, max) and where it was read, if its config shows one."""
    lo = config_value(config, ["box_min", "min_bound", "box_lo", "bbox_min", "min_xyz", "xyz_min"])
    hi = config_value(config, ["box_max", "max_bound", "box_hi", "bbox_max", "max_xyz", "xyz_max"])
    if lo and hi:
        a, b = _vec3(lo[1]), _vec3(hi[1])
        if a is not None and b is not None and (a < b).all():
            return a, b, f"{lo[0]} / {hi[0]}"
    parts = {}
    for axis in "xyz":
        mn = config_value(config, [f"{axis}_min", f"min_{axis}"])
        mx = config_value(config, [f"{axis}_max", f"max_{axis}"])
        if not (mn and mx):
            return None
        try:
            parts[axis] = (float(mn[1]), float(mx[1]))
        except (TypeError, ValueError):
            return None
    a = np.array([parts[k][0] for k in "xyz"])
    b = np.array([parts[k][1] for k in "xyz"])
    return (a, b, "x_min … z_max") if (a < b).all() else None


def config_voxel(config: dict[str, Any]) -> tuple[float, str] | None:
    """The submission's voxel size and where it was read."""
    hit = config_value(config, ["voxel_size", "voxel", "leaf_size", "voxel_leaf", "grid_size"])
    if hit is None:
        return None
    try:
        v = float(hit[1])
    except (TypeError, ValueError):
        return None
    return (v, hit[0]) if 1e-4 < v < 1.0 else None


def finite_points(cloud_xyz: np.ndarray) -> np.ndarray:
    """The finite rows of (N, 3) points, in order (the array itself when all are finite)."""
    return take_rows(cloud_xyz, finite_rows(cloud_xyz))


def cloud_finite(pc: PublishedCloud) -> np.ndarray:
    """Per row of a published (decoded) cloud, whether it is finite: made once per cloud."""
    got = pc.derived.get("finite")
    if got is None:
        assert pc.cloud is not None
        got = pc.derived["finite"] = finite_rows(pc.cloud.xyz)
    return got


@dataclass
class BoxMatch(PointMatch):
    """A match made box first: rows inside the box searched among the box's rows only.

    An input row with a query row's bits lies inside the box exactly when the query row does
    (the same bits pass the same test), and so do all its duplicates: a row inside the box is
    found among the box's rows or nowhere, and only rows outside it need the whole cloud's
    index. The answer is the one a whole-cloud search gives.
    """

    box: BoxView | None = None
    inside_match: PointMatch | None = None  # the inside rows against the box's rows
    outside_match: PointMatch | None = None  # the others against the whole cloud (None: none)

    def box_hits(self) -> tuple[int, int]:
        """``(inside, outside)``: input rows inside and outside the box the query holds.

        What ``selected()`` counts on each side of the box, every copy of a duplicate counted.
        """
        assert self.inside_match is not None
        inside = int(np.count_nonzero(self.inside_match.selected()))
        out = self.outside_match
        outside = int(np.count_nonzero(out.selected())) if out is not None and out.found.any() else 0
        return inside, outside


def input_match(ft: FrameTruth, pc: PublishedCloud, box: BoxView | None = None) -> PointMatch:
    """The finite rows of a published cloud matched to the frame's input rows, once.

    Args:
        ft: The input frame the cloud was published for.
        pc: The published cloud (decoded).
        box: The input points inside the box, which the rows are likely copies of, in order:
            a copy is recognised with no search, and other rows inside the box are searched
            among the box's rows (only makes it faster).

    Returns:
        The match of ``finite_points(pc.cloud.xyz)`` against the input.
    """
    got = known_match(ft, pc)
    if got is None:
        assert pc.cloud is not None
        q = take_rows(pc.cloud.xyz, cloud_finite(pc))
        got = pc.derived[_match_key(ft)] = (
            frame_index(ft).lookup(q) if box is None else _box_lookup(ft, q, box))
    return got


def _box_lookup(ft: FrameTruth, q: np.ndarray, box: BoxView) -> PointMatch:
    whole = frame_index(ft)
    copy = whole.copy_match(q, box.rows, box.xyz)
    if copy is not None:
        return copy
    # Rows are compared as float32 bits, so the box is tested on the float32 rows too: a
    # float64 row inside the box may round to an input row just outside it.
    inside = in_box(np.asarray(q, dtype=np.float32), box.lo, box.hi)
    index = np.full(len(q), -1, dtype=np.int64)
    m_in = box.index.lookup(take_rows(q, inside))
    index[inside] = np.where(m_in.index >= 0, box.rows[np.maximum(m_in.index, 0)], -1)
    m_out = None
    if not inside.all():
        m_out = whole.lookup(take_rows(q, ~inside))
        index[~inside] = m_out.index
    return BoxMatch(whole, index, None, box=box, inside_match=m_in, outside_match=m_out)


def _match_key(ft: FrameTruth) -> tuple[str, int]:
    return ("input_match", id(ft))


def known_match(ft: FrameTruth, pc: PublishedCloud) -> PointMatch | None:
    """The match :func:`input_match` made of ``pc`` against ``ft``, if one was made."""
    return pc.derived.get(_match_key(ft))


def cloud_topics(run: RunEvidence, recording: str | None = None) -> list[str]:
    """PointCloud2 topics the node published, in first-seen order."""
    seen: dict[str, None] = {}
    for name, rec in run.recordings.items():
        if recording is not None and name != recording:
            continue
        for fr in rec.frames:
            for c in fr.clouds:
                seen.setdefault(c.topic, None)
    return list(seen)


def latest_cloud(frame: FrameRun, topic: str) -> PublishedCloud | None:
    clouds = [c for c in frame.clouds if c.topic == topic and c.cloud is not None]
    return clouds[-1] if clouds else None


def not_run_reason(run: RunEvidence) -> str | None:
    """Why nothing ran at all, in plain words, or None when the node ran."""
    if not run.imported:
        err = run.import_error
        return "your node could not be imported" + (f": {err.short()}" if err else "")
    if not run.constructed:
        err = run.construct_error
        return "your node could not be constructed" + (f": {err.short()}" if err else "")
    return None


def as_arrays(value: Any) -> list[np.ndarray]:
    """Every numpy array inside a returned value (tuples/lists/dicts walked in order)."""
    out: list[np.ndarray] = []
    if isinstance(value, np.ndarray):
        out.append(value)
    elif isinstance(value, (list, tuple)):
        for v in value:
            out.extend(as_arrays(v))
    elif isinstance(value, dict):
        for k in sorted(value, key=str):
            out.extend(as_arrays(value[k]))
    return out


def points_from_return(value: Any, n_in: int) -> tuple[np.ndarray | None, str]:
    """Read the points a filter returned: (M, 3) array, a mask, or indices; and how it was read.

    Args:
        value: The decoded return value.
        n_in: How many points went in.

    Returns:
        ``(selection, how)`` where selection is a (M, 3) array of points, a boolean mask of the
        input, or integer indices; None when nothing readable came back.
    """
    arrays = as_arrays(value)
    for a in arrays:
        if a.ndim == 2 and a.shape[1] >= 3 and np.issubdtype(a.dtype, np.floating):
            how = "the first (M, 3) array of the returned value as the points"
            return a[:, :3], how
    for a in arrays:
        if a.dtype == bool and a.shape == (n_in,):
            return a, "a boolean mask over the input points"
    for a in arrays:
        if np.issubdtype(a.dtype, np.integer) and a.ndim == 1 and (a.size == 0 or a.max() < n_in):
            return a, "integer indices into the input points"
    return None, "no points, mask or indices could be found in the returned value"


def first_few(items: list[str], k: int = 8) -> str:
    """The first ``k`` items joined by "; ", and how many more there are.

    Args:
        items: Lines to list.
        k: How many to list at the most.

    Returns:
        ``"a; b (and 3 more)"``.
    """
    return "; ".join(items[:k]) + (f" (and {len(items) - k} more)" if len(items) > k else "")
