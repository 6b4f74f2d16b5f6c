"""Build the report's view from results and evidence, and render it with jinja2."""

from __future__ import annotations

import colorsys
import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from markupsafe import Markup

from grader.errors import GraderError
from grader.geometry import frame_index, input_box
from grader.ledger import Ledger, frame_costs
from grader.report import svg
from grader.report.offset import offset_view
from grader.report.page import env, excerpt, header, num, style, write

REPORT_DATA = "report-data.json"  # the evidence view, kept so a recorded checkoff can re-render
MAX_FRAMES = 30  # rows per recording in per-frame tables
MAX_PLOTS = 12  # top-down plots per recording
PROBE_CHECK = {"box_filter": "box_filter", "downsample": "voxel_grid",
               "find_plane_ransac": "plane_removal", "find_single_cylinder": "cylinder_f1",
               "rgb_to_hsv": "rgb_to_hsv"}


class ReportError(GraderError):
    """The report cannot be written."""


def _tests(results: dict[str, Any]) -> list[dict[str, Any]]:
    return [t for t in results.get("tests", []) or [] if isinstance(t, dict)]


def _check_id(t: dict[str, Any]) -> str:
    ed = t.get("extra_data") or {}
    if ed.get("check"):
        return str(ed["check"])
    tags = t.get("tags") or []
    return str(tags[1]) if len(tags) > 1 else str(t.get("name"))


def _category_of(t: dict[str, Any]) -> str:
    ed = t.get("extra_data") or {}
    tags = t.get("tags") or []
    return str(ed.get("category") or (tags[0] if tags else "other"))


def why_sentence(output: str) -> str:
    """The one sentence of a check's output that says why it scored what it did."""
    lines = [ln.strip() for ln in (output or "").splitlines() if ln.strip()]
    keys = ("No point", "Full point", "Half point", "Not graded", "Not measured", "Nothing")
    pick = None
    for ln in lines:
        low = ln.lower()
        if ln.startswith("Measured"):
            continue
        if ln.startswith(keys) or "score" in low or " frames pass" in low or "nothing to" in low:
            pick = ln
    rest = [ln for ln in lines if not ln.startswith("Measured")]
    pick = pick or (rest[-1] if rest else (lines[0] if lines else ""))
    return pick if len(pick) <= 240 else pick[:239] + "…"


