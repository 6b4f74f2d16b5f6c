"""Pictures of a graded run's frames, built from the parent's evidence, truth and check results.

Only public results are read: the input cloud and its truth labels (``FrameTruth``), what the
node published (``FrameRun``) and each check's per-frame details in ``results.json``; never a
check's internal data, so the checks can change inside without the pictures noticing.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grader.checks.common import latest_cloud
from grader.checks.matching import CYLINDER, active_markers, read_label
from grader.checks.planes import plane_stage_topics
from grader.evidence import FrameRun, RunEvidence
from grader.geometry import cell_keys, in_sorted, sorted_unique
from grader.ledger import Ledger, frame_costs
from grader.pictures.camera import Camera, fit_camera
from grader.pictures.encode import data_uri, jpeg
from grader.pictures.overlay import Dots, Outline, Overlay, Tint, colour_of, draw
from grader.pictures.view import NO_DEPTH, View
from grader.recordings.decoded import FrameTruth, RecordingTruth

MAX_CELLS = 4_000_000  # a dense occupancy array of the box's cells up to this size (4 MB)
GRID = 0.04  # cell size for "is this truth point still in the student's stage": the check's grid
REMOVABLE = ("floor", "ceiling", "table")
# Tints: washed white = removed as a plane; orange = a wall removed; amber = a plane left in.
REMOVED, WALL_REMOVED, LEFT_IN = (255, 255, 255), (255, 110, 0), (255, 200, 0)
CANDIDATE = (0, 255, 255)
# Every tint and the holes' dimming share one alpha: the picture is then blended in one pass.
ALPHA = 1.0 - NO_DEPTH
PLANE_TINTS = {"floor": (90, 140, 255), "ceiling": (180, 120, 255), "table": (255, 170, 60),
               "wall": (150, 150, 150)}
_CANDIDATES = re.compile(r"cand|clust|cylinder|stage3", re.IGNORECASE)
WIDE, THUMB = 640, 320  # picture widths: a frame that lost points, and a thumbnail


@dataclass
class FramePicture:
    """One encoded picture with what it shows."""

    recording: str
    frame: int
    uri: str
    width: int
    height: int
    nbytes: int
    lost: float = 0.0  # points this frame cost: its share of each check's loss (the ledger's)
    why: list[str] = field(default_factory=list)  # one line per check it cost points in
    note: str = ""
    costs: list[dict[str, Any]] = field(default_factory=list)  # the ledger's rows, per check
    half: list[str] = field(default_factory=list)  # the part-credit markers, how far off

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able view for templates and ``report-data.json``."""
        return {"recording": self.recording, "frame": self.frame, "uri": self.uri,
                "width": self.width, "height": self.height, "bytes": self.nbytes,
                "lost": round(self.lost, 3), "why": list(self.why), "note": self.note,
                "costs": list(self.costs), "half": list(self.half),
                "anchor": anchor(self.recording, self.frame)}


def anchor(recording: str, frame: int) -> str:
    """The page anchor of a frame's picture."""
    return "frame-" + re.sub(r"[^A-Za-z0-9_-]", "-", recording) + f"-{frame}"


def encode(ft: FrameTruth, overlay: Overlay, cam: Camera | None = None,
           max_width: int = WIDE) -> tuple[str, int, int, int]:
    """Draw and encode a frame.

    Args:
        ft: The input frame.
        overlay: What to draw.
        cam: The recording's camera (fitted once); fitted from this frame when None.
        max_width: Width limit.

    Returns:
        ``(data_uri, width, height, nbytes)``.

    An overlay with a view (made by :func:`graded_overlay` or :func:`truth_overlay`) is drawn
    on it, the points already sampled; ``cam`` and ``max_width`` then only apply without one.
    """
    view = overlay.view
    if view is None or view.cloud is not ft.cloud:
        view = View.of(ft.cloud, cam or fit_camera(ft.cloud), max_width)
        if overlay.tints:
            raise ValueError("the overlay's tints were made on another frame")
    if not view.cam.organized and not overlay.note:
        overlay.note = "not an organized cloud: drawn through a camera fitted to its points"
    pic = draw(view, overlay)
    data = jpeg(pic)
    return data_uri(data), pic.width, pic.height, len(data)


