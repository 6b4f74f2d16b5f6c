"""Plane segmentation: floor, ceiling and table removed, cylinders and walls kept."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grader.checks.base import CheckContext, CheckResult, register
from grader.checks.common import cloud_finite, first_few, input_match, known_match
from grader.checks.conventions import pick_probe, probe_seed, read_plane_return
from grader.checks.matching import box_of, frame_error, graded_recordings, pair_frames, run_problem
from grader.checks.steps import ProbeSummary, Verdict, Words, never_ran, scored
from grader.evidence import FrameRun, ProbeSpec, PublishedCloud, RecordingRun
from grader.geometry import held, input_box, sorted_unique, take_rows
from grader.recordings.decoded import FrameTruth, RecordingTruth
from grader.recordings.derivedcache import store_key
from grader.recordings.labels import LABEL_DEFAULTS, label_points

CATEGORY = "plane_segmentation"
NAME = "Floor, ceiling and table removed; cylinders kept; walls not taken for the floor"
REMOVABLE = ("floor", "ceiling", "table")
PROBE_NAME = "find_plane_ransac"
PLANE_METHODS = [
    "find_plane_ransac",
    "ransac_plane",
    "plane_ransac",
    "find_plane",
    "fit_plane_ransac",
    "segment_plane",
    "fit_plane",
    "detect_plane",
]
DEFAULTS: dict[str, Any] = {
    "removed_fraction": 0.90,
    "kept_fraction": 0.90,
    "grid": 0.04,
    "wall_kept_fraction": 0.5,
    # A kept cylinder/wall cell may be filled from a neighbouring cell: a voxel grid coarser
    # than the 4 cm cells moves points across a cell border.
    "kept_neighbourhood": 1,
    # Not for walls: a wall taken for the floor leaves its noisy outliers scattered over
    # its cells, and a neighbourhood would count those as kept (measured on the wall stress
    # scene: kept walls 0.93-0.98 of cells without it, removed walls 0.02-0.22 at a 2-3 cm
    # threshold; with a neighbourhood removed walls read 0.56-0.80).
    "wall_neighbourhood": 0,
    # Cylinder points this close to a floor/table are removed with it by a correct node.
    "plane_margin": 0.03,
    "min_cells": 5,  # fewer truth cells than this: the surface is not judged on that frame
    "plane_tol": 0.03,
    "cylinder_tol": 0.02,
    "noise_per_z2": 0.005,
}
_FLOOR_Y = 0.30


def plane_probe_input(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The probe's points: a floor at y = 0.30, a wall at z = 1.9 and two cylinders.

    Args:
        seed: Seeds the noise and the order.

    Returns:
        ``(points (N, 3) float64, floor mask)``, about 3,000 points, shuffled.
    """
    rng = np.random.default_rng(seed)
    floor = np.column_stack(
        [
            rng.uniform(-0.8, 0.8, 1800),
            _FLOOR_Y + rng.normal(0, 0.003, 1800),
            rng.uniform(0.4, 1.8, 1800),
        ]
    )
    wall = np.column_stack(
        [rng.uniform(-0.8, 0.8, 800), rng.uniform(-0.5, 0.28, 800), 1.9 + rng.normal(0, 0.003, 800)]
    )
    cyl = []
    for cx, cz in ((-0.3, 1.0), (0.35, 1.4)):
        # The half facing the camera, as a depth camera sees it.
        ang = np.arctan2(-cz, -cx) + rng.uniform(-np.pi / 2, np.pi / 2, 200)
        cyl.append(
            np.column_stack(
                [cx + 0.055 * np.cos(ang), rng.uniform(-0.10, 0.28, 200), cz + 0.055 * np.sin(ang)]
            )
        )
    pts = np.vstack([floor, wall, *cyl])
    is_floor = np.zeros(len(pts), dtype=bool)
    is_floor[: len(floor)] = True
    order = rng.permutation(len(pts))
    return pts[order], is_floor[order]