def categories(results: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per rubric category: earned, possible, and a sentence saying why."""
    extra = results.get("extra_data", {}) or {}
    by_cat: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for t in _tests(results):
        by_cat[_category_of(t)].append(t)
    rows = []
    cats = extra.get("categories") or {}
    order = list(cats) + [c for c in by_cat if c not in cats]
    for cid in order:
        c = cats.get(cid, {})
        tests = by_cat.get(cid, [])
        score = float(c.get("score", sum(float(t.get("score", 0)) for t in tests)))
        mx = float(c.get("max_score", sum(float(t.get("max_score", 0)) for t in tests)))
        failed = [t for t in tests if float(t.get("score", 0)) < float(t.get("max_score", 0)) - 1e-9]
        if not tests:
            why = "No check ran."
        elif not failed:
            why = "All checks passed: " + "; ".join(
                f"{t.get('name')} {float(t.get('score', 0)):g}/{float(t.get('max_score', 0)):g}"
                for t in tests) + "."
        else:
            t = failed[0]
            why = f"{t.get('name')}: {why_sentence(str(t.get('output', '')))}"
            if len(failed) > 1:
                why += f" (and {len(failed) - 1} more check(s) short)"
        rows.append({"id": cid, "title": c.get("title", cid), "score": score, "max": mx,
                     "bonus": bool(c.get("bonus")), "why": why, "checks": tests})
    return rows


# -- evidence views (need the run's context) ----------------------------------------------------


def _errors(evidence, sources: dict[str, str], timing: str | None) -> dict[str, Any]:
    """Student errors grouped: top-level (import/construct/stopped), per frame, per probe."""
    out: dict[str, Any] = {"top": [], "frames": [], "probes": {}}
    if evidence is None:
        return out

    def one(err, where: str) -> dict[str, Any]:
        student = [f for f in (err.traceback or []) if f.get("file") in sources]
        return {"where": where, "kind": err.kind, "message": err.message, "file": err.file,
                "line": err.line, "text": err.text, "excerpt": excerpt(sources, err.file, err.line),
                "traceback": student[-6:]}

    if evidence.import_error is not None:
        out["top"].append(one(evidence.import_error, "importing your node"))
    if evidence.construct_error is not None:
        out["top"].append(one(evidence.construct_error, "constructing your node"))
    if evidence.stopped is not None:
        out["top"].append(one(evidence.stopped, "the whole run"))
    groups: dict[tuple, dict[str, Any]] = {}
    for name, rec in evidence.recordings.items():
        label = "timing run" if name == timing else name
        if rec.stopped is not None:
            key = (rec.stopped.message, rec.stopped.file, rec.stopped.line)
            g = groups.setdefault(key, {**one(rec.stopped, f"{label}: run stopped"), "frames": []})
            g["frames"].append(f"{label} (stopped after {len(rec.frames)} of {rec.frames_total})")
        for fr in rec.frames:
            if fr.error is None:
                continue
            key = (fr.error.message, fr.error.file, fr.error.line)
            g = groups.setdefault(key, {**one(fr.error, f"{label} frame {fr.index}"), "frames": []})
            g["frames"].append(f"{label} #{fr.index}")
    out["frames"] = sorted(groups.values(), key=lambda g: -len(g["frames"]))[:6]
    ok_methods = {pr.method for pr in evidence.probes.values() if pr.ok}
    for pname, pr in evidence.probes.items():
        # A failed variant of a call that worked another way is the grader's guess, not a bug.
        if not pr.ok and pr.error is not None and pr.method not in ok_methods:
            check = PROBE_CHECK.get(pname, pname)
            out["probes"].setdefault(check, []).append(
                one(pr.error, f"the grader's direct call of {pr.method or pname}()"))
    return out


def _box(results: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    for t in _tests(results):
        if _check_id(t) == "box_filter":
            b = ((t.get("extra_data") or {}).get("details") or {}).get("box") or {}
            if b.get("min") and b.get("max"):
                return np.asarray(b["min"], float), np.asarray(b["max"], float)
    return np.array([-1.0, -0.6, 0.2]), np.array([1.0, 0.6, 2.0])


def stage_counts(evidence, truths: dict[str, Any], box: tuple[np.ndarray, np.ndarray],
                 timing: str | None) -> list[dict[str, Any]]:
    """Point counts per frame: the input, inside the box, and each published cloud's topic."""
    out = []
    if evidence is None:
        return out
    lo, hi = box
    for name, rec in evidence.recordings.items():
        if name == timing:
            continue
        rt = truths.get(name)
        inputs = {f.index: f for f in rt.frames} if rt else {}
        topics = sorted({c.topic for fr in rec.frames for c in fr.clouds})
        rows = []
        for fr in rec.frames[:MAX_FRAMES]:
            row: dict[str, Any] = {"frame": fr.index, "ok": fr.ok, "counts": {}}
            src = inputs.get(fr.index)
            if src is not None:
                # Counted while decoding; the box's rows are the checks' own.
                row["input"] = src.finite if src.finite is not None else len(frame_index(src).rows)
                row["box"] = len(input_box(src, lo, hi).rows)
            for t in topics:
                clouds = fr.clouds_on(t)
                if clouds:
                    c = clouds[-1]
                    row["counts"][t] = int(c.width * c.height) if c.cloud is not None else None
            rows.append(row)
        topics.sort(key=lambda t: -float(np.median([r["counts"].get(t) or 0 for r in rows] or [0])))
        out.append({"recording": name, "topics": topics, "rows": rows,
                    "more": max(0, len(rec.frames) - MAX_FRAMES), "total": rec.frames_total})
    return out


def timing_view(details: dict[str, Any]) -> dict[str, Any] | None:
    """The lag check's chart: callback time per frame against the period, drops marked."""
    durations = details.get("durations") or []
    if not durations:
        return None
    sim = details.get("simulation") or {}
    n = len(durations)
    arrivals = sim.get("arrivals") or []
    pos = {round(a, 4): i for i, a in enumerate(arrivals)}
    dropped = sorted({pos[round(t, 4)] % n for t in sim.get("dropped_at") or [] if round(t, 4) in pos})
    period = float(details.get("period") or sim.get("period") or 1.0)
    ref = details.get("reference_durations")
    stretch = float(details.get("stretch") or 1.0)
    chart = svg.timing_chart(durations, period, ref, dropped,
                             "callback time per frame against the period at 0.5x", stretch)
    return {"svg": Markup(chart), "period": period, "dropped": dropped,
            "median_ms": float(np.median(durations)) * 1000.0,
            "ref_median_ms": float(np.median(ref)) * 1000.0 if ref else None,
            # The share answered: a cloud skipped to keep up is processed but not shown.
            "processed": sim.get("answered_fraction", sim.get("processed_fraction")),
            "backlog_grows": sim.get("backlog_grows"),
            "stretch": details.get("stretch"), "depth": details.get("depth")}


def cylinder_plots(details: dict[str, Any]) -> list[dict[str, Any]]:
    """Top-down plots per recording (small multiples, one per frame)."""
    out = []
    for rec, info in (details.get("recordings") or {}).items():
        frames = info.get("frames") or []
        # Frames with a miss or a false positive first: they are what a TA looks at.
        order = sorted(frames, key=lambda f: (not (f.get("misses") or f.get("false_positives")),
                                              f.get("frame", 0)))
        shown = sorted(order[:MAX_PLOTS], key=lambda f: f.get("frame", 0))
        xs = [v for f in frames for c in (f.get("truth") or []) + (f.get("detections") or [])
              for v in [c.get("x")] if svg._finite(v)]
        zs = [v for f in frames for c in (f.get("truth") or []) + (f.get("detections") or [])
              for v in [c.get("z")] if svg._finite(v)]
        span = (min(min(xs, default=0) - 0.3, -0.6), max(max(xs, default=0) + 0.3, 0.6),
                0.0, max(max(zs, default=1.5) + 0.3, 1.0))
        plots = []
        for f in shown:
            misses = set(f.get("misses") or [])
            truth = [{**t, "missed": i in misses} for i, t in enumerate(f.get("truth") or [])]
            plots.append({"frame": f.get("frame"), "error": f.get("error"),
                          "svg": Markup(svg.topdown(truth, f.get("detections") or [],
                                                    f"{rec} frame {f.get('frame')}", span)),
                          "misses": len(misses), "fps": len(f.get("false_positives") or [])})
        out.append({"recording": rec, "topic": info.get("topic"), "f1": info.get("f1"),
                    "precision": info.get("precision"), "recall": info.get("recall"),
                    "plots": plots, "more": max(0, len(frames) - len(shown))})
    return out


def _hsv(rgb: np.ndarray) -> tuple[float, float, float]:
    h, s, v = colorsys.rgb_to_hsv(*[float(x) for x in rgb])
    return h * 360.0, s, v


def _near_axis(src: Any, x: float, z: float, r: float, y_lo: float, y_hi: float) -> np.ndarray:
    """Cloud indices (ascending) of the points within ``r`` of the vertical line at (x, z)
    with ``y_lo <= y <= y_hi``: the points of a detected cylinder.

    A cheap test on one contiguous column picks candidates (with a margin far above float32
    rounding); the exact test runs on those alone, in the same float32 arithmetic as on the
    whole cloud, so it keeps the same points. NaN rows fail every comparison.
    """
    cols = src.derived.get("columns")
    if cols is None:
        xyz = np.asarray(src.cloud.xyz, dtype=np.float32).reshape(-1, 3)
        cols = src.derived["columns"] = np.ascontiguousarray(xyz.T)
    cand = np.flatnonzero(np.abs(cols[0] - x) <= r + 1e-3)
    cx, cy, cz = cols[0][cand], cols[1][cand], cols[2][cand]
    sel = (cx - x) ** 2 + (cz - z) ** 2 <= r * r
    sel &= (cy >= y_lo) & (cy <= y_hi)
    return cand[sel]


def label_rows(details: dict[str, Any], truths: dict[str, Any], box) -> list[dict[str, Any]]:
    """Each detected cylinder: mean colour of the input points inside it, HSV, label, truth."""
    rows = []
    lo, hi = box
    for rec, info in (details.get("recordings") or {}).items():
        rt = truths.get(rec)
        inputs = {f.index: f for f in rt.frames} if rt else {}
        for f in info.get("frames") or []:
            truth = f.get("truth") or []
            src = inputs.get(f.get("frame"))
            for d in f.get("detections") or []:
                if len(rows) >= 40:
                    return rows
                row = {"recording": rec, "frame": f.get("frame"), "label": d.get("label"),
                       "source": d.get("label_source"), "x": d.get("x"), "z": d.get("z")}
                mt = d.get("matched_to")
                if mt is not None and mt < len(truth):
                    row["truth"] = truth[mt].get("color")
                elif d.get("false_positive"):
                    row["truth"] = "(no cylinder there)"
                if src is not None and src.cloud.rgb is not None and svg._finite(d.get("x"), d.get("z")):
                    r = float(d.get("r") or 0.055) + 0.01
                    sel = _near_axis(src, float(d["x"]), float(d["z"]), r, lo[1], hi[1])
                    if len(sel) >= 5:
                        m = np.asarray(src.cloud.rgb)[sel].astype(float).mean(axis=0) / 255.0
                        h, s, v = _hsv(m)
                        row.update(rgb=[int(round(c * 255)) for c in m], h=h, s=s, v=v,
                                   points=len(sel))
                rows.append(row)
    return rows


def ros_topics(evidence, timing: str | None, period: float | None) -> dict[str, Any]:
    """Topics the node published: type, messages per input cloud, rate at 0.5x, one summary."""
    if evidence is None:
        return {"topics": [], "subscriptions": [], "publishers": []}
    stats: dict[str, dict[str, Any]] = {}
    frames = 0
    for name, rec in evidence.recordings.items():
        if name == timing:
            continue
        for fr in rec.frames:
            frames += 1
            for p in fr.publishes:
                st = stats.setdefault(p.topic, {"topic": p.topic, "type": p.type, "count": 0,
                                                "summary": p.summary})
                st["count"] += 1
    rows = []
    for st in sorted(stats.values(), key=lambda s: s["topic"]):
        per = st["count"] / frames if frames else 0.0
        summ = st["summary"] or {}
        text = ", ".join(f"{k}: {num(v)}" for k, v in list(summ.items())[:8]) if isinstance(
            summ, dict) else str(summ)
        rows.append({**st, "per_frame": per,
                     "hz": per / period if period else None, "summary_text": text[:300]})
    return {"topics": rows, "frames": frames, "subscriptions": list(evidence.subscriptions),
            "publishers": list(evidence.publishers)}


def deduction_view(results: dict[str, Any], sources: dict[str, str]) -> list[dict[str, Any]]:
    """Each deduction with its findings and the student's lines around each."""
    out = []
    for d in (results.get("extra_data") or {}).get("deductions", []) or []:
        ev = []
        for e in d.get("evidence", []) or []:
            ev.append({**e, "excerpt": excerpt(sources, e.get("file"), e.get("line"))})
        out.append({**d, "evidence": ev})
    return out


def context_view(results: dict[str, Any], context: dict[str, Any]) -> dict[str, Any]:
    """Everything the report shows that results.json alone does not hold.

    Args:
        results: The results document.
        context: ``grader.grade.meta.report_context(outcome)``.

    Returns:
        A JSON-able dict (SVG kept as strings) saved as ``report-data.json``.
    """
    ev = context.get("evidence")
    truths = context.get("truths") or {}
    sources = context.get("sources") or {}
    timing = context.get("timing_recording")
    public = bool(context.get("public_only"))
    box = _box(results)
    details = {_check_id(t): (t.get("extra_data") or {}).get("details") or {} for t in _tests(results)}
    lag = timing_view(details.get("lag") or {})
    view: dict[str, Any] = {
        "public_only": public,
        "errors": _errors(ev, sources, timing),
        "stages": stage_counts(ev, truths, box, timing),
        "timing": lag,
        "cylinders": cylinder_plots(details.get("cylinder_f1") or {}),
        "labels": label_rows(details.get("cylinder_f1") or {}, truths, box),
        "ros": ros_topics(ev, timing, lag["period"] if lag else None),
        "truth_planes": _truth_planes(truths, public),
        "sources_known": sorted(sources),
        "scan_review": [
            {**f, "excerpt": excerpt(sources, f.get("file"), f.get("line"))}
            for f in (context.get("scan") or {}).get("review_findings", [])
        ][:20],
        "syntax_errors": [
            {**f, "excerpt": excerpt(sources, f.get("file"), f.get("line"))}
            for f in (context.get("scan") or {}).get("syntax_errors", [])
        ][:5],
        "deductions_src": deduction_view(results, sources),
    }
    thresholds: list[dict[str, Any]] = []
    bands: list[dict[str, Any]] = []  # the hue ranges each test accepts, where the code says
    hue_tests = context.get("hue_tests")  # read off the student's code by the caller
    if hue_tests is not None:
        seen = set()
        for t in hue_tests:
            for v in t["numbers"]:
                if v not in seen:
                    seen.add(v)
                    thresholds.append({"value": v, "line": t["line"]})
        view["hue_tests"] = [{"line": t["line"], "text": t["text"]} for t in hue_tests]
        bands = [{"line": t["line"], "lo": lo, "hi": hi}
                 for t in hue_tests for lo, hi in t.get("bands") or []]
    ledger = frame_costs(results, truths, bonus_checks(results))
    view["ledger"] = ledger.to_dict()
    view["pictures"] = _pictures(results, context, ledger)
    view["cylinder_offset"] = offset_view(details.get("cylinder_f1") or {})
    pts = [{"h": r["h"], "color": r.get("truth") if r.get("truth") in svg.COLORS else r.get("label"),
            "label": r.get("label")} for r in view["labels"] if r.get("h") is not None]
    view["hue_strip"] = (Markup(svg.hue_strip(thresholds, pts, bands)) if (thresholds or pts)
                         else None)
    view["hue_thresholds"] = thresholds
    view["plane_probe"] = (details.get("plane_removal") or {}).get("probe") or {}
    return view


def bonus_checks(results: dict[str, Any]) -> set[str]:
    """Check ids in bonus categories (their points are never lost)."""
    return {_check_id(t) for c in categories(results) if c["bonus"] for t in c["checks"]}


def _pictures(results: dict[str, Any], context: dict[str, Any], ledger: Ledger
              ) -> dict[str, Any]:
    from grader.pictures.frames import run_pictures

    try:
        return run_pictures(results, context.get("evidence"), context.get("truths") or {},
                            timing=context.get("timing_recording"), ledger=ledger)
    except Exception as exc:  # a picture must never cost the student their report
        return {"lost": [], "rest": [], "error": f"{type(exc).__name__}: {exc}"}


def _truth_planes(truths: dict[str, Any], public: bool) -> dict[str, list[dict[str, Any]]]:
    if public:
        return {}
    out: dict[str, list[dict[str, Any]]] = {}
    for name, rt in truths.items():
        rows = []
        for ft in rt.frames[:MAX_FRAMES]:
            if ft.truth is None:
                continue
            rows.append({"frame": ft.index, "planes": [
                {"kind": p.kind, "coeffs": [round(float(c), 3) for c in p.coeffs]}
                for p in ft.truth.planes]})
        out[name] = rows
    return out


def _jsonable(x: Any) -> Any:
    if isinstance(x, Markup):
        return {"__svg__": str(x)}
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _unjson(x: Any) -> Any:
    if isinstance(x, dict):
        if set(x) == {"__svg__"}:
            return Markup(x["__svg__"])
        return {k: _unjson(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_unjson(v) for v in x]
    return x


# -- rendering ----------------------------------------------------------------------------------


def page(results: dict[str, Any], view: dict[str, Any], out_dir: Path,
         fault: str | None = None) -> str:
    """The report's HTML from results and a context view."""
    extra = results.get("extra_data", {}) or {}
    cats = categories(results)
    checks_by_id = {}
    for c in cats:
        for t in c["checks"]:
            checks_by_id[_check_id(t)] = t
    lost_frames = ((view or {}).get("pictures") or {}).get("lost") or []
    frames_by_cat: dict[str, list[dict[str, Any]]] = {}
    for c in cats:
        c["lost"] = 0.0 if c["bonus"] else max(0.0, c["max"] - c["score"])
        ids = {_check_id(t) for t in c["checks"]}
        frames_by_cat[c["id"]] = [p for p in lost_frames
                                  if any(k.get("check") in ids for k in p.get("costs") or [])]
    checkoff = extra.get("oral_checkoff")
    tmpl = env().get_template("report.html.j2")
    return tmpl.render(
        h=header(results), cats=cats, v=view, fault=fault, results=results, extra=extra,
        review=extra.get("review") or [], check_id=_check_id, why=why_sentence,
        deductions=view.get("deductions_src") or deduction_view(results, {}),
        checkoff=checkoff, checkoff_sheet=(out_dir / "checkoff.html").exists(),
        frames_by_cat=frames_by_cat,
        style=style(),
    )


def fault_of(results: dict[str, Any], context: dict[str, Any]) -> str | None:
    """The grader's own traceback when the grade failed, else None."""
    fault = (context or {}).get("fault")
    extra = results.get("extra_data") or {}
    if fault is None and extra.get("grader_fault"):
        fault = "\n".join(extra.get("grader_traceback") or []) or str(results.get("output", ""))
    return fault


def view_of(results: dict[str, Any], context: dict[str, Any]) -> dict[str, Any]:
    """The report's view of a graded run (empty after a grader fault)."""
    return {} if fault_of(results, context) else context_view(results, context or {})


def write_report(results: dict[str, Any], view: dict[str, Any], out_dir: Path,
                 fault: str | None = None) -> Path:
    """Write ``report.html`` and ``report-data.json`` (the view, to re-render it later).

    Args:
        results: The results document.
        view: :func:`view_of` the run.
        out_dir: The output folder.
        fault: The grader's traceback, when the grade failed.

    Returns:
        The report's path.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write(out_dir / REPORT_DATA, json.dumps(_jsonable(view), allow_nan=False))
    path = out_dir / "report.html"
    write(path, page(results, view, out_dir, fault))
    stale = out_dir / "report-error.txt"  # left by an earlier run whose report failed
    if stale.exists():
        stale.unlink()
    return path


def render(results: dict[str, Any], context: dict[str, Any], out_dir: Path) -> Path:
    """Write ``report.html`` (the report alone: :func:`grader.pages.write_pages` adds the sheet).

    Args:
        results: The results document.
        context: The pipeline's report context, or ``{"fault": traceback}``.
        out_dir: The output folder.

    Returns:
        The report's path.
    """
    context = context or {}
    return write_report(results, view_of(results, context), out_dir, fault_of(results, context))


def rerender(out_dir: Path) -> Path:
    """Re-render ``report.html`` from ``results.json`` and the saved evidence view.

    Args:
        out_dir: A folder ``grader run`` wrote.

    Returns:
        The report's path.

    Raises:
        ReportError: There is no results.json.
    """
    out_dir = Path(out_dir)
    try:
        results = json.loads((out_dir / "results.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ReportError(f"{out_dir}: no readable results.json: {exc}") from exc
    try:
        view = _unjson(json.loads((out_dir / REPORT_DATA).read_text(encoding="utf-8")))
    except (OSError, json.JSONDecodeError):
        view = {}
    extra = results.get("extra_data") or {}
    fault = None
    if extra.get("grader_fault"):
        fault = "\n".join(extra.get("grader_traceback") or []) or str(results.get("output", ""))
    view["deductions_src"] = _merge_deductions(results, view.get("deductions_src") or [])
    path = out_dir / "report.html"
    write(path, page(results, view, out_dir, fault))
    return path


def _merge_deductions(results: dict[str, Any], saved: list[dict[str, Any]]) -> list[dict[str, Any]]:
    # Keep the saved source excerpts of deductions that are still there; add new ones bare.
    by_id = {d.get("id"): d for d in saved}
    out = []
    for d in (results.get("extra_data") or {}).get("deductions", []) or []:
        old = by_id.get(d.get("id"))
        out.append({**d, "evidence": old["evidence"]} if old and d.get("id") != "oral_checkoff"
                   else {**d, "evidence": [{**e, "excerpt": []} for e in d.get("evidence") or []]})
    return out