# -- the truth alone (grader truth review) --------------------------------------------------------


def truth_overlay(ft: FrameTruth, flags: list[str] | None = None, cam: Camera | None = None,
                  max_width: int = WIDE) -> Overlay:
    """The truth drawn on its frame: planes tinted by kind, cylinders outlined and labelled.

    Args:
        ft: A frame with truth and point labels.
        flags: The review's doubts about this frame, shown in the bottom line.
        cam: The recording's camera (fitted from this frame when None).
        max_width: The picture's width (only its pixels are tinted).

    Returns:
        The overlay.
    """
    view = View.of(ft.cloud, fit_camera(ft.cloud) if cam is None else cam, max_width)
    ov = Overlay(view=view, reason="; ".join(flags or []))
    if ft.truth is None:
        ov.note = "no truth for this frame"
        return ov
    if ft.plane_index is not None:
        lab = view.take(ft.plane_index)
        for k, pl in enumerate(ft.truth.planes):
            ov.tints.append(Tint(lab == k, PLANE_TINTS.get(pl.kind, (150, 150, 150)), ALPHA))
    for cy in ft.truth.cylinders:
        ov.outlines.append(Outline(tuple(cy.center), tuple(cy.axis), cy.radius, cy.height,
                                   colour_of(cy.color),
                                   f"{cy.color} r{cy.radius * 100:.1f}cm {cy.visible_points}pt"))
    return ov


# -- a graded frame -------------------------------------------------------------------------------


def _stage_topic(evidence: RunEvidence, rec: str, details: dict[str, Any]) -> str | None:
    info = ((details.get("plane_removal") or {}).get("recordings") or {}).get(rec) or {}
    if info.get("topic"):
        return str(info["topic"])
    topics = sorted({c.topic for fr in evidence.recordings[rec].frames for c in fr.clouds})
    named = plane_stage_topics(topics)
    return named[0] if named and named != topics else None


def _candidate_topic(evidence: RunEvidence, rec: str, plane_topic: str | None) -> str | None:
    topics = sorted({c.topic for fr in evidence.recordings[rec].frames for c in fr.clouds})
    named = [t for t in topics if t != plane_topic and _CANDIDATES.search(t.rsplit("/", 1)[-1])]
    return named[0] if named else None