def plane_probes(seed: int) -> list[ProbeSpec]:
    """The method-level probe of ``find_plane_ransac`` (evidence only; scoring is scene-level).

    Args:
        seed: The rubric's seed (the check rebuilds the input from ``CheckContext.seed``).

    Returns:
        Two probes, ``find_plane_ransac`` (on the pipeline) and ``find_plane_ransac_module``
        (a module function): the student's plane method on :func:`plane_probe_input`.
    """
    pts, _ = plane_probe_input(seed)
    return [
        ProbeSpec(PROBE_NAME, list(PLANE_METHODS), args=[pts], target="pipeline", seed=seed),
        # Module-level functions instead of a pipeline class (seen in real submissions).
        ProbeSpec(
            PROBE_NAME + "_module", list(PLANE_METHODS), args=[pts], target="module", seed=seed
        ),
    ]


def _cells(xyz: np.ndarray, grid: float) -> np.ndarray:
    """Encode the grid cell of each point (N, 3) as one int64."""
    # Clipped so a wild published point cannot overflow the 21-bit fields. Column by column
    # on contiguous columns: the same numbers, at a fraction of the (N, 3) cost.
    cols = np.ascontiguousarray(np.asarray(xyz, dtype=np.float64).reshape(-1, 3).T)
    i, j, k = (np.floor(np.clip(c, -1e4, 1e4) / grid).astype(np.int64) + (1 << 20) for c in cols)
    return (i << 42) | (j << 21) | k


def _box_cells(ft: FrameTruth, params: dict[str, Any]) -> np.ndarray:
    """Grid cells of the input points inside the box (box order), once per grid."""
    lo, hi = box_of(params)
    key = ("box_cells", float(params["grid"]), *lo, *hi)
    got = ft.derived.get(key)
    if got is None:
        name = store_key("cells", __file__, *key[1:])
        got = ft.store.get(name) if ft.store is not None else None
        if got is None or got.dtype != np.int64 or len(got) != len(input_box(ft, lo, hi).rows):
            got = _cells(input_box(ft, lo, hi).xyz, float(params["grid"]))
            if ft.store is not None:
                ft.store.put(name, got)
        ft.derived[key] = got
    return got


def _dilate(cells: np.ndarray, k: int) -> np.ndarray:
    if k <= 0 or len(cells) == 0:
        return cells
    r = np.arange(-k, k + 1, dtype=np.int64)
    offs = ((r[:, None, None] << 42) + (r[None, :, None] << 21) + r[None, None, :]).reshape(-1)
    return sorted_unique((cells[:, None] + offs[None, :]).reshape(-1))


@dataclass
class FrameTruthCells:
    """The grid cells the truth puts each kind of surface in, inside the box."""

    removable: dict[int, np.ndarray]  # plane index -> unique cells
    cylinders: dict[int, np.ndarray]
    walls: dict[int, np.ndarray]
    kinds: dict[int, str]


def _cached_labels_fit(params: dict[str, Any]) -> bool:
    """Whether the parsed cache's labels were made with these tolerances (the defaults)."""
    want = (params["plane_tol"], params["cylinder_tol"], params["noise_per_z2"])
    return tuple(float(x) for x in want) == LABEL_DEFAULTS


