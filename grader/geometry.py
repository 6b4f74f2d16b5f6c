"""Point geometry the checks, pictures and report share: boxes, grid cells and sorted tables.

Array helpers (rows, boxes, sorted unique tables, packed grid cells) first, then the input
frame's structures made from them once per frame and box and kept in its derived store.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grader.recordings.decoded import FrameTruth
from grader.recordings.derivedcache import store_key
from grader.recordings.pointindex import PointIndex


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
