"""Helpers the category checks share: config lookup, point matching, reading returned values."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from grader.evidence import FrameRun, PublishedCloud, RunEvidence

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
    return cloud_xyz[np.isfinite(cloud_xyz).all(axis=1)]


def row_keys(xyz: np.ndarray) -> np.ndarray:
    """One uint64 key per float32 row, equal exactly when the rows' bits are equal.

    The three 32-bit patterns are mixed with odd multipliers; a collision between two
    different rows is about as likely as 1 in 2**64, far below anything a check could notice,
    and integer keys make ``np.isin``/``np.unique`` an order of magnitude faster than row-wise.
    """
    a = np.ascontiguousarray(np.asarray(xyz, dtype=np.float32).reshape(-1, 3)).view(np.uint32)
    a = a.astype(np.uint64)
    with np.errstate(over="ignore"):
        k = a[:, 0] * np.uint64(0x9E3779B97F4A7C15)
        k ^= (a[:, 1] + np.uint64(0x632BE59BD9B4E019)) * np.uint64(0xBF58476D1CE4E5B9)
        k ^= (a[:, 2] + np.uint64(0x85EBCA77C2B2AE63)) * np.uint64(0x94D049BB133111EB)
        k ^= k >> np.uint64(31)
    return k


def cell_keys(cells: np.ndarray) -> np.ndarray:
    """Pack integer (N, 3) grid cells into one int64 each (21 bits per axis, offset)."""
    c = np.asarray(cells, dtype=np.int64) + (1 << 20)
    c = np.clip(c, 0, (1 << 21) - 1)
    return (c[:, 0] << 42) | (c[:, 1] << 21) | c[:, 2]


def in_box(xyz: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.all((xyz >= lo) & (xyz <= hi), axis=1)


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