def _box_labels(ft: FrameTruth, params: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Plane and cylinder labels of the input points inside the box (box order), once."""
    key = ("box_labels", params["plane_tol"], params["cylinder_tol"], params["noise_per_z2"])
    got = ft.derived.get(key)
    if got is None:
        assert ft.truth is not None
        box = input_box(ft, *box_of(params))
        if _cached_labels(ft, params):
            got = (np.asarray(ft.plane_index)[box.rows], np.asarray(ft.cylinder_index)[box.rows])
        else:
            got = label_points(
                box.xyz, ft.truth,
                params["plane_tol"], params["cylinder_tol"], params["noise_per_z2"],
            )
        ft.derived[key] = got
    return got


def _cached_labels(ft: FrameTruth, params: dict[str, Any]) -> bool:
    """Whether the frame carries per-point labels (parsed cache) made with these tolerances."""
    return (
        _cached_labels_fit(params)
        and ft.plane_index is not None
        and ft.cylinder_index is not None
        and len(ft.plane_index) == len(ft.cloud.xyz)
    )


_CELL_PARAMS = ("grid", "plane_margin", "min_cells", "plane_tol", "cylinder_tol", "noise_per_z2")


def truth_cells(ft: FrameTruth, params: dict[str, Any]) -> FrameTruthCells:
    """Cells of the input frame's truth planes and cylinders inside the box.

    Kept in the frame's derived store (they depend on the frame, its truth and the settings
    only), so the next grade of the recording reads them back.
    """
    assert ft.truth is not None
    if ft.store is None:
        return _truth_cells(ft, params)
    lo, hi = box_of(params)
    name = store_key("truthcells", __file__, *lo, *hi, *(float(params[k]) for k in _CELL_PARAMS))
    table, body = ft.store.get(f"{name}.table"), ft.store.get(f"{name}.body")
    kinds = {k: pl.kind for k, pl in enumerate(ft.truth.planes)}
    if table is not None and body is not None and table.ndim == 2 and table.shape[1] == 3 \
            and int(table[:, 2].sum()) == len(body):
        parts: tuple[dict[int, np.ndarray], ...] = ({}, {}, {})
        at = 0
        for part, key, n in table.tolist():
            parts[part][key] = body[at:at + n]
            at += n
        return FrameTruthCells(*parts, kinds)
    got = _truth_cells(ft, params)
    groups = (got.removable, got.cylinders, got.walls)
    rows = [[i, k, len(v)] for i, g in enumerate(groups) for k, v in g.items()]
    arrays = [v for g in groups for v in g.values()]
    ft.store.put(f"{name}.body", np.concatenate(arrays) if arrays else np.zeros(0, np.int64))
    ft.store.put(f"{name}.table", np.array(rows, dtype=np.int64).reshape(-1, 3))
    return got


def _truth_cells(ft: FrameTruth, params: dict[str, Any]) -> FrameTruthCells:
    assert ft.truth is not None
    box = input_box(ft, *box_of(params))
    pi, ci = _box_labels(ft, params)
    p = box.xyz
    cells = _box_cells(ft, params)
    kinds = {k: pl.kind for k, pl in enumerate(ft.truth.planes)}
    # Cylinder points near a floor/table: only the cylinder points need the test.
    on_cyl = np.flatnonzero(ci >= 0)
    near_removable = np.zeros(len(on_cyl), dtype=bool)
    for pl in ft.truth.planes:
        if pl.kind in REMOVABLE:
            a, b, c, d = (float(x) for x in pl.coeffs)
            nrm = max(float(np.sqrt(a * a + b * b + c * c)), 1e-12)
            near_removable |= np.abs(
                p[on_cyl].astype(np.float64) @ np.array([a, b, c]) + d) / nrm <= float(
                params["plane_margin"]
            )
    removable = {k: sorted_unique(cells[pi == k]) for k, kind in kinds.items() if kind in REMOVABLE}
    walls = {k: sorted_unique(cells[pi == k]) for k, kind in kinds.items() if kind == "wall"}
    cyl_cells, cyl_of = cells[on_cyl[~near_removable]], ci[on_cyl[~near_removable]]
    cyls = {j: sorted_unique(cyl_cells[cyl_of == j]) for j in range(len(ft.truth.cylinders))}
    mc = int(params["min_cells"])
    return FrameTruthCells(
        {k: v for k, v in removable.items() if len(v) >= mc},
        {k: v for k, v in cyls.items() if len(v) >= mc},
        {k: v for k, v in walls.items() if len(v) >= mc},
        kinds,
    )


@dataclass
class FrameOutcome:
    """One frame judged on one published topic."""

    index: int
    passed: bool
    removed: float | None = None  # share of removable-plane cells emptied of that plane
    kept: float | None = None  # share of cylinder cells still holding that cylinder
    wall_kept: float | None = None
    points: int = 0
    why: str = ""
    per_plane: dict[str, float] = field(default_factory=dict)
    nan_dropped: int = 0

    def row(self) -> dict[str, Any]:
        out: dict[str, Any] = {"frame": self.index, "passed": self.passed, "points": self.points}
        for k in ("removed", "kept", "wall_kept"):
            v = getattr(self, k)
            if v is not None:
                out[k] = round(v, 4)
        if self.per_plane:
            out["removed_by_plane"] = {k: round(v, 4) for k, v in self.per_plane.items()}
        if self.nan_dropped:
            out["nan_points_ignored"] = self.nan_dropped
        if self.why:
            out["why"] = self.why
        return out


def _last_cloud(fr: FrameRun, topic: str) -> PublishedCloud | None:
    clouds = [c for c in fr.clouds_on(topic) if c.cloud is not None]
    return clouds[-1] if clouds else None


def _published(
    ft: FrameTruth, pc: PublishedCloud, params: dict[str, Any]
) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray]:
    """A published cloud's finite rows: how many, NaN rows dropped, their labels and cells.

    Rows that are exact copies of input rows take the input's labels (the parsed cache's)
    and cells (the same bits give the same cells); only the others are labelled here. A
    cloud that is the box's rows themselves reuses the box's labels and cells whole.

    Returns:
        ``(points, nan_dropped, plane_index, cylinder_index, cells)``.
    """
    assert ft.truth is not None and pc.cloud is not None
    tols = (params["plane_tol"], params["cylinder_tol"], params["noise_per_z2"])
    raw = np.asarray(pc.cloud.xyz).reshape(-1, 3)
    fin = cloud_finite(pc)
    n, dropped = int(np.count_nonzero(fin)), int(len(fin) - np.count_nonzero(fin))
    if n == 0:
        return 0, dropped, np.zeros(0, np.int16), np.zeros(0, np.int16), np.zeros(0, np.int64)
    if raw.dtype != np.float32 or not _cached_labels(ft, params):
        xyz = take_rows(raw, fin).astype(np.float64)
        pi, ci = label_points(xyz, ft.truth, *tols)
        return n, dropped, pi, ci, _cells(xyz, float(params["grid"]))
    box = input_box(ft, *box_of(params))
    match = input_match(ft, pc, box)
    if _is_rows(match.index, box.rows):
        pi, ci = _box_labels(ft, params)
        return n, dropped, pi, ci, _box_cells(ft, params)
    xyz = take_rows(raw, fin)
    pcells = _cells(xyz, float(params["grid"]))
    found = match.found
    pi = np.asarray(ft.plane_index)[np.where(found, match.index, 0)]
    ci = np.asarray(ft.cylinder_index)[np.where(found, match.index, 0)]
    if not found.all():
        rest = ~found
        pi[rest], ci[rest] = label_points(xyz[rest], ft.truth, *tols)
    return n, dropped, pi, ci, pcells


def _is_rows(index: np.ndarray, rows: np.ndarray) -> bool:
    """Whether matched cloud indices are exactly ``rows``, in order."""
    return len(index) == len(rows) and bool(np.array_equal(index, rows))


def _box_copy(ft: FrameTruth, pc: PublishedCloud, params: dict[str, Any]) -> bool:
    """Whether the cloud is the box's own input rows, bit for bit and in order."""
    match = known_match(ft, pc)
    return match is not None and _is_rows(match.index, input_box(ft, *box_of(params)).rows)


