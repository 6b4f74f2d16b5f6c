"""Data preprocessing: the box filter, the voxel grid, and keeping up at 0.5x playback."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grader.checks.base import CheckContext, CheckResult, register
from grader.checks.common import (
    SKELETON_BOX,
    SKELETON_VOXEL,
    BoxMatch,
    cloud_finite,
    cloud_topics,
    config_box,
    config_voxel,
    input_match,
    latest_cloud,
    not_run_reason,
    points_from_return,
    row_keys,
)
from grader.checks.steps import Verdict, Words, scored
from grader.checks.timing import (
    Playback,
    check_rate,
    modelled_seconds,
    ros_time,
    scaled_costs,
    simulate_playback,
)
from grader.evidence import ProbeSpec, RecordingRun
from grader.geometry import (
    BoxView,
    in_box,
    in_sorted,
    input_box,
    input_in_box,
    sorted_unique,
    take_rows,
)
from grader.recordings.derivedcache import FrameStore, store_key
from grader.recordings.pointindex import PointMatch
from grader.timing_runs import spread as timing_spread

BOX_METHODS = [
    "box_filter",
    "passthrough_filter",
    "pass_through_filter",
    "crop_box",
    "box_crop",
    "filter_box",
    "apply_box_filter",
    "passthrough",
]
VOXEL_METHODS = [
    "downsample",
    "voxel_downsample",
    "voxel_grid",
    "voxel_filter",
    "downsample_voxel",
    "voxel_grid_filter",
    "voxelize",
]

# Probe inputs avoid points near the skeleton's box faces, so inclusive and exclusive bounds
# select the same points.
_PROBE_N = 4000


def _probe_points(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pts = rng.uniform([-2.0, -1.5, -0.5], [2.0, 1.5, 3.5], size=(_PROBE_N, 3))
    lo, hi = SKELETON_BOX
    near = np.any((np.abs(pts - lo) < 0.01) | (np.abs(pts - hi) < 0.01), axis=1)
    pts[near] += 0.02
    colors = rng.uniform(0.0, 1.0, size=(_PROBE_N, 3))
    return pts.astype(np.float32), colors


def _voxel_points(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed + 1)
    # A dense patch inside the skeleton's box, so a box filter inside downsample keeps it all.
    pts = rng.uniform([-0.3, -0.2, 0.8], [0.3, 0.2, 1.4], size=(6000, 3))
    colors = rng.uniform(0.0, 1.0, size=(6000, 3))
    return pts.astype(np.float32), colors


def preprocessing_probes(seed: int) -> list[ProbeSpec]:
    """Method-level calls: ``box_filter(pts, colors)`` and ``downsample(pts, colors)``."""
    bp, bc = _probe_points(seed)
    vp, vc = _voxel_points(seed)
    return [
        ProbeSpec("box_filter", BOX_METHODS, [bp, bc], seed=seed),
        ProbeSpec("downsample", VOXEL_METHODS, [vp, vc], seed=seed),
    ]


# -- box filter ------------------------------------------------------------------------------


def _box_from_config(ctx: CheckContext) -> tuple[np.ndarray, np.ndarray, str]:
    got = config_box(ctx.run.config)
    if got is not None:
        return got
    lo, hi = SKELETON_BOX
    return lo, hi, "the skeleton's default box (your configuration did not show one)"


def _selection_match(sel: np.ndarray, pts: np.ndarray, expect: np.ndarray) -> tuple[bool, str]:
    """Does a returned selection equal the expected subset of ``pts``?"""
    if sel.dtype == bool:
        got = sel
    elif np.issubdtype(sel.dtype, np.integer):
        got = np.zeros(len(pts), bool)
        got[sel.astype(np.int64)] = True
    else:
        keys = row_keys(sel)
        got = np.isin(row_keys(pts), keys)
        return _got_match(got, expect, len(sel) - int(got.sum()))
    return _got_match(got, expect, 0)


def _got_match(got: np.ndarray, expect: np.ndarray, extra: int) -> tuple[bool, str]:
    """Compare the input points a selection holds with those expected (``extra``: foreign)."""
    if extra > 0:
        return False, f"{extra} returned points are not input points"
    missing = int((expect & ~got).sum())
    wrong = int((got & ~expect).sum())
    if missing == 0 and wrong == 0:
        return True, f"all {int(expect.sum())} points inside the box kept, none outside"
    return False, f"{missing} points inside the box dropped, {wrong} points outside it kept"


@register("box_filter")
def check_box_filter(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """Box filter: the box-stage cloud holds exactly the input points inside the configured box."""
    res = CheckResult("box_filter", "preprocessing", "Box filter", 0.0, 1.0, "")
    why = not_run_reason(ctx.run)
    lo, hi, box_src = _box_from_config(ctx)
    res.details["box"] = {"min": lo.tolist(), "max": hi.tolist(), "read_from": box_src}
    res.interpretations.append({"item": "box", "how": f"read from {box_src}"})
    scene_ok, scene_lines, per_topic = _box_scene(ctx, lo, hi)
    res.details["scene"] = per_topic
    probe_ok, probe_line = _box_probe(ctx, lo, hi, res)
    res.details["probe"] = probe_line
    if scene_ok or probe_ok:
        res.score = 1.0
    lines = [
        f"Box used: min {np.round(lo, 3).tolist()} max {np.round(hi, 3).tolist()} ({box_src})."
    ]
    if why:
        lines.append(f"Not measured on recordings: {why}.")
    lines += scene_lines
    lines.append(probe_line)
    lines.append(
        "Full point: the box-filtered cloud (published, or returned by box_filter) holds "
        "exactly the input points inside your box."
        if res.score
        else "No point: neither a published cloud nor box_filter() returned exactly the input "
        "points inside your box. Publish the box stage (e.g. pipeline/stage0_box) before "
        "downsampling, or keep box_filter(pts, colors) returning (pts, colors)."
    )
    res.output = "\n".join(lines)
    return res


def _frames_with_inputs(ctx: CheckContext):
    """Each frame the node ran on, with the input frame the grader decoded for it."""
    for name, truth in ctx.truths.items():
        rec = ctx.run.recordings.get(name)
        if rec is None:
            continue
        inputs = {f.index: f for f in truth.frames}
        for fr in rec.frames:
            src = inputs.get(fr.index)
            if src is not None:
                yield fr, src


def _latest_clouds(fr):
    """Per topic, the last decodable cloud the node published on that frame."""
    for topic in sorted({c.topic for c in fr.clouds}):
        pc = latest_cloud(fr, topic)
        if pc is not None and pc.cloud is not None:
            yield topic, pc


def _box_scene(ctx: CheckContext, lo: np.ndarray, hi: np.ndarray):
    per_topic: dict[str, dict[str, Any]] = {}
    for fr, src in _frames_with_inputs(ctx):
        box = None
        for topic, pc in _latest_clouds(fr):
            n_q = int(np.count_nonzero(cloud_finite(pc)))
            if n_q == 0:
                continue
            if box is None:
                box = input_box(src, lo, hi)
            # Published rows matched to the input rows by their bits (the box stage is
            # usually an exact, in-order copy of the input rows inside the box: no search).
            match = input_match(src, pc, box)
            stats = per_topic.setdefault(topic, {"frames": 0, "exact": 0, "selection": 0})
            stats["frames"] += 1
            if match.found.mean() < 0.999:
                continue  # not a selection of input points (e.g. voxel averages)
            stats["selection"] += 1
            if match.copy_of_hint:
                stats["exact"] += 1  # the box's rows themselves
                continue
            held_in, held_all = _box_hits(src, match, box, lo, hi)
            expect = len(box.rows)
            # Exact: nothing foreign, every point inside kept, none outside (what _got_match
            # says of the same counts).
            ok = held_all >= n_q and held_in == expect and held_all == held_in
            if not ok:
                # A tolerance of one point in a thousand absorbs points exactly on a face.
                ok = abs(n_q - expect) <= max(1, 0.001 * n_q) and held_in >= 0.999 * expect
            stats["exact"] += int(ok)
    lines = []
    passed = False
    for topic, st in sorted(per_topic.items()):
        if st["selection"] == 0:
            continue
        frac = st["exact"] / max(st["selection"], 1)
        lines.append(
            f"Topic {topic}: a selection of input points on {st['selection']} frames; "
            f"exactly the points inside the box on {st['exact']}."
        )
        if st["selection"] and frac >= 0.9:
            passed = True
    if not lines:
        topics = cloud_topics(ctx.run)
        lines.append(
            "No published cloud was a plain selection of the input points"
            + (
                f" (topics seen: {', '.join(topics)})"
                if topics
                else " (no PointCloud2 was published)"
            )
            + "."
        )
    return passed, lines, per_topic


def _box_hits(src, match: PointMatch, box: BoxView, lo: np.ndarray, hi: np.ndarray
              ) -> tuple[int, int]:
    """``(inside, all)``: the input rows a selection holds inside the box, and in all.

    Each copy of a duplicated input row counts. A box-first match counts each side of the box
    on its own; any other match is counted over the whole cloud's rows.
    """
    if isinstance(match, BoxMatch) and match.box is box:
        inside, outside = match.box_hits()
        return inside, inside + outside
    got = match.selected()
    return int((got & input_in_box(src, lo, hi)).sum()), int(got.sum())


def _box_probe(ctx: CheckContext, lo, hi, res: CheckResult) -> tuple[bool, str]:
    probe = ctx.run.probes.get("box_filter")
    if probe is None:
        return False, "box_filter() was not called (no such method found)."
    if not probe.ok:
        err = probe.error.short() if probe.error else "unknown error"
        return False, f"{probe.method}() raised: {err}"
    if probe.value is None:
        return False, f"{probe.method}(pts, colors) returned None (still the skeleton's stub?)."
    pts, _ = _probe_points(ctx_seed(ctx))
    sel, how = points_from_return(probe.value, len(pts))
    res.interpretations.append({"item": probe.method, "how": how})
    if sel is None:
        res.review.append({"item": probe.method, "why": f"returned value could not be read: {how}"})
        return False, f"{probe.method}() returned something unreadable ({how}); sent to the TA."
    ok, detail = _selection_match(sel, pts, in_box(pts, lo, hi))
    return ok, f"{probe.method}(pts, colors) on {len(pts)} test points: {detail} (read {how})."


def ctx_seed(ctx: CheckContext) -> int:
    """The probe seed (the rubric's seed, carried on the context)."""
    return int(ctx.seed)


# -- voxel grid ------------------------------------------------------------------------------


DENSE_CELLS = 8_000_000  # occupancy as a bool grid up to this many cells (8 MB), else keys


class _Occupied:
    """The voxels a cloud occupies, as ``cell_keys`` of ``floor((p - origin) / v)`` are.

    A dense bool grid over the cells' bounding range when it is small (one pass, no sort),
    else the sorted keys; both answer exactly as the set of packed keys would.
    """

    def __init__(self, source: np.ndarray, origin: np.ndarray, v: float) -> None:
        """Args: source: (3, N) float64 columns; origin: (3,) grid origin; v: voxel size."""
        self.origin, self.v = origin, v
        self.grid: np.ndarray | None = None
        self.keys = np.zeros(0, np.int64)
        self.lo, self.shape = [0, 0, 0], [0, 0, 0]  # the cells' range (none: empty)
        cols = self._cols(source)
        if source.shape[1] == 0:
            self.count = 0
            return
        self.lo = [int(c.min()) for c in cols]
        self.shape = [int(c.max()) - lo + 1 for c, lo in zip(cols, self.lo, strict=True)]
        if int(np.prod(self.shape, dtype=np.float64)) <= DENSE_CELLS:
            self.grid = np.zeros(int(np.prod(self.shape)), dtype=bool)
            self.grid[self._flat(cols)] = True
            self.count = int(np.count_nonzero(self.grid))
        else:
            self.keys = sorted_unique((cols[0] << 42) | (cols[1] << 21) | cols[2])
            self.count = len(self.keys)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(origin and size, counts and range, grid bits or keys): what :meth:`from_arrays` reads."""
        dense = self.grid is not None
        head = np.array([int(dense), self.count, *self.lo, *self.shape], dtype=np.int64)
        body = np.packbits(self.grid) if dense else self.keys
        return np.array([*self.origin, self.v], dtype=np.float64), head, body

    @classmethod
    def from_arrays(cls, where: np.ndarray, head: np.ndarray, body: np.ndarray) -> _Occupied:
        """The occupancy :meth:`arrays` described (e.g. read back from the derived cache)."""
        if where.shape != (4,) or head.shape != (8,) or body.ndim != 1:
            raise ValueError("not an occupancy")
        occ = cls.__new__(cls)
        occ.origin, occ.v = np.array(where[:3], dtype=np.float64), float(where[3])
        dense, occ.count = bool(head[0]), int(head[1])
        occ.lo, occ.shape = [int(x) for x in head[2:5]], [int(x) for x in head[5:8]]
        occ.grid, occ.keys = None, np.zeros(0, np.int64)
        if dense:
            n = int(np.prod(occ.shape))
            if body.dtype != np.uint8 or len(body) != (n + 7) // 8:
                raise ValueError("grid of the wrong size")
            occ.grid = np.unpackbits(body, count=n).view(bool)
            found = int(np.count_nonzero(occ.grid))
        else:
            occ.keys = np.asarray(body, dtype=np.int64)
            found = len(occ.keys)
        if found != occ.count:
            raise ValueError("count does not match")
        return occ

    def _cols(self, t: np.ndarray) -> list[np.ndarray]:
        # Per axis; cell_keys' offset and clip, so cells compare as its keys do.
        out = []
        for ax in range(3):
            c = np.floor((t[ax] - self.origin[ax]) / self.v).astype(np.int64) + (1 << 20)
            out.append(np.clip(c, 0, (1 << 21) - 1))
        return out

    def _flat(self, cols: list[np.ndarray]) -> np.ndarray:
        return ((cols[0] - self.lo[0]) * self.shape[1] + (cols[1] - self.lo[1])) * self.shape[
            2] + (cols[2] - self.lo[2])

    def holds(self, q: np.ndarray) -> np.ndarray:
        """Per point of ``q`` ((3, M) float64 columns), whether its voxel is occupied."""
        cols = self._cols(q)
        if self.grid is None:
            return in_sorted(self.keys, (cols[0] << 42) | (cols[1] << 21) | cols[2])
        inside = np.ones(q.shape[1], dtype=bool)
        for c, lo, n in zip(cols, self.lo, self.shape, strict=True):
            inside &= (c >= lo) & (c < lo + n)
        out = np.zeros(q.shape[1], dtype=bool)
        out[inside] = self.grid[self._flat([c[inside] for c in cols])]
        return out


def _columns(p: np.ndarray) -> np.ndarray:
    """(N, 3) points as (3, N) contiguous float64 columns (exact widening)."""
    return np.ascontiguousarray(np.asarray(p, dtype=np.float64).reshape(-1, 3).T)


def _voxel_fit(
    q: np.ndarray, source: np.ndarray, v: float, memo: dict | None = None,
    store: FrameStore | None = None, box_key: tuple = (),
) -> tuple[float, float, str]:
    """(count ratio error, fraction of outputs inside an occupied voxel, grid origin used).

    ``memo`` keeps the occupied cells of ``source`` per voxel size and origin, for several
    clouds compared with the same source; ``store`` (with the ``box_key`` that made
    ``source``) keeps them for the next grade of the recording.
    """
    memo = {} if memo is None else memo
    qc = _columns(q)
    best = (np.inf, 0.0, "")
    for origin_name in ("0", "min", "half"):
        if (v, origin_name) not in memo:
            memo[(v, origin_name)] = _occupied(source, v, origin_name, memo, store, box_key)
        occ = memo[(v, origin_name)]
        if occ.count == 0:
            continue
        err = abs(len(q) - occ.count) / occ.count
        inside = float(occ.holds(qc).mean()) if len(q) else 0.0
        if (err, -inside) < (best[0], -best[1]):
            best = (err, inside, origin_name)
        if best[0] == 0.0 and best[1] == 1.0:
            break  # no later origin can beat an exact fit (ties keep the first)
    return best


def _occupied(source: np.ndarray, v: float, origin_name: str, memo: dict,
              store: FrameStore | None, box_key: tuple) -> _Occupied:
    """The occupancy of ``source`` at ``v`` and the named origin: stored, or made (and stored)."""
    name = store_key("voxel", __file__, *box_key, v, origin_name) if store else ""
    if store is not None:
        parts = [store.get(f"{name}.{p}") for p in ("where", "head", "body")]
        if all(p is not None for p in parts):
            try:
                return _Occupied.from_arrays(*parts)
            except (ValueError, IndexError, TypeError):
                pass  # unreadable: make it again
    if "columns" not in memo:
        memo["columns"] = _columns(source)
    cols = memo["columns"]
    origin = (np.zeros(3) if origin_name == "0" else cols.min(axis=1)
              if origin_name == "min" else np.full(3, v / 2))
    occ = _Occupied(cols, origin, v)
    if store is not None:
        for p, arr in zip(("where", "head", "body"), occ.arrays(), strict=True):
            store.put(f"{name}.{p}", arr)
    return occ


@register("voxel_grid")
def check_voxel_grid(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """Voxel grid: one point per occupied voxel of the configured size, each inside its voxel."""
    tol = float(params.get("count_tolerance", 0.02))
    res = CheckResult("voxel_grid", "preprocessing", "Voxel downsampling", 0.0, 1.0, "")
    got = config_voxel(ctx.run.config)
    sizes: list[float]
    if got:
        sizes, src = [got[0]], got[1]
    else:
        sizes, src = [0.01, 0.015, SKELETON_VOXEL, 0.025, 0.03, 0.04, 0.05], "inferred"
    res.interpretations.append(
        {"item": "voxel size", "how": f"{sizes[0] if got else 'tried ' + str(sizes)} ({src})"}
    )
    lines = []
    scene_ok, scene = _voxel_scene(ctx, sizes, tol)
    res.details["scene"] = scene
    for topic, st in sorted(scene.items()):
        lines.append(
            f"Topic {topic}: {st['pass']} of {st['frames']} frames have one point per "
            f"occupied {st['size']} m voxel (within {tol:.0%}), each inside its voxel."
        )
    probe_ok, probe_line = _voxel_probe(ctx, sizes, tol, res)
    lines.append(probe_line)
    if scene_ok or probe_ok:
        res.score = 1.0
    why = not_run_reason(ctx.run)
    if why:
        lines.insert(0, f"Not measured on recordings: {why}.")
    lines.append(
        "Full point."
        if res.score
        else "No point: no published cloud or downsample() result had one point per occupied "
        "voxel. Hint: key each point by np.floor(p / voxel_size), np.unique(..., "
        "return_inverse=True), then average points and colours per key."
    )
    res.output = "\n".join(lines)
    return res


def _voxel_scene(ctx: CheckContext, sizes: list[float], tol: float):
    """Compare each published cloud with the voxels of the box stage it came from."""
    lo, hi, _ = _box_from_config(ctx)
    out: dict[str, dict[str, Any]] = {}
    for fr, src in _frames_with_inputs(ctx):
        boxed = None
        memo: dict = {}
        for topic, pc in _latest_clouds(fr):
            if boxed is None:
                boxed = input_box(src, lo, hi).xyz
            if len(boxed) == 0:
                break
            fin = cloud_finite(pc)
            n_q = int(np.count_nonzero(fin))
            if n_q == 0 or n_q >= 0.9 * len(boxed):
                continue  # not downsampled
            q = take_rows(pc.cloud.xyz, fin)
            best = min(
                ((_voxel_fit(q, boxed, v, memo, src.store, (*lo, *hi)), v) for v in sizes),
                key=lambda t: t[0][0],
            )
            (err, inside, origin), v = best
            st = out.setdefault(
                topic,
                {"frames": 0, "pass": 0, "size": v, "origin": origin, "worst_count_error": 0.0},
            )
            st["frames"] += 1
            st["worst_count_error"] = round(max(st["worst_count_error"], float(err)), 4)
            st["pass"] += int(err <= tol and inside >= 0.98)
    ok = any(st["frames"] and st["pass"] / st["frames"] >= 0.9 for st in out.values())
    return ok, out


def _voxel_probe(ctx: CheckContext, sizes: list[float], tol: float, res: CheckResult):
    probe = ctx.run.probes.get("downsample")
    if probe is None:
        return False, "downsample() was not called (no such method found)."
    if not probe.ok:
        return False, f"{probe.method}() raised: {probe.error.short() if probe.error else '?'}"
    if probe.value is None:
        return False, f"{probe.method}(pts, colors) returned None (still the skeleton's stub?)."
    pts, _ = _voxel_points(ctx_seed(ctx))
    sel, how = points_from_return(probe.value, len(pts))
    if sel is None or sel.dtype == bool or np.issubdtype(sel.dtype, np.integer):
        res.review.append({"item": probe.method, "why": f"returned value read as: {how}"})
        return False, f"{probe.method}() returned no (M, 3) points ({how})."
    res.interpretations.append({"item": probe.method, "how": how})
    (err, inside, origin), v = min(
        ((_voxel_fit(sel.astype(np.float64), pts.astype(np.float64), v), v) for v in sizes),
        key=lambda t: t[0][0],
    )
    ok = err <= tol and inside >= 0.98
    return ok, (
        f"{probe.method}(pts, colors) on {len(pts)} test points: {len(sel)} points out; "
        f"count off by {err:.1%} from the occupied {v} m voxels (grid origin {origin}), "
        f"{inside:.0%} inside an occupied voxel."
    )


# -- lag at 0.5x -----------------------------------------------------------------------------


# The lag measurement's own spread: how far a node's median-of-runs cost over the reference's
# moves between grades of it on an idle, a loaded and a quota'd machine and in a batch
# (bench/timing_stability.py, 8 grades each: 1247-1457 ms scaled for the node 10% over the
# full point, 17% apart; 1994-2383 ms for the struct-per-point decoder, 20% apart). Pure-Python
# work slows differently from the NumPy reference, so the scaling leaves that much; a verdict
# that a cost this much lower would raise is given the higher one ("on the edge").
EDGE = 0.20
LAG_NAME = "No significant lag at 0.5x playback"


def lag_verdict(play: Callable[[float], Any], worked: bool, full: float, half: float,
                band: float = EDGE) -> tuple[float, Any, bool]:
    """The lag score of a simulated playback, raised when the edge band would raise it.

    Args:
        play: The playback with every measured cost multiplied by a factor.
        worked: Whether the node did the work (:func:`did_work`): speed counts only then.
        full: The share of clouds answered, with a flat backlog, for the full point.
        half: The share for half a point.
        band: How much lower a cost the higher verdict is given for.

    Returns:
        (score, the playback at the measured costs, whether the band raised the score).
    """

    def score(p: Any) -> float:
        if not worked:
            return 0.0
        if p.answered_fraction >= full and not p.backlog_grows:
            return 1.0
        return 0.5 if p.answered_fraction >= half else 0.0

    sim = play(1.0)
    measured = score(sim)
    if measured < 1.0 and worked:
        edged = score(play(1.0 - band))
        if edged > measured:
            return edged, sim, True
    return measured, sim, False


def frame_groups(rec: RecordingRun) -> list[str]:
    """How each timing frame ended: "answered", "skipped" (to keep up), "silent" (returned
    publishing nothing) or "error". Which frames end how is the node's doing and the same in
    every grade; what each costs moves between grades.

    Args:
        rec: The timing frames as run.

    Returns:
        One word a frame, in order.
    """
    return ["skipped" if f.skipped else "answered" if f.answered else "error" if not f.ok
            else "silent" for f in rec.frames]


def typical_costs(costs: list[float], groups: list[Any]) -> list[float]:
    """Each frame's cost replaced by the median cost of the frames that ended as it did: the
    costs the playback runs, so the verdict rests on the median cost and not on single frames.

    A grade's frames move apart between grades by what one frame's runs moved (their mean, on
    which the replay's throughput rests, moves with them), so two grades of one median cost
    got different verdicts near a threshold (bench/verdict_rule.py); the median of like
    frames does not move with one frame, and a node that answers some clouds and returns early
    on others keeps both costs.

    Args:
        costs: Seconds a frame.
        groups: How each frame ended (:func:`frame_groups`), in the same order.

    Returns:
        Seconds a frame, in order.
    """
    med: dict[Any, float] = {}
    for g in set(groups):
        med[g] = float(np.median([c for c, h in zip(costs, groups) if h == g]))
    return [med[g] for g in groups]


def did_work(rec: RecordingRun) -> bool:
    """Whether the node did the work on these frames: speed only counts for a node that does.

    One that publishes nothing derived from the cloud (the bare skeleton) is fast because it
    does nothing: no stage cloud with points and no cylinder marker added.

    Args:
        rec: The timing frames as run.

    Returns:
        Whether any frame published a non-empty cloud or added a cylinder marker.
    """
    return any(
        any(c.cloud is not None and c.width * c.height > 0 for c in f.clouds)
        or any(m.type == 3 and m.action == 0 for m in f.markers)
        for f in rec.frames
    )


@dataclass
class LagMeasurement:
    """What the lag check measured on the timing frames, and the playback it runs them in."""

    problem: str = ""  # why nothing was measured (the node never ran, or no timing frame)
    rec: RecordingRun | None = None  # the node's timing frames
    ref: RecordingRun | None = None  # the reference's, timed in turns with them (None: untimed)
    rate: float = 0.5  # the playback's --rate
    depth: int = 10  # the node's keep-last queue depth
    seconds: float = 60.0  # seconds of playback simulated
    nominal: float = 0.15  # the reference's budgeted seconds a frame
    distro: str = "humble"
    per_element: float = 0.0  # nominal seconds an element Humble's setters check is charged
    durations: list[float] = field(default_factory=list)  # the node's measured seconds a frame
    modelled: list[float] = field(default_factory=list)  # nominal seconds charged a frame
    skipped: list[bool] = field(default_factory=list)
    stamps: list[int] = field(default_factory=list)
    stretch: float = 1.0  # the reference's measured over budgeted median (1: no reference)
    ref_median: float | None = None
    spread: float = 0.0  # how far this grade's runs disagree (the node's and the reference's)
    costs: list[float] = field(default_factory=list)  # scaled, with the modelled time added
    groups: list[str] = field(default_factory=list)  # how each frame ended (frame_groups)
    typical: list[float] = field(default_factory=list)  # what the playback runs (typical_costs)
    worked: bool = False  # did_work
    ros_lines: list[str] = field(default_factory=list)  # ros_time's sentences
    ros: dict[str, Any] = field(default_factory=dict)  # ros_time's medians

    def play(self, factor: float) -> Playback:
        """The keep-last playback with each frame at its typical cost times ``factor``."""
        return simulate_playback(self.stamps, [c * factor for c in self.typical],
                                 rate=self.rate, depth=self.depth, seconds=self.seconds,
                                 skipped=self.skipped)

    def reference_playback(self) -> Playback | None:
        """The reference's frames replayed the same way, on the nominal machine."""
        if self.ref is None:
            return None
        return simulate_playback(self.stamps, [f.cost / self.stretch for f in self.ref.frames],
                                 rate=self.rate, depth=self.depth, seconds=self.seconds)


def _queue_depth(subscriptions: list[dict[str, Any]], default: int) -> int:
    """The depth of the node's first point-cloud subscription that says one."""
    for sub in subscriptions:
        if "PointCloud2" in str(sub.get("type", "")) and sub.get("depth"):
            return int(sub["depth"])
    return default


def _calibration(ref: RecordingRun | None, nominal: float) -> tuple[float, float | None]:
    """``(stretch, the reference's median)``: this machine's seconds over the nominal one's."""
    if ref is None:
        return 1.0, None
    ref_median = float(np.median([f.cost for f in ref.frames]))
    return (ref_median / nominal if ref_median > 0 else 1.0), ref_median


def measure_lag(ctx: CheckContext) -> LagMeasurement:
    """Measure the node's timing frames against the reference's (what :func:`check_lag` says).

    Args:
        ctx: The run, its timing frames and the reference's, the rubric's timing section.

    Returns:
        The measurement; only ``problem`` (and the timing settings) when nothing was measured.
    """
    timing = dict(ctx.timing_params or {})
    m = LagMeasurement(rate=float(timing.get("rate", 0.5)),
                       depth=int(timing.get("queue_depth", 10)),
                       nominal=float(timing.get("reference_nominal_seconds", 0.15)),
                       seconds=float(timing.get("simulate_seconds", 60.0)),
                       distro=str(timing.get("ros", "humble")))
    rec = ctx.run.recordings.get(ctx.timing_recording or "")
    why = not_run_reason(ctx.run)
    if rec is None or not rec.frames or why:
        m.problem = why or "the node never processed a timing frame"
        return m
    m.rec = rec
    m.ref = ctx.reference_timing if ctx.reference_timing and ctx.reference_timing.frames else None
    m.depth = _queue_depth(ctx.run.subscriptions, m.depth)
    m.durations = [f.cost for f in rec.frames]
    m.per_element = check_rate(timing)
    m.modelled = modelled_seconds(rec.frames, m.per_element)
    m.skipped = [f.skipped for f in rec.frames]
    m.stamps = list(ctx.timing_stamps[: len(m.durations)]) or [
        int(i * 5e8) for i in range(len(m.durations))
    ]
    m.stretch, m.ref_median = _calibration(m.ref, m.nominal)
    # How far the runs of this grade disagree (the student's and the reference's: a ratio
    # spreads by both), said and kept; the verdict's band is EDGE, fixed, so that where the
    # higher verdict starts does not itself move with the load.
    m.spread = timing_spread(rec) + (timing_spread(m.ref) if m.ref is not None else 0.0)
    m.costs = scaled_costs(m.durations, m.stretch, m.modelled)
    m.groups = frame_groups(rec)
    m.typical = typical_costs(m.costs, m.groups)
    m.worked = did_work(rec)
    checked = float(np.median([f.checked for f in rec.frames]))
    m.ros_lines, m.ros = ros_time(m.durations, [f.ros_seconds for f in rec.frames], m.distro,
                                  m.modelled, m.stretch, checked, m.per_element)
    return m


@dataclass
class LagVerdict(Verdict):
    """lag's verdict: the score, the thresholds and band it was given by, the playback."""

    full: float  # the share answered, with a flat backlog, for the full point
    half: float  # the share for half a point
    band: float  # how much lower a cost the higher verdict is given for
    sim: Playback | None = None  # the playback at the measured costs (None: not measured)
    on_edge: bool = False  # whether the band raised the score


def lag_check_verdict(m: LagMeasurement, params: dict[str, Any]) -> LagVerdict:
    """Score the measurement with :func:`lag_verdict` on the rubric's thresholds.

    Args:
        m: What :func:`measure_lag` found.
        params: ``full_fraction`` (default 0.9) and ``half_fraction`` (0.5).

    Returns:
        The verdict, out of 1; 0 when nothing was measured.
    """
    full = float(params.get("full_fraction", 0.9))
    half = float(params.get("half_fraction", 0.5))
    if m.problem:
        return LagVerdict(0.0, 1.0, full, half, EDGE)
    score, sim, on_edge = lag_verdict(m.play, m.worked, full, half, EDGE)
    return LagVerdict(score, 1.0, full, half, EDGE, sim, on_edge)


def _runs_words(runs: int) -> str:
    return f"the median of {runs} runs" if runs > 1 else "one run"


def _cost_words(m: LagMeasurement) -> list[str]:
    """What was measured a frame, and how the reference's timing scaled it."""
    assert m.rec is not None
    med = float(np.median(m.durations))
    lines = [
        f"Measured: your callback's own work, its CPU time (all threads, at most its time on "
        f"the clock) plus any wait of its own, not its waits for a CPU; {_runs_words(m.rec.runs)} "
        f"of each of the {len(m.durations)} full-resolution timing frames: median "
        f"{med * 1000:.0f} ms, max {max(m.durations) * 1000:.0f} ms.",
        *m.ros_lines,
    ]
    total = float(np.median(m.costs))
    plus = " with the modelled time added" if any(m.modelled) else ""
    if m.ref_median is not None and m.ref is not None:
        lines.append(
            f"Scaled: the reference, timed the same way between your runs "
            f"({_runs_words(m.ref.runs)}), took {m.ref_median * 1000:.0f} ms here against its "
            f"budget of {m.nominal * 1000:.0f} ms, so your times count {1 / m.stretch:.2f}x: "
            f"median{plus} {total * 1000:.0f} ms, {total / m.nominal:.1f} times the reference's.")
    else:
        lines.append("No reference timing here: the plain 0.5x budget is used"
                     + (f"; median{plus} {total * 1000:.0f} ms." if plus else "."))
    return lines


def _playback_words(m: LagMeasurement, sim: Playback) -> list[str]:
    """What the replay did, and what the skipped clouds cost."""
    assert m.rec is not None
    lines = [
        f"At --rate {m.rate:g} a cloud arrives every {sim.period:.2f} s; with a keep-last queue "
        f"of {m.depth}, replaying for {m.seconds:.0f} s with each cloud at your median cost (of "
        f"the clouds that ended alike: a single slow frame does not move it), your node answers "
        f"{sim.answered_fraction:.0%} of the clouds"
        + (" and its backlog grows." if sim.backlog_grows else " and its backlog stays flat.")]
    if any(m.skipped):
        which = ", ".join(str(f.index) for f in m.rec.frames if f.skipped)
        lines.append(
            f"It skipped {sum(m.skipped)} of {len(m.skipped)} timing clouds (frames {which}): the "
            "callback returned publishing nothing, and answered the same cloud fed again after "
            "a pause. Playback counts a skipped cloud as not answered; this is the only check "
            "it costs (planes, cylinders and labels are judged on the frames answered).")
    return lines


def _wait_words(m: LagMeasurement) -> tuple[list[str], list[dict[str, Any]]]:
    """When the callback waits off the CPU by its own doing, the sentence and the TA's entry."""
    assert m.rec is not None
    wait = float(np.median([f.waited for f in m.rec.frames]))
    if not wait > max(0.05, 0.25 * float(np.median(m.durations))):
        return [], []
    return ([f"Of that, a median {wait * 1000:.0f} ms a frame your callback "
             "waited off the CPU by its own doing (sleep, I/O or a lock), not for a CPU: it is "
             "charged, as under ROS it delays the next cloud just as work does."],
            [{"item": "lag", "why": f"the callback waits a median {wait * 1000:.0f} ms a frame "
              "off the CPU (sleep, I/O or a lock), charged as its own time"}])


def _verdict_words(m: LagMeasurement, v: LagVerdict) -> list[str]:
    """The thresholds, the edge band when it raised the score, and what else cost the point."""
    assert m.rec is not None
    lines = [f"Full point at ≥ {v.full:.0%} answered with a flat backlog, half at ≥ {v.half:.0%}."]
    if v.on_edge:
        lines.append(
            f"On the edge: {1 - v.band:.0%} of the times measured would earn {v.score:g}, and "
            f"the measurement spreads by {v.band:.0%} between grades (its runs in this one "
            f"disagree by {m.spread:.0%}), so the higher verdict is given.")
    if not m.worked:
        lines.append(
            "No point: on the timing frames your node published no stage cloud and no "
            "cylinder marker, so there was no processing to time."
        )
    errors = [f for f in m.rec.frames if not f.ok]
    if errors:
        lines.append(
            f"{len(errors)} timing frames ended in an error: {errors[0].error.short() if errors[0].error else ''}"
        )
    if len(m.rec.frames) < m.rec.frames_total:
        lines.append(f"Only {len(m.rec.frames)} of {m.rec.frames_total} timing frames finished.")
    return lines


def lag_words(m: LagMeasurement, v: LagVerdict) -> Words:
    """Write lag's output and, when the callback waits by its own doing, the TA's entry.

    Args:
        m: What :func:`measure_lag` found.
        v: :func:`lag_check_verdict`'s score, thresholds and playback.

    Returns:
        The words.
    """
    if m.problem or v.sim is None:
        return Words(f"Not measured: {m.problem}.")
    waits, review = _wait_words(m)
    lines = [*_cost_words(m), *_playback_words(m, v.sim), *waits, *_verdict_words(m, v)]
    return Words("\n".join(lines), review)


def lag_details(m: LagMeasurement, v: LagVerdict) -> dict[str, Any]:
    """The report's evidence: every frame's times, the scaling and both playbacks.

    Args:
        m: What :func:`measure_lag` found.
        v: The verdict (its playback and whether the band raised it).

    Returns:
        JSON-able details (empty when nothing was measured).
    """
    if m.rec is None or v.sim is None:
        return {}
    rec, ref = m.rec, m.ref
    details: dict[str, Any] = {
        "durations": m.durations,
        "reference_durations": [f.cost for f in ref.frames] if ref is not None else None,
        # Nominal seconds a frame charged for Humble's element checks (elements x the rate).
        "modelled": m.modelled,
        "checked": [f.checked for f in rec.frames],
        "groups": m.groups,
        "check_rate_ns": m.per_element * 1e9,
        "stamps": m.stamps,
        "rate": m.rate,
        "period": v.sim.period,
        "depth": m.depth,
        "stretch": m.stretch,
        "measure": "cpu",
        "skipped_frames": [f.index for f in rec.frames if f.skipped],
        "simulation": v.sim.to_dict(),
        # Measured times, apart from what a regrade repeats exactly.
        "seconds": {"wall": [f.seconds for f in rec.frames],
                    "cpu": [f.cpu_seconds for f in rec.frames],
                    "waited": [f.waited for f in rec.frames],
                    "runs": rec.runs, "reference_runs": ref.runs if ref is not None else 0,
                    "spread": round(m.spread, 4), "band": round(v.band, 4),
                    # What the playback ran: each frame at the median scaled cost of its group.
                    "typical": m.typical,
                    "on_edge": v.on_edge},
    }
    ref_sim = m.reference_playback()
    if ref_sim is not None:
        details["reference_simulation"] = ref_sim.to_dict()
    details["did_work"] = m.worked
    details["ros"] = m.ros
    return details


@register("lag")
def check_lag(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """No significant lag: simulated keep-last playback at the rubric's rate.

    A frame's cost is the CPU time the worker used in its callback (every thread, never more
    than the callback took on the clock) plus what it waited by its own doing (a sleep, I/O),
    not the wait for a CPU; the median of the timing runs. The reference's,
    measured the same way on the same frames in turns with the node's, calibrates the
    machine: the node's costs are scaled by the reference's budgeted median over its measured
    one (slower machines stretch the budget, faster ones shrink it), so the verdict rests on
    the node's cost relative to the reference's, which the machine's load and speed barely
    move. Each frame is replayed at the median cost of the frames that ended as it did
    (:func:`typical_costs`), so the verdict rests on the median and not on single frames. What
    the stand-in emulates instead of running (Humble's per-element setter checks) is charged at
    the rubric's rate on the nominal machine, added after the scaling. A cloud the node skipped
    to keep up counts as processed but not answered. When the verdict is within the
    measurement's own spread of a threshold, the higher one is given.

    Args:
        ctx: The run, its timing frames and the reference's.
        params: ``full_fraction``, ``half_fraction``.

    Returns:
        The result, out of 1.
    """
    m = measure_lag(ctx)
    v = lag_check_verdict(m, params)
    return scored("lag", "preprocessing", LAG_NAME, v, lag_words(m, v), lag_details(m, v))