def _box(details: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    b = (details.get("box_filter") or {}).get("box") or {}
    if b.get("min") and b.get("max"):
        return np.asarray(b["min"], float), np.asarray(b["max"], float)
    return np.array([-1.0, -0.6, 0.2]), np.array([1.0, 0.6, 2.0])


def graded_overlay(ft: FrameTruth, fr: FrameRun | None, cam: Camera, *, plane_topic: str | None,
                   candidate_topic: str | None, box: tuple[np.ndarray, np.ndarray],
                   cylinders: dict[str, Any] | None, why: list[str], max_width: int = WIDE
                   ) -> Overlay:
    """A graded frame: what the node removed and kept, the truth and the node's markers.

    Args:
        ft: The input frame with truth.
        fr: The node's run of it (None when it never got there).
        cam: The recording's camera.
        plane_topic: The student's plane-removed stage (the plane check's choice).
        candidate_topic: The student's cylinder-candidates stage, if published.
        box: The box the truth is judged in.
        cylinders: This frame's row of the cylinder check's details (misses marked).
        why: Lines saying what this frame cost.
        max_width: The picture's width (the removal test runs on its pixels only).

    Returns:
        The overlay.
    """
    view = View.of(ft.cloud, cam, max_width)
    ov = Overlay(view=view, reason=why[0] if why else "")
    truth = ft.truth
    stage = latest_cloud(fr, plane_topic) if fr is not None and plane_topic else None
    if truth is not None and ft.plane_index is not None and stage is not None:
        lab = view.take(ft.plane_index)
        # Only the picture's points on a true plane inside the box are tested and tinted.
        sel = np.flatnonzero(_in_box(view.cols, box) & (lab >= 0))
        present = _occupied_cols(stage.cloud.xyz, [c[sel] for c in view.cols], box)
        on = lab[sel]
        removable = np.zeros(len(sel), bool)
        for k, pl in enumerate(truth.planes):
            if pl.kind in REMOVABLE:
                removable |= on == k  # a few planes: comparisons beat a gather by int16
        for which, rgb in ((removable & ~present, REMOVED), (~removable & ~present, WALL_REMOVED),
                           (removable & present, LEFT_IN)):
            ov.tints.append(Tint(sel[which], rgb, ALPHA))
    cand = latest_cloud(fr, candidate_topic) if fr is not None and candidate_topic else None
    if cand is not None:
        # Thinned before the finite test: a dense stage costs no more than 20k points.
        pts = np.asarray(cand.cloud.xyz).reshape(-1, 3)
        ov.dots.append(Dots(_finite(pts[:: max(1, len(pts) // 20000)]), CANDIDATE))
    misses = set((cylinders or {}).get("misses") or [])
    if truth is not None:
        for i, cy in enumerate(truth.cylinders):
            label = cy.color + (" missed" if i in misses else "")
            ov.outlines.append(Outline(tuple(cy.center), tuple(cy.axis), cy.radius, cy.height,
                                       colour_of(cy.color), label, 3 if i in misses else 2))
    if fr is not None:
        standing = active_markers(fr.markers)
        texts = [m for m in standing if m.type == 9]  # TEXT_VIEW_FACING
        partial = _partial_rows(cylinders)
        for m in standing:
            if m.type != CYLINDER:
                continue
            label = read_label(m, texts)[0]
            rgb = tuple(int(max(0.0, min(1.0, float(c))) * 255) for c in m.color[:3])
            row = _row_of(m, partial)
            o = Outline(tuple(m.position), _marker_axis(m.orientation),
                        abs(float(m.scale[0])) / 2, abs(float(m.scale[2])), rgb,
                        f"you: {label or '?'}", 1, fill=True)
            if row is not None:
                note = half_note(row)
                o.partial, o.label = True, f"you: {label or '?'}, {short_note(row)}"
                ov.half_notes.append(f"your {label or '?'} marker at {_xz(row)}: {note}")
                t = row.get("matched_to")
                if truth is not None and isinstance(t, int) and 0 <= t < len(truth.cylinders):
                    # The line runs level, at the marker's height, to the true axis.
                    cy = truth.cylinders[t]
                    o.link = (float(cy.center[0]), float(m.position[1]), float(cy.center[2]))
            ov.outlines.append(o)
    return ov


def half_note(row: dict[str, Any]) -> str:
    """How a part-credit match is off: ``half credit: centre 5.4 cm off (5.2 cm toward the
    camera), radius +0.3 cm``."""
    w = float(row.get("weight") or 0.0)
    credit = "half credit" if w == 0.5 else f"credit {w:g}"
    try:
        text = f"{credit}: centre {float(row['center_err']) * 100:.1f} cm off"
        toward = float(row.get("toward_camera") or 0.0)
        if abs(toward) >= 0.005:
            text += f" ({toward * 100:.1f} cm toward the camera)"
        return text + f", radius {_signed_cm(float(row['radius_err']))} cm"
    except (KeyError, TypeError, ValueError):
        return credit


def _signed_cm(metres: float) -> str:
    # +0.0, never -0.0: a radius off by less than half a millimetre is not off either way.
    cm = round(metres * 100, 1)
    return f"{cm:+.1f}" if cm else "+0.0"


def short_note(row: dict[str, Any]) -> str:
    """The picture's label of a part-credit match: ``half, 5.5 cm off``."""
    w = float(row.get("weight") or 0.0)
    try:
        off = f", {float(row['center_err']) * 100:.1f} cm off"
    except (KeyError, TypeError, ValueError):
        off = ""
    return ("half" if w == 0.5 else f"credit {w:g}") + off


def _partial_rows(cylinders: dict[str, Any] | None) -> list[dict[str, Any]]:
    """The frame's detections matched for less than full credit (more than none)."""
    out = []
    for d in (cylinders or {}).get("detections") or []:
        w = d.get("weight") if isinstance(d, dict) else None
        if d.get("matched_to") is not None and isinstance(w, (int, float)) and 0 < w < 1:
            out.append(d)
    return out


def _row_of(m: Any, rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The detection row of a marker: same ns, id and place (x, z rounded as the row is)."""
    for d in rows:
        try:
            same = (d.get("ns") == m.ns and d.get("id") == m.id
                    and abs(float(d["x"]) - float(m.position[0])) < 1e-3
                    and abs(float(d["z"]) - float(m.position[2])) < 1e-3)
        except (KeyError, TypeError, ValueError):
            continue
        if same:
            return d
    return None


def _xz(c: dict[str, Any]) -> str:
    try:
        return f"x {float(c.get('x')):.2f}, z {float(c.get('z')):.2f}"
    except (TypeError, ValueError):
        return "an unknown place"


def _in_box(cols: np.ndarray, box: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Which of the (3, P) points lie inside the box (NaN never does)."""
    lo, hi = (np.asarray(b, np.float32) for b in box)
    keep = np.ones(cols.shape[1], bool)
    with np.errstate(invalid="ignore"):
        for i in range(3):
            keep &= cols[i] >= lo[i]
            keep &= cols[i] <= hi[i]
    return keep


def _occupied(stage_xyz: np.ndarray, xyz: np.ndarray, box: tuple[np.ndarray, np.ndarray]
              ) -> np.ndarray:
    """Whether each point's GRID cell holds a point of the student's stage (the check's cells).

    Args:
        stage_xyz: The student's stage cloud.
        xyz: (N, 3) points inside ``box``.
        box: ``(low corner, high corner)``.

    Returns:
        One flag per point.
    """
    p = np.asarray(xyz, np.float32).reshape(-1, 3)
    return _occupied_cols(stage_xyz, [p[:, i] for i in range(3)], box)


def _occupied_cols(stage_xyz: np.ndarray, cols: list[np.ndarray],
                   box: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """:func:`_occupied` of points given as their x, y and z columns.

    The box bounds the cells, so a dense occupancy array replaces hashing and searching.
    """
    inv = np.float32(1.0 / GRID)
    base = np.floor(np.asarray(box[0], np.float32) * inv).astype(np.int64)
    size = np.maximum(np.floor(np.asarray(box[1], np.float32) * inv).astype(np.int64) - base + 1, 1)
    if float(np.prod(size.astype(np.float64))) > MAX_CELLS:
        # A box read off odd code: hash instead.
        return _occupied_sparse(stage_xyz, np.stack(cols, axis=1), inv)
    occ = np.zeros(int(np.prod(size)), bool)
    stage = np.asarray(stage_xyz, np.float32).reshape(-1, 3)
    # A stage of 300k points (a node that never voxelized) costs ms, not tens of them: the
    # cells are worked out column by column in place, the box test on the way.
    flat, ok = _cells([stage[:, i] for i in range(3)], inv, base, size, test=True)
    occ[flat[ok].astype(np.int32)] = True
    # The points are inside the box, so their cells are in the array (floor is monotonic).
    flat, _ = _cells(cols, inv, base, size, test=False)
    return occ[flat.astype(np.int32)]


def _cells(cols: list[np.ndarray], inv: np.float32, base: np.ndarray, size: np.ndarray, *,
           test: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """Flat cell numbers in the box's dense array, and (``test``) which points are in it.

    Cell numbers stay below MAX_CELLS < 2**24, so float32 holds them exactly; NaN and points
    outside the box fail the test (their numbers are then meaningless).
    """
    flat = None
    ok = np.ones(len(cols[0]), bool) if test else None
    with np.errstate(invalid="ignore", over="ignore"):
        for i, c in enumerate(cols):
            q = np.multiply(np.asarray(c, np.float32), inv)
            np.floor(q, out=q)
            q -= np.float32(base[i])
            if ok is not None:
                ok &= q >= 0
                ok &= q < np.float32(size[i])
            if flat is None:
                flat = q
            else:
                flat *= np.float32(size[i])
                flat += q
    return flat, ok


def _occupied_sparse(stage_xyz: np.ndarray, xyz: np.ndarray, inv: np.float32) -> np.ndarray:
    kept = sorted_unique(cell_keys(np.floor(_finite(stage_xyz) * inv)))
    return in_sorted(kept, cell_keys(np.floor(xyz * inv)))


def _finite(xyz: np.ndarray) -> np.ndarray:
    p = np.asarray(xyz).reshape(-1, 3)
    # The sum of a row is finite when all three are (an overflow past 3e38 counts as not):
    # three column adds beat the (N, 3) all(axis=1), and a clean cloud is not copied.
    with np.errstate(invalid="ignore", over="ignore"):
        ok = np.isfinite(p[:, 0] + p[:, 1] + p[:, 2])
    return p if ok.all() else p[ok]


def _marker_axis(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    # A CYLINDER marker stands along its local z: the quaternion's rotation of (0, 0, 1).
    x, y, z, w = (float(v) for v in q)
    n = (x * x + y * y + z * z + w * w) ** 0.5
    if not n or n != n:
        return (0.0, 0.0, 1.0)
    x, y, z, w = x / n, y / n, z / n, w / n
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


# -- every graded frame, those that cost points first ----------------------------------------


def run_pictures(results: dict[str, Any], evidence: RunEvidence | None,
                 truths: dict[str, RecordingTruth], *, timing: str | None = None,
                 wide: int = WIDE, thumb: int = THUMB, ledger: Ledger | None = None
                 ) -> dict[str, list[dict[str, Any]]]:
    """Every graded frame pictured: those that cost points (costliest first), then the rest.

    Args:
        results: The results document (its checks' details say what each frame cost).
        evidence: The student's run.
        truths: The graded recordings.
        timing: The timing run's name (not pictured: it has no truth).
        wide: Width of a picture of a frame that cost points.
        thumb: Width of the other frames' thumbnails.
        ledger: What each frame cost (:func:`grader.ledger.frame_costs` of ``results`` when
            None): every frame in it is pictured wide, with its cost.

    Returns:
        ``{"lost": [...], "rest": [...]}`` of :meth:`FramePicture.to_dict` rows, ``lost`` in the
        ledger's order.
    """
    out: dict[str, list[dict[str, Any]]] = {"lost": [], "rest": []}
    if evidence is None:
        return out
    ledger = frame_costs(results, truths) if ledger is None else ledger
    order = {(f.recording, f.frame): k for k, f in enumerate(ledger.frames)}
    details = {str((t.get("extra_data") or {}).get("check") or t.get("name")):
               (t.get("extra_data") or {}).get("details") or {}
               for t in results.get("tests") or [] if isinstance(t, dict)}
    box = _box(details)
    cyl_rows = {(rec, int(f["frame"])): f
                for rec, info in ((details.get("cylinder_f1") or {}).get("recordings") or {}).items()
                for f in (info or {}).get("frames") or [] if isinstance(f, dict) and "frame" in f}
    lost_rows, rest_rows = [], []
    for name, rt in truths.items():
        if name == timing or not rt.frames:
            continue
        run = evidence.recordings.get(name)
        if run is None and not any(f.recording == name for f in ledger.frames):
            continue
        # A recording the node never got to is pictured too when its frames cost points.
        by_stamp = {fr.stamp_ns: fr for fr in run.frames} if run is not None else {}
        plane_topic = _stage_topic(evidence, name, details) if run is not None else None
        cand_topic = _candidate_topic(evidence, name, plane_topic) if run is not None else None
        try:
            cam = fit_camera(rt.frames[0].cloud)
        except Exception:  # a picture must never fail a grade
            continue
        for ft in rt.frames:
            if ft.truth is None:
                continue
            fc = ledger.get(name, ft.index)
            lost = fc.lost if fc is not None else 0.0
            why = fc.why() if fc is not None else []
            width = wide if fc is not None else thumb
            ov = graded_overlay(ft, by_stamp.get(ft.stamp_ns), cam, plane_topic=plane_topic,
                                candidate_topic=cand_topic, box=box,
                                cylinders=cyl_rows.get((name, ft.index)), why=why, max_width=width)
            uri, w, h, n = encode(ft, ov, cam, width)
            pic = FramePicture(name, ft.index, uri, w, h, n, lost, why, ov.note,
                               [c.to_dict() for c in fc.costs] if fc is not None else [],
                               ov.half_notes)
            (lost_rows if fc is not None else rest_rows).append(pic)
    lost_rows.sort(key=lambda p: order.get((p.recording, p.frame), len(order)))
    out["lost"] = [p.to_dict() for p in lost_rows]
    out["rest"] = [p.to_dict() for p in rest_rows]
    return out