def _measure(out: FrameOutcome, cells: FrameTruthCells, pi: np.ndarray, ci: np.ndarray,
             pcells: np.ndarray, params: dict[str, Any]) -> None:
    """Fill ``out``'s shares: truth plane cells emptied, cylinder and wall cells still held."""
    k, kw = int(params["kept_neighbourhood"]), int(params["wall_neighbourhood"])
    if cells.removable:
        total = left = 0
        for p, tc in cells.removable.items():
            still = held(tc, pcells[pi == p])
            total += len(tc)
            left += int(still.sum())
            out.per_plane[f"{cells.kinds[p]}#{p}"] = 1.0 - float(still.mean())
        out.removed = 1.0 - left / total
    if cells.cylinders:
        out.kept = _kept_share(cells.cylinders, ci, pcells, k)
    if cells.walls:
        out.wall_kept = _kept_share(cells.walls, pi, pcells, kw)


def _kept_share(truth: dict[int, np.ndarray], labels: np.ndarray, pcells: np.ndarray,
                k: int) -> float:
    """Share of the truth cells still holding their surface's points (within ``k`` cells)."""
    total = kept = 0
    for key, tc in truth.items():
        kept += int(held(tc, _dilate(sorted_unique(pcells[labels == key]), k)).sum())
        total += len(tc)
    return kept / total


