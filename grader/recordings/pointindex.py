"""Find a published point among a frame's input points by its exact float32 bits.

A student's box-filtered (or plane-removed) cloud holds exact copies of input rows. Hashing the
three float32 bit patterns into one uint64 and keeping the input's keys sorted once per frame
maps any published row back to its input index with one ``searchsorted``, instead of a set
operation over float rows per check and topic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Arrays a PointIndex is stored as (parsed cache) and rebuilt from.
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
    a = _bits(xyz).astype(np.uint64)
    with np.errstate(over="ignore"):
        k = a[:, 0] * np.uint64(0x9E3779B97F4A7C15)
        k ^= (a[:, 1] + np.uint64(0x632BE59BD9B4E019)) * np.uint64(0xBF58476D1CE4E5B9)
        k ^= (a[:, 2] + np.uint64(0x85EBCA77C2B2AE63)) * np.uint64(0x94D049BB133111EB)
        k ^= k >> np.uint64(31)
    return k


def _bits(xyz: np.ndarray) -> np.ndarray:
    a = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    return np.ascontiguousarray(a).view(np.uint32)


@dataclass
class PointIndex:
    """The finite rows of one organized cloud, keyed by their bits.

    Attributes:
        keys: Sorted unique row keys of the finite rows.
        first: Per key, the cloud index of its first row.
        group: Per finite row (in cloud order), the position of its key in ``keys``.
        rows: The cloud indices of the finite rows, ascending.
        xyz: The cloud's (N, 3) float32 points (not stored: the cloud holds them).
    """

    keys: np.ndarray
    first: np.ndarray
    group: np.ndarray
    rows: np.ndarray
    xyz: np.ndarray

    @classmethod
    def build(cls, xyz: np.ndarray) -> PointIndex:
        """Index the finite rows of ``xyz`` ((N, 3) float32, NaN rows allowed)."""
        xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
        rows = np.flatnonzero(finite_rows(xyz)).astype(np.int32)
        k = row_keys(xyz[rows])
        order = np.argsort(k)
        ks = k[order]
        new = np.ones(len(ks), dtype=bool)
        new[1:] = ks[1:] != ks[:-1]
        keys = ks[new]
        group = np.empty(len(k), dtype=np.int32)
        group[order] = np.cumsum(new) - 1
        # One representative row per key: duplicates have the same bits, so any one will do.
        first = rows[order[new]]
        return cls(keys, first, group, rows, xyz)

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], xyz: np.ndarray) -> PointIndex:
        """Rebuild from :meth:`arrays` (e.g. loaded from the parsed cache)."""
        return cls(*(np.asarray(arrays[f]) for f in FIELDS), xyz=np.asarray(xyz))

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays that define the index (everything but the cloud)."""
        return {f: getattr(self, f) for f in FIELDS}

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
        qb = _bits(q)
        if hint is not None and len(hint) == len(qb) and np.array_equal(
            qb, _bits(self.xyz[hint] if hint_xyz is None else hint_xyz)
        ):
            # The keys' positions are found only if asked for (most callers never ask).
            return PointMatch(self, np.asarray(hint, dtype=np.int64), None, copy_of_hint=True)
        index = np.full(len(qb), -1, dtype=np.int64)
        keypos = np.full(len(qb), -1, dtype=np.int64)
        if len(qb) == 0 or len(self.keys) == 0:
            return PointMatch(self, index, keypos)
        kq = row_keys(q)
        # Sorted needles: a merge-like scan, several times faster than random probes.
        order = np.argsort(kq)
        pos = np.minimum(np.searchsorted(self.keys, kq[order]), len(self.keys) - 1)
        hit = self.keys[pos] == kq[order]
        cand = np.where(hit, self.first[pos], 0).astype(np.int64)
        # Verify the bits: a hash collision must not pass a foreign row as an input row.
        same = hit & (self.xyz[cand].view(np.uint32).reshape(-1, 3) == qb[order]).all(axis=1)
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
            self._keypos = self.where.group[np.searchsorted(self.where.rows, self.index)]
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
