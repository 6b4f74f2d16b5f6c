"""Find a published point among a frame's input points by its exact float32 bits.

A student's box-filtered (or plane-removed) cloud holds exact copies of input rows. Hashing the
three float32 bit patterns into one uint64 and keeping the input's keys sorted once per frame
maps any published row back to its input index with one ``searchsorted``, instead of a set
operation over float rows per check and topic.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from grader.recordings.derivedcache import FrameStore

# The arrays that define a PointIndex (its arrays(); each kept in its store once made).
FIELDS = ("keys", "first", "group", "rows")


def finite_rows(xyz: np.ndarray) -> np.ndarray:
    """``np.isfinite(xyz).all(axis=1)`` for (N, 3) points, column by column.

    numpy reduces a short last axis slowly: three column tests are about six times faster on a
    921,600-point cloud, with the same answer.

    Args:
        xyz: (N, 3) points.

    Returns:
        (N,) bool: whether x, y and z are all finite.
    """
    a = np.asarray(xyz).reshape(-1, 3)
    return np.isfinite(a[:, 0]) & np.isfinite(a[:, 1]) & np.isfinite(a[:, 2])


def row_keys(xyz: np.ndarray) -> np.ndarray:
    """One uint64 key per float32 row, equal exactly when the rows' bits are equal.

    The three 32-bit patterns are mixed with odd multipliers; a collision between two
    different rows is about as likely as 1 in 2**64 (and :meth:`PointIndex.lookup` checks the
    bits of every hit, so a collision can only hide a row, never invent one). -0.0 and 0.0
    differ, as their bits do.

    Args:
        xyz: (N, 3) points (any float dtype; compared as float32).

    Returns:
        (N,) uint64 keys.
    """
    a = _bits(xyz)
    return _mix(a[:, 0], a[:, 1], a[:, 2])


def _mix(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """:func:`row_keys` of the rows whose float32 bit patterns are the columns x, y, z."""
    u = np.uint64
    # The ufuncs widen the uint32 columns as they go: no widened copies of the inputs.
    with np.errstate(over="ignore"):
        k = np.multiply(np.asarray(x, np.uint32), u(0x9E3779B97F4A7C15), dtype=u)
        t = np.add(np.asarray(y, np.uint32), u(0x632BE59BD9B4E019), dtype=u)
        t *= u(0xBF58476D1CE4E5B9)
        k ^= t
        np.add(np.asarray(z, np.uint32), u(0x85EBCA77C2B2AE63), dtype=u, out=t)
        t *= u(0x94D049BB133111EB)
        k ^= t
        np.right_shift(k, u(31), out=t)
        k ^= t
    return k


def _key_order(k: np.ndarray) -> np.ndarray:
    """The permutation sorting ``k`` (uint64), equal keys in position order.

    ``np.argsort`` of 900k uint64 is several times slower than ``np.sort``: the position goes
    into the low bits of a copy of each key, the copies are sorted, and the rare runs whose
    high bits tie are put in full-key order afterwards.
    """
    n = len(k)
    nbits = max(1, (n - 1).bit_length())
    if n < 2 or nbits > 40:
        return np.argsort(k, kind="stable")
    low = np.uint64((1 << nbits) - 1)
    packed = k & ~low
    packed |= np.arange(n, dtype=np.uint64)
    packed.sort()
    order = (packed & low).astype(np.intp)
    high = packed >> np.uint64(nbits)
    tie = np.flatnonzero(high[1:] == high[:-1])
    if len(tie):
        at = np.union1d(tie, tie + 1)  # the positions of every tied run, ascending
        sub = order[at]
        # Runs stay where they are (sorted by high bits); within one, by key, then position.
        order[at] = sub[np.lexsort((sub, k[sub], high[at]))]
    return order


def _bits(xyz: np.ndarray) -> np.ndarray:
    a = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    return np.ascontiguousarray(a).view(np.uint32)


class PointIndex:
    """The finite rows of one organized cloud, keyed by their bits, made when first asked for.

    Sorting a 1280x720 cloud's keys costs about as much as decoding it, and most grades never
    search the whole cloud (a box-stage copy is recognised without a search, and stage clouds
    inside the box are searched among the box's rows): the rows and the sorted keys are each
    made on first use, and kept in ``store`` (when given) for the next grade.

    Attributes:
        keys: Sorted unique row keys of the finite rows.
        first: Per key, the cloud index of its first row.
        group: Per finite row (in cloud order), the position of its key in ``keys``.
        rows: The cloud indices of the finite rows, ascending.
        xyz: The cloud's (N, 3) float32 points (not stored: the cloud holds them).
    """

    def __init__(
        self,
        keys: np.ndarray | None,
        first: np.ndarray | None,
        group: np.ndarray | None,
        rows: np.ndarray | None,
        xyz: np.ndarray,
        store: FrameStore | None = None,
        name: str = "index",
    ) -> None:
        """Args: the arrays (None: made when first used); store: where made ones are kept."""
        self.xyz = xyz
        self._rows = rows
        self._sorted = None if keys is None or first is None or group is None else (
            keys, first, group)
        self.store = store
        self.name = name

    @classmethod
    def build(cls, xyz: np.ndarray, store: FrameStore | None = None,
              name: str = "index", all_finite: bool = False) -> PointIndex:
        """The index of ``xyz`` ((N, 3) float32, NaN rows allowed); its arrays come on first use.

        Args:
            xyz: The cloud's points.
            store: Where the arrays are read from when kept there, and kept once made.
            name: Their name prefix in ``store`` (the caller's key for this cloud).
            all_finite: The caller knows every row is finite (e.g. the rows inside a box).

        Returns:
            The index.
        """
        xyz = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1, 3)
        rows = np.arange(len(xyz), dtype=np.int32) if all_finite else None
        return cls(None, None, None, rows, xyz, store, name)

    @property
    def made(self) -> bool:
        """Whether the sorted keys exist (a search has needed them)."""
        return self._sorted is not None

    @property
    def rows(self) -> np.ndarray:
        if self._rows is None:
            got = self._kept("rows", np.int32, len(self.xyz))
            if got is None:
                got = np.flatnonzero(finite_rows(self.xyz)).astype(np.int32)
                if self.store is not None:  # e.g. the report's count of input points
                    got = self._put("rows", got)
            self._rows = got
        return self._rows

    @property
    def keys(self) -> np.ndarray:
        return self._sort()[0]

    @property
    def first(self) -> np.ndarray:
        return self._sort()[1]

    @property
    def group(self) -> np.ndarray:
        return self._sort()[2]

    def _kept(self, field: str, dtype: type, limit: int) -> np.ndarray | None:
        if self.store is None:
            return None
        a = self.store.get(f"{self.name}-{field}")
        return a if a is not None and a.dtype == dtype and a.ndim == 1 and len(a) <= limit else None

    def _sort(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._sorted is not None:
            return self._sorted
        n = len(self.xyz)
        kept = [self._kept(f, t, n) for f, t in (("keys", np.uint64), ("first", np.int32),
                                                 ("group", np.int32))]
        if all(a is not None for a in kept) and len(kept[2]) == len(self.rows):
            self._sorted = (kept[0], kept[1], kept[2])
            return self._sorted
        rows = self.rows
        # Keys of every row, then of the finite ones: mixing contiguous columns and one
        # ascending gather beats gathering three columns first.
        bits = self.xyz.view(np.uint32)
        k = _mix(bits[:, 0], bits[:, 1], bits[:, 2])[rows]
        order = _key_order(k)
        ks = k[order]
        new = np.ones(len(ks), dtype=bool)
        new[1:] = ks[1:] != ks[:-1]
        keys = ks[new]
        group = np.empty(len(k), dtype=np.int32)
        group[order] = np.cumsum(new, dtype=np.int32) - 1
        # One representative row per key: the first in cloud order (ties sort by position).
        first = rows[order[new]]
        if self.store is not None:  # the next grade of this recording reads them
            keys, first, group = (self._put(f, a) for f, a in
                                  (("keys", keys), ("first", first), ("group", group)))
        self._sorted = (keys, first, group)
        return self._sorted

    def _put(self, field: str, a: np.ndarray) -> np.ndarray:
        """Keep ``a`` in the store; the store's mapping of it (as a regrade reads it), so the
        grade holds it in the page cache rather than its heap, or ``a`` if it was not kept."""
        assert self.store is not None
        self.store.put(f"{self.name}-{field}", a)
        got = self.store.get(f"{self.name}-{field}")
        return got if got is not None and got.dtype == a.dtype and got.shape == a.shape else a

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays that define the index (everything but the cloud; made if need be)."""
        return {f: getattr(self, f) for f in FIELDS}

    def copy_match(
        self, q: np.ndarray, hint: np.ndarray, hint_xyz: np.ndarray | None = None
    ) -> PointMatch | None:
        """The match of ``q`` when it is the rows ``hint`` bit for bit and in order, else None.

        One comparison, no search, and no index made: a correct node's box stage is this.
        """
        if len(hint) != len(q) or not np.array_equal(
            _bits(q), _bits(self.xyz[hint] if hint_xyz is None else hint_xyz)
        ):
            return None
        # The keys' positions are found only if asked for (most callers never ask).
        return PointMatch(self, np.asarray(hint, dtype=np.int64), None, copy_of_hint=True)

    def lookup(
        self, q: np.ndarray, hint: np.ndarray | None = None, hint_xyz: np.ndarray | None = None
    ) -> PointMatch:
        """Where each row of ``q`` is among the finite input rows.

        Args:
            q: (M, 3) points.
            hint: Ascending cloud indices of finite rows that ``q`` is likely a copy of, in
                order (e.g. the input rows inside the box): when ``q`` equals them bit for bit
                they are the answer, with no search.
            hint_xyz: ``xyz[hint]`` as float32, when the caller holds it already.

        Returns:
            The match: per row its cloud index (-1: not an input row); where the cloud holds
            duplicate rows, any one of them.
        """
        if hint is not None:
            copy = self.copy_match(q, hint, hint_xyz)
            if copy is not None:
                return copy
        qb = _bits(q)
        index = np.full(len(qb), -1, dtype=np.int64)
        keypos = np.full(len(qb), -1, dtype=np.int64)
        if len(qb) == 0 or len(self.keys) == 0:
            return PointMatch(self, index, keypos)
        kq = row_keys(q)
        # Sorted needles: a merge-like scan, several times faster than random probes.
        order = _key_order(kq)
        ks = kq[order]
        pos = np.searchsorted(self.keys, ks)
        np.minimum(pos, len(self.keys) - 1, out=pos)
        hit = self.keys[pos] == ks
        cand = np.where(hit, self.first[pos], 0).astype(np.int64)
        # Verify the bits: a hash collision must not pass a foreign row as an input row.
        # Rows gathered with np.take and compared column by column: numpy's (M, 3) fancy
        # indexing and its reduction over a short last axis are several times slower.
        got = np.take(self.xyz, cand, axis=0).view(np.uint32)
        want = np.take(qb, order, axis=0)
        same = hit & (got[:, 0] == want[:, 0]) & (got[:, 1] == want[:, 1]) & (
            got[:, 2] == want[:, 2])
        index[order[same]] = cand[same]
        keypos[order[same]] = pos[same]
        return PointMatch(self, index, keypos)


@dataclass
class PointMatch:
    """Rows of a query matched to a :class:`PointIndex`."""

    where: PointIndex
    index: np.ndarray  # per query row: its cloud index, -1 when not a finite input row
    _keypos: np.ndarray | None  # per query row: its key's position in ``where.keys``, -1 likewise
    # The query was the hint's rows, bit for bit and in order: every row found.
    copy_of_hint: bool = False

    @property
    def keypos(self) -> np.ndarray:
        """Per query row, its key's position in ``where.keys`` (-1: not an input row)."""
        if self._keypos is None:
            found = self.index >= 0
            at = np.searchsorted(self.where.rows, self.index[found])
            self._keypos = np.full(len(self.index), -1, dtype=np.int64)
            self._keypos[found] = self.where.group[at]
        return self._keypos

    @property
    def found(self) -> np.ndarray:
        """Per query row, whether it is a finite input row."""
        if self.copy_of_hint:
            return np.ones(len(self.index), dtype=bool)
        return self.index >= 0

    def selected(self) -> np.ndarray:
        """Per finite input row (aligned with ``where.rows``), whether the query holds its bits.

        Every copy of a duplicated input row counts as selected when one copy is.
        """
        hit = np.zeros(len(self.where.keys), dtype=bool)
        hit[self.keypos[self.keypos >= 0]] = True
        return hit[self.where.group]