def judge_frame(
    ft: FrameTruth,
    fr: FrameRun | None,
    err: str | None,
    topic: str,
    cells: FrameTruthCells,
    params: dict[str, Any],
) -> FrameOutcome:
    """Judge one frame's cloud on ``topic`` against the truth cells.

    A frame that raised after publishing still published: its cloud is judged (as the
    cylinder matching does), so an exception costs only what it kept from being published.
    """
    pc = _last_cloud(fr, topic) if fr is not None else None
    if err is not None and pc is None:
        return FrameOutcome(ft.index, False, why=err)
    assert fr is not None and ft.truth is not None
    if pc is None:
        bad = [c for c in fr.clouds_on(topic) if c.cloud is None]
        why = (
            f"the cloud on {topic} could not be decoded ({bad[-1].problem})"
            if bad
            else f"nothing was published on {topic}"
        )
        return FrameOutcome(ft.index, False, why=why)
    n, dropped, pi, ci, pcells = _published(ft, pc, params)
    out = FrameOutcome(ft.index, True, points=n, nan_dropped=dropped)
    if _box_copy(ft, pc, params):
        # The box's own points: every truth cell was made from them, so each still holds
        # its surface (what the set tests find, without making them).
        if cells.removable:
            out.per_plane = {f"{cells.kinds[p]}#{p}": 0.0 for p in cells.removable}
            out.removed = 0.0
        out.kept = 1.0 if cells.cylinders else None
        out.wall_kept = 1.0 if cells.walls else None
    else:
        _measure(out, cells, pi, ci, pcells, params)
    v = frame_verdict(out, params)
    out.passed = v.passed
    out.why = "; ".join(frame_reasons(out, v, err))
    return out


@dataclass
class FrameVerdict:
    """One frame's shares against the rubric's fractions (a share not measured passes)."""

    removed_ok: bool
    wall_ok: bool
    kept_ok: bool
    removed_fraction: float
    kept_fraction: float
    wall_kept_fraction: float

    @property
    def passed(self) -> bool:
        return self.removed_ok and self.wall_ok and self.kept_ok


def frame_verdict(out: FrameOutcome, params: dict[str, Any]) -> FrameVerdict:
    """Judge a frame's measured shares against ``removed_fraction``, ``kept_fraction`` and
    ``wall_kept_fraction``.

    Args:
        out: The frame's shares.
        params: The rubric's fractions.

    Returns:
        Which of the three held.
    """
    rf, kf, wf = (
        float(params["removed_fraction"]),
        float(params["kept_fraction"]),
        float(params["wall_kept_fraction"]),
    )
    return FrameVerdict(
        out.removed is None or out.removed >= rf,
        out.wall_kept is None or out.wall_kept >= wf,
        not (out.kept is not None and out.kept < kf),
        rf,
        kf,
        wf,
    )


def frame_reasons(out: FrameOutcome, v: FrameVerdict, err: str | None) -> list[str]:
    """Why a frame failed, in plain words.

    Args:
        out: The frame's shares.
        v: Which of them held.
        err: The error the node raised on the frame after publishing, if any.

    Returns:
        The reasons; none when the frame passed.
    """
    reasons = []
    rf, kf, wf = v.removed_fraction, v.kept_fraction, v.wall_kept_fraction
    if not v.wall_ok and not v.removed_ok:
        reasons.append(
            f"removed the wall instead of the floor (wall {out.wall_kept:.0%} kept, need {wf:.0%}; "
            f"floor/ceiling/table only {out.removed:.0%} removed, need {rf:.0%})"
        )
    else:
        if not v.removed_ok:
            reasons.append(
                "floor/ceiling/table only "
                + f"{out.removed:.0%} removed (need {rf:.0%}: "
                + ", ".join(f"{n} {share:.0%}" for n, share in out.per_plane.items())
                + ")"
            )
        if not v.wall_ok:
            reasons.append(
                f"removed the wall as well (wall {out.wall_kept:.0%} kept, need {wf:.0%})"
            )
    if not v.kept_ok:
        reasons.append(f"cylinders only {out.kept:.0%} kept (need {kf:.0%})")
    if reasons and err is not None:
        reasons.append(f"after publishing this cloud {err.removeprefix('the node ')}")
    return reasons


