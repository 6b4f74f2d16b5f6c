"""Helpers the category checks share: config lookup, point matching, reading returned values."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from grader.evidence import FrameRun, FrameTruth, PublishedCloud, RunEvidence
from grader.recordings.derivedcache import store_key
from grader.recordings.pointindex import PointIndex, PointMatch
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


def take_rows(xyz: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``xyz[mask]`` for (N, 3) points and a row mask, several times faster.

    numpy gathers (N, 3) rows by a boolean mask or an index array at a fraction of the speed
    of ``np.take(..., axis=0)``; an all-true mask gathers nothing.
    """
    xyz = np.asarray(xyz).reshape(-1, 3)
    if mask.dtype == bool:
        if mask.all():
            return xyz
        mask = np.flatnonzero(mask)
    return np.take(xyz, mask, axis=0)


def frame_index(ft: FrameTruth) -> PointIndex:
    """The frame's input rows keyed by their bits (from the parsed cache, or made on first use)."""
    if ft.point_index is None:
        ft.point_index = PointIndex.build(ft.cloud.xyz, ft.store)
    return ft.point_index


def finite_input(ft: FrameTruth) -> np.ndarray:
    """The frame's finite input points in cloud order (what ``finite_points`` returns), once."""
    got = ft.derived.get("finite")
    if got is None:
        ix = frame_index(ft)
        got = ft.derived["finite"] = take_rows(ix.xyz, ix.rows)
    return got


@dataclass
class BoxView:
    """The input points of one frame inside one box.

    Attributes:
        rows: Their cloud indices, ascending (finite rows only: NaN is outside every box).
        xyz: Their (M, 3) float32 points, ``cloud.xyz[rows]``: the box stage a correct node
            publishes, in the same order.
        lo: The box's low corner.
        hi: The box's high corner.
        index: Those points keyed by their bits (made on first search, kept in the frame's
            store).
    """

    rows: np.ndarray
    xyz: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    index: PointIndex


def input_box(ft: FrameTruth, lo: np.ndarray, hi: np.ndarray) -> BoxView:
    """The frame's input points inside ``lo..hi``, computed once per frame and box.

    Tested on the whole organized cloud: a NaN fails every comparison, so the rows are the
    finite rows inside the box without building the finite rows first.
    """
    key = ("box", tuple(np.asarray(lo, float).tolist()), tuple(np.asarray(hi, float).tolist()))
    got = ft.derived.get(key)
    if got is None:
        xyz = np.asarray(ft.cloud.xyz, dtype=np.float32).reshape(-1, 3)
        name = store_key("box", __file__, *key[1], *key[2])
        rows = ft.store.get(name) if ft.store is not None else None
        if rows is None or rows.dtype != np.int32 or rows.ndim != 1:
            rows = np.flatnonzero(in_box(xyz, lo, hi)).astype(np.int32)
            if ft.store is not None:
                ft.store.put(name, rows)  # the next grade of this recording reads them
        pts = take_rows(xyz, rows)
        got = ft.derived[key] = BoxView(
            rows, pts, np.asarray(key[1]), np.asarray(key[2]),
            PointIndex.build(pts, ft.store, name + "-index", all_finite=True))
    return got


def input_in_box(ft: FrameTruth, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``in_box`` over :func:`finite_input` (a mask aligned with the finite rows), once."""
    key = ("in_box", tuple(np.asarray(lo, float).tolist()), tuple(np.asarray(hi, float).tolist()))
    got = ft.derived.get(key)
    if got is None:
        rows = frame_index(ft).rows
        got = np.zeros(len(rows), dtype=bool)
        got[np.searchsorted(rows, input_box(ft, lo, hi).rows)] = True
        ft.derived[key] = got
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


def sorted_unique(a: np.ndarray) -> np.ndarray:
    """``np.unique(a)`` for a 1-D array by one sort (numpy's hashed unique is far slower)."""
    s = np.sort(np.asarray(a).reshape(-1))
    keep = np.ones(len(s), dtype=bool)
    keep[1:] = s[1:] != s[:-1]
    return s[keep]


def held(table: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``np.isin(table, values)`` for a sorted unique ``table``, by searching ``table`` only.

    Args:
        table: Sorted unique values (e.g. from :func:`sorted_unique`).
        values: Any values; usually many more than ``table`` holds.

    Returns:
        Per entry of ``table``, whether ``values`` holds it.
    """
    out = np.zeros(len(table), dtype=bool)
    if len(table) == 0 or len(values) == 0:
        return out
    pos = np.minimum(np.searchsorted(table, values), len(table) - 1)
    out[pos[table[pos] == values]] = True
    return out


def in_sorted(table: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``np.isin(values, table)`` for a sorted unique ``table``, by one search.

    Args:
        table: Sorted unique values (e.g. from :func:`sorted_unique`).
        values: Any values.

    Returns:
        Per entry of ``values``, whether ``table`` holds it.
    """
    values = np.asarray(values)
    if len(table) == 0:
        return np.zeros(values.shape, dtype=bool)
    return table[np.minimum(np.searchsorted(table, values), len(table) - 1)] == values


def cell_keys(cells: np.ndarray) -> np.ndarray:
    """Pack integer (N, 3) grid cells into one int64 each (21 bits per axis, offset)."""
    c = np.asarray(cells, dtype=np.int64) + (1 << 20)
    c = np.clip(c, 0, (1 << 21) - 1)
    return (c[:, 0] << 42) | (c[:, 1] << 21) | c[:, 2]


def in_box(xyz: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per row of ``xyz`` (N, 3), whether ``lo <= p <= hi`` in every axis (NaN: outside).

    Column by column on a contiguous copy of the columns: numpy reduces a short last axis
    slowly and compares strided columns at a third of the speed. float32 points are compared
    in float32 against the bounds rounded inwards, which keeps exactly the points a float64
    comparison keeps.
    """
    xyz = np.asarray(xyz).reshape(-1, 3)
    lo, hi = np.broadcast_to(np.asarray(lo, np.float64), 3), np.broadcast_to(
        np.asarray(hi, np.float64), 3)
    if xyz.dtype == np.float32:
        lo, hi = _f32_inward(lo, hi)
    cols = np.ascontiguousarray(xyz.T)
    out = (cols[0] >= lo[0]) & (cols[0] <= hi[0])
    for ax in (1, 2):
        out &= (cols[ax] >= lo[ax]) & (cols[ax] <= hi[ax])
    return out


def _f32_inward(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The float32 bounds that keep, among float32 values, exactly those in ``lo..hi``."""
    lo32, hi32 = lo.astype(np.float32), hi.astype(np.float32)
    up = lo32.astype(np.float64) < lo
    lo32[up] = np.nextafter(lo32[up], np.float32(np.inf))
    down = hi32.astype(np.float64) > hi
    hi32[down] = np.nextafter(hi32[down], np.float32(-np.inf))
    return lo32, hi32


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