def _rank(topic: str, outcomes: list[FrameOutcome]) -> tuple[int, int, str]:
    """Most frames passed first, then fewer points (the later stage), then the name."""
    return (-sum(o.passed for o in outcomes), sum(o.points for o in outcomes), topic)


def _topics(frames: list[FrameRun | None]) -> list[str]:
    return sorted({c.topic for fr in frames if fr is not None for c in fr.clouds})


# A topic named as the cloud after plane removal. When one is published it is the one judged:
# a later stage (the cylinder candidates) passes trivially even when a table was left in.
# Kept narrow on purpose: "stage1" may be the voxel stage, "plane_removed" may be the removed
# plane itself; only names that say the planes are gone count.
_AFTER_PLANES = re.compile(
    r"(no|without|minus)[_-]?(planes?|floors?|ground)|non[_-]?planar", re.IGNORECASE
)


def plane_stage_topics(topics: list[str]) -> list[str]:
    """The topics to choose the plane-removal cloud from: those named as that stage, if any."""
    named = [t for t in topics if _AFTER_PLANES.search(t.rsplit("/", 1)[-1])]
    return named or topics


def _probe_summary(
    ctx: CheckContext, params: dict[str, Any]
) -> tuple[str, dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
    """Read the find_plane_ransac probe (evidence only)."""
    pr = pick_probe(ctx.run.probes, PROBE_NAME)
    if pr is None:
        return "", {}, [], []
    if not pr.ok:
        why = pr.error.short() if pr.error else (pr.note or "the call failed")
        return (
            f"Called directly on a synthetic floor with a wall, {pr.method or 'find_plane_ransac'} failed: {why}.",
            {"ok": False, "error": why},
            [],
            [],
        )
    pts, floor = plane_probe_input(probe_seed(ctx, params))
    reading = read_plane_return(pr.value, pts, floor)
    det = reading.against(np.array([0.0, 1.0, 0.0]), -_FLOOR_Y, floor)
    det["method"] = pr.method
    interp = [
        {"item": f"{pr.method} return value", "read_as": reading.convention, "notes": reading.notes}
    ]
    review = []
    if not reading.readable:
        review.append(
            {"item": f"{pr.method} return value", "why": f"could not be read: {reading.convention}"}
        )
        return (
            f"{pr.method} returned a value the grader could not read ({reading.convention}); a TA will look.",
            det,
            interp,
            review,
        )
    if reading.found is False:
        return (
            f"Called directly on a synthetic floor at y = 0.30 with a wall, {pr.method} returned {reading.convention}: no plane.",
            det,
            interp,
            review,
        )
    text = f"Called directly on a synthetic floor at y = 0.30 with a wall, {pr.method} returned {reading.convention}"
    if "angle_error_deg" in det:
        text += f"; the plane it found is {det['angle_error_deg']:.1f}° from the floor's"
        if "d_error" in det:
            text += f" and {det['d_error'] * 100:.1f} cm from it"
    return text + " (information only: the score comes from the recordings).", det, interp, review


@dataclass
class RecordingOutcomes:
    """One recording's frames judged on the topic read (the cloud after plane removal)."""

    name: str
    topic: str | None  # None: no PointCloud2 was published
    outcomes: list[FrameOutcome]
    topics: dict[str, int] = field(default_factory=dict)  # every topic -> its frames passed
    skipped: int = 0  # frames without truth
    ran: bool = True  # the node was run on the recording


def judge_recording(rt: RecordingTruth, rec: RecordingRun | None,
                    params: dict[str, Any]) -> RecordingOutcomes:
    """Judge every truth frame of one recording on each published topic; read the best.

    Args:
        rt: The recording's truth.
        rec: The node's run on it, if any.
        params: :data:`DEFAULTS` with the rubric's parameters over them.

    Returns:
        The outcomes on the topic named as the cloud after plane removal, else on the topic
        that passes the most frames (ties: fewer points).
    """
    pairs = [(ft, fr) for ft, fr in pair_frames(rec, rt) if ft.truth is not None]
    cells = [truth_cells(ft, params) for ft, _ in pairs]
    errs = [frame_error(fr, rec) for _, fr in pairs]
    topics = _topics([fr for _, fr in pairs])
    results: dict[str, list[FrameOutcome]] = {}
    for t in topics:
        results[t] = [
            judge_frame(ft, fr, e, t, c, params)
            for (ft, fr), e, c in zip(pairs, errs, cells, strict=True)
        ]
    best: str | None = None
    if topics:
        best = min(plane_stage_topics(topics), key=lambda t: _rank(t, results[t]))
        outcomes = results[best]
    else:
        outcomes = [
            FrameOutcome(ft.index, False, why=e or "no point cloud was published")
            for (ft, _), e in zip(pairs, errs, strict=True)
        ]
    return RecordingOutcomes(
        rt.name,
        best,
        outcomes,
        {t: sum(o.passed for o in results[t]) for t in topics},
        len(rt.frames) - len(pairs),
        rec is not None,
    )


@dataclass
class PlaneMeasurement:
    """What plane_removal measured: each graded recording's frames on the topic read."""

    probe: ProbeSummary
    problem: str = ""  # why the node never ran; nothing else is measured then
    recordings: list[RecordingOutcomes] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def passed(self) -> int:
        return sum(o.passed for r in self.recordings for o in r.outcomes)

    @property
    def frames(self) -> int:
        return sum(len(r.outcomes) for r in self.recordings)

    @property
    def nan_dropped(self) -> int:
        return sum(o.nan_dropped for r in self.recordings for o in r.outcomes)


def measure_planes(ctx: CheckContext, params: dict[str, Any]) -> PlaneMeasurement:
    """Judge every graded frame's published cloud against its truth cells.

    Args:
        ctx: The run and the truth.
        params: :data:`DEFAULTS` with the rubric's parameters over them.

    Returns:
        The measurement; only the probe and ``problem`` when the node never ran.
    """
    probe = ProbeSummary(*_probe_summary(ctx, params))
    problem = run_problem(ctx.run)
    if problem:
        return PlaneMeasurement(probe, problem)
    recs, notes = graded_recordings(ctx.truths)
    judged = [judge_recording(rt, ctx.run.recordings.get(rt.name), params) for rt in recs]
    return PlaneMeasurement(probe, recordings=judged, notes=notes)


@dataclass
class PlaneVerdict(Verdict):
    """plane_removal's verdict."""

    judged: bool  # the node ran and some graded frame had truth


def plane_verdict(m: PlaneMeasurement, params: dict[str, Any]) -> PlaneVerdict:
    """Score the measurement: ``points`` in proportion to the frames that pass.

    Args:
        m: The measurement.
        params: ``points``.

    Returns:
        The verdict; score 0 when there was nothing to judge.
    """
    max_score = float(params.get("points", 3.0))
    if m.problem or m.frames == 0:
        return PlaneVerdict(0.0, max_score, False)
    return PlaneVerdict(round(max_score * m.passed / m.frames, 4), max_score, True)


def _measured_words(params: dict[str, Any]) -> str:
    rf, kf = float(params["removed_fraction"]), float(params["kept_fraction"])
    lo, hi = box_of(params)
    return (
        f"Measured on every frame, on a {params['grid'] * 100:.0f} cm grid inside the box "
        f"{lo.tolist()}..{hi.tolist()}: of the cells holding floor, ceiling or table points in the input, "
        f"the share left with none of that plane's points in your published cloud (need at least {rf:.0%}), "
        f"and of the cells holding cylinder points, the share still holding them (need at least {kf:.0%}); "
        f"where a wall is in view at least {float(params['wall_kept_fraction']):.0%} of it must be kept. "
        "Points are in proportion to the frames that pass."
    )


def _topic_words(r: RecordingOutcomes) -> str:
    if r.topic is None:
        return f"{r.name}: your node published no PointCloud2 at all"
    others = [f"{t} {n}" for t, n in r.topics.items() if t != r.topic]
    return (
        f"{r.name}: read {r.topic} ({sum(o.passed for o in r.outcomes)}/{len(r.outcomes)} frames pass"
        + ("; other topics: " + ", ".join(others) if len(r.topics) > 1 else "")
        + ")"
    )


def plane_words(m: PlaneMeasurement, v: PlaneVerdict, params: dict[str, Any]) -> Words:
    """Write plane_removal's output, review and interpretation entries.

    Args:
        m: Every graded frame, judged on the topic read.
        v: The score from the frames that pass.
        params: The grid, the box and the fractions the output states.

    Returns:
        The output, the review entries and how the topic read was chosen.
    """
    measured = _measured_words(params)
    if m.problem:
        return never_ran(m.problem, measured, m.probe)
    interp, review = list(m.probe.interpretations), list(m.probe.review)
    notes = list(m.notes)
    for r in m.recordings:
        if r.skipped:
            notes.append(f"{r.name}: {r.skipped} frame(s) without truth skipped.")
        if not r.ran:
            notes.append(f"{r.name}: the node was never run on this recording.")
    interp.append(
        {
            "item": "which published cloud is the cloud after plane removal",
            "read_as": "per recording, the PointCloud2 topic named as the cloud after plane removal "
            "(e.g. stage1_no_planes) when there is one, else the topic that passes the most frames "
            "(ties: fewer points)",
        }
    )
    if not v.judged:
        review.append({"item": "plane_removal", "why": "no graded frame had truth"})
        text = " ".join(
            [measured, *notes, "No frame with truth to judge: score 0 (a TA will look)."]
        )
        return Words(text, review, interp)
    lines = [
        measured,
        "Topics read: " + "; ".join(_topic_words(r) for r in m.recordings) + ".",
        f"{m.passed} of {m.frames} frames pass: {v.score:g} of {v.max_score:g} points.",
    ]
    failed = [f"{r.name} frame {o.index}: {o.why}" for r in m.recordings for o in r.outcomes
              if not o.passed]
    if failed:
        lines.append("Frames that failed: " + first_few(failed, 12) + ".")
    if m.nan_dropped:
        lines.append(f"{m.nan_dropped} NaN/infinite published points were ignored.")
    lines.extend(notes)
    if m.probe.text:
        lines.append(m.probe.text)
    return Words("\n".join(lines), review, interp)


def plane_details(m: PlaneMeasurement) -> dict[str, Any]:
    """The report's evidence: each recording's topic and frame rows, the probe, the counts.

    Args:
        m: The measurement.

    Returns:
        JSON-able details; only the probe's when the node never ran.
    """
    if m.problem:
        return {"probe": m.probe.details}
    per_rec = {
        r.name: {"topic": r.topic, "frames": [o.row() for o in r.outcomes], "topics": r.topics}
        for r in m.recordings
    }
    return {
        "recordings": per_rec,
        "probe": m.probe.details,
        "passed_frames": m.passed,
        "frames": m.frames,
    }


@register("plane_removal")
def plane_removal(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """Score floor/ceiling/table removal with cylinders (and walls) kept, frame by frame.

    Args:
        ctx: The run and the truth.
        params: ``removed_fraction``, ``kept_fraction``, ``grid``, ``wall_kept_fraction``,
            ``box_min``/``box_max``, ``points`` (see :data:`DEFAULTS`).

    Returns:
        The result: points in proportion to the frames that pass.
    """
    params = {**DEFAULTS, **(params or {})}
    m = measure_planes(ctx, params)
    v = plane_verdict(m, params)
    return scored("plane_removal", CATEGORY, NAME, v, plane_words(m, v, params),
                  plane_details(m))
