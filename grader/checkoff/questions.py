"""Oral-checkoff questions: the rubric's template bank filled from code facts and the run."""

from __future__ import annotations

import colorsys
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from grader.checkoff import CheckoffError
from grader.checkoff.facts import ROLE_TITLES, Facts, Function, Ref
from grader.checkoff.hueband import contains, describe
from grader.geometry import input_box
from grader.ledger import frame_costs
from grader.yamlfile import load_yaml

QUOTE = 72  # characters of a code line quoted in a question
PIPELINE_ROLES = ("box", "voxel", "normals", "plane", "cluster", "cylinder", "hsv", "classify")


@dataclass
class Question:
    """One filled question with the code places it is about."""

    id: str
    topic: str
    text: str
    listen: str
    refs: list[Ref] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "topic": self.topic, "text": self.text, "listen": self.listen,
                "refs": [r.__dict__ for r in self.refs]}


def quote(text: str) -> str:
    """A code line as a question quotes it (shortened with an ellipsis)."""
    t = " ".join(text.split())
    return t if len(t) <= QUOTE else t[: QUOTE - 1] + "…"


def load_bank(path: Path) -> dict[str, Any]:
    """Read the question bank.

    Args:
        path: The rubric's ``questions.yaml``.

    Returns:
        The parsed bank (``questions``, ``min_questions``, ``max_questions``).

    Raises:
        CheckoffError: The file is missing or malformed.
    """
    try:
        doc = load_yaml(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise CheckoffError(f"{path}: cannot read the question bank: {exc}") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("questions"), list):
        raise CheckoffError(f"{path}: a question bank is a mapping with a 'questions' list")
    for q in doc["questions"]:
        if not isinstance(q, dict) or not {"id", "ask"} <= set(q):
            raise CheckoffError(f"{path}: every question needs 'id' and 'ask'")
    return doc


def _pct(x: float) -> str:
    return f"{x:.0%}" if x >= 0.01 else f"{x:.1%}"


def _p_success(w: float, s: int, k: int) -> float:
    return 1.0 - (1.0 - w**s) ** k


def _iters_for(w: float, s: int, p: float = 0.999) -> str:
    q = w**s
    if q <= 0:
        return "unbounded"
    if q >= 1:
        return "1"
    return str(math.ceil(math.log(1 - p) / math.log(1 - q)))


def band_bounds(tests: list[dict[str, Any]]) -> list[float]:
    """Every finite end of the hue bands the code's tests were read as."""
    return sorted({float(e) for t in tests for band in t.get("bands") or []
                   for e in band[:2] if math.isfinite(float(e))})


def precise(value: float, bounds: list[float], digits: int = 0, most: int = 6) -> str:
    """``value`` with the fewest decimals (at least ``digits``) that keep it on its side of
    every bound: 335.7 against 336, 336 against 331 and 340.

    A value printed so that it equals or crosses a bound it does not would make a question
    comparing it with that bound read false.

    Args:
        value: The measured number.
        bounds: The thresholds it is compared with.
        digits: Fewest decimals.
        most: Most decimals (a value closer than that to a bound is printed at ``most``).

    Returns:
        The number as text.
    """
    def side(x: float, b: float) -> int:
        return (x > b) - (x < b)

    for d in range(digits, most + 1):
        text = f"{value:.{d}f}"
        if all(side(float(text), b) == side(value, b) for b in bounds):
            return text
    return f"{value:.{most}f}"


def _hue_band(tests: list[dict[str, Any]], h: float, vals: dict[str, Any],
              refs: dict[str, Ref]) -> str:
    """What the code's hue tests do with a measured hue, saying only what the code settles.

    Args:
        tests: ``Facts.hue_tests`` (each with ``bands``: accepted hues, or None when unread).
        h: The measured hue, in the code's units.
        vals: Question values (the ``hue`` place is moved to the band that holds ``h``).
        refs: Named code places.

    Returns:
        A sentence for the question, or "" when nothing about it can be said truly.
    """
    first = tests[0]["ref"]
    for t in tests:
        if t.get("bands") is not None and contains(t["bands"], h):
            _put_ref(vals, refs, "hue", t["ref"])
            return (f"Your hue test on line {t['ref'].line} (`{quote(t['ref'].text)}`) accepts "
                    f"it: hue {describe(t['bands'])}.")
    if all(t.get("bands") is not None for t in tests):
        # Said without claiming it goes unlabelled: an else, or a return after the tests, may
        # label it (the reference's `return 'red'` does).
        more = f" and {len(tests) - 1} more" if len(tests) > 1 else ""
        return (f"None of your hue tests (line {first.line}, `{quote(first.text)}`{more}) "
                "accepts it, so whatever comes after them labels it.")
    # A bound in a variable, arithmetic on the hue: the code alone does not say where it lands.
    return ""


def _put_ref(vals: dict[str, Any], refs: dict[str, Ref], key: str, ref: Ref) -> None:
    refs[key] = ref
    vals[f"{key}_line"] = ref.line
    vals[f"{key}_text"] = quote(ref.text)


def _ransac_values(facts: Facts, run: dict[str, Any], vals: dict[str, Any],
                   refs: dict[str, Ref]) -> None:
    """Plane and cylinder RANSAC: iterations, thresholds, success probability."""
    for role, key, ratio_key in (("plane", "plane", "plane_inlier_ratio"),
                                 ("cylinder", "cyl", "cyl_inlier_ratio")):
        info = facts.ransac.get(role)
        if not info:
            continue
        it = info.get("iterations")
        if it:
            vals[f"{key}_iters"] = it["value"]
            _put_ref(vals, refs, f"{key}_iter", it["ref"])
            w = run.get(ratio_key)
            if isinstance(w, (int, float)) and w > 0:
                s = int(info["sample_size"])
                vals[f"{key}_inlier_ratio"] = _pct(float(w))
                vals[f"{key}_p_success"] = f"{_p_success(float(w), s, int(it['value'])):.4f}"
                vals[f"{key}_iters_999"] = _iters_for(float(w), s)
        for thr in info.get("thresholds", []):
            if role == "plane" and re.search(r"dist|tol|band", thr["name"]) and "plane_thr_name" not in vals:
                vals["plane_thr_name"], vals["plane_thr_value"] = thr["name"], thr["value"]
                _put_ref(vals, refs, "plane_thr", thr["ref"])


def _geometry_values(facts: Facts, run: dict[str, Any], vals: dict[str, Any],
                     refs: dict[str, Ref]) -> None:
    """The normals' threshold, the axis and centre lines, the centres' measured bias."""
    nt = facts.settings.get("normal_thresh") or next(
        (s for n, s in facts.settings.items() if "normal" in n and "thresh" in n), None)
    if nt is not None and isinstance(nt.value, (int, float)) and 0 < float(nt.value) < 1:
        vals["normal_thresh"] = nt.value
        vals["normal_thresh_deg"] = f"{math.degrees(math.acos(float(nt.value))):.1f}"
        _put_ref(vals, refs, "normal_thresh", nt.ref)

    if facts.axis_lines:
        _put_ref(vals, refs, "axis", facts.axis_lines[0])
    if facts.center_lines:
        _put_ref(vals, refs, "center", facts.center_lines[0])
        bias = run.get("center_bias")
        vals["center_bias"] = (
            f"On the graded frames your centres sit a median {bias * 100:.1f} cm toward the camera."
            if isinstance(bias, (int, float)) and abs(bias) >= 0.01 else ""
        )


def _hue_values(facts: Facts, run: dict[str, Any], vals: dict[str, Any],
                refs: dict[str, Ref]) -> None:
    """Hue thresholds against a measured cylinder colour; OpenCV's HSV and the k-d tree used."""
    if facts.hue_tests:
        _put_ref(vals, refs, "hue", facts.hue_tests[0]["ref"])
        cols = run.get("cylinder_colors") or []
        pick = next((c for c in cols if c.get("color") == "red"), cols[0] if cols else None)
        if pick is not None:
            h = float(pick["h"])
            vals["hue_color"] = pick["color"]
            # Printed as finely as the code's bounds need: 335.7° against `h < 336`, not 336°.
            bounds = band_bounds(facts.hue_tests)
            cv2 = facts.cv2_hsv is not None  # OpenCV's 8-bit hue is degrees / 2
            vals["hue_measured"] = f"{precise(h, [b * 2 for b in bounds] if cv2 else bounds)}°"
            if cv2:
                h /= 2.0
                vals["hue_measured"] += f" (OpenCV 8-bit units: {precise(h, bounds)})"
            vals["sat_measured"] = f"{pick['s']:.2f}"
            vals["val_measured"] = f"{pick['v']:.2f}"
            vals["hue_band"] = _hue_band(facts.hue_tests, h, vals, refs)
    if facts.cv2_hsv is not None:
        _put_ref(vals, refs, "cv2", facts.cv2_hsv)
    if facts.kdtree:
        use = next((r for r in facts.kdtree if "(" in r.text and "import" not in r.text), None)
        if use is not None:
            _put_ref(vals, refs, "kdtree", use)


def _box_values(facts: Facts, vals: dict[str, Any], refs: dict[str, Ref]) -> None:
    """The voxel grid (or its stub) and the box's bounds."""
    vox = facts.voxel
    if vox.get("how") == "stub" and vox.get("refs"):
        _put_ref(vals, refs, "voxel_stub", vox["refs"][0])
    elif vox.get("refs"):
        vals["voxel_how"] = vox["how"]
        _put_ref(vals, refs, "voxel", vox["refs"][0])
    box = facts.box
    if "min" in box and "max" in box:
        vals["box_min"] = [round(v, 3) for v in box["min"]]
        vals["box_max"] = [round(v, 3) for v in box["max"]]
        vals["box_ymin"], vals["box_ymax"], vals["box_zmax"] = box["min"][1], box["max"][1], box["max"][2]
        _put_ref(vals, refs, "box_min", box["min_ref"])
        refs["box_max"] = box["max_ref"]
        vals["box_line"], vals["box_text"] = box["min_ref"].line, quote(box["min_ref"].text)


def _run_values(facts: Facts, run: dict[str, Any], cb: Function | None, vals: dict[str, Any],
                refs: dict[str, Ref]) -> None:
    """Run facts: crash, banned library, lag, a failed frame (``cb``: the callback, or None)."""
    by_file = {f.file for f in facts.functions}
    crash = run.get("crash")
    if crash and crash.get("line") and crash.get("text") and crash.get("file") in by_file:
        vals["crash_message"] = quote(crash["message"])
        vals["crash_where"] = crash.get("where", "one frame")
        _put_ref(vals, refs, "crash", Ref(crash["file"], crash["line"], crash["line"], crash["text"]))
    for b in run.get("banned") or []:
        if b.get("line") and b.get("text") and b.get("file") in by_file:
            _put_ref(vals, refs, "banned", Ref(b["file"], b["line"], b["line"], b["text"]))
            break
    lag = run.get("lag")
    if lag and cb is not None:
        vals["lag_median_ms"] = f"{lag['median_ms']:.0f}"
        vals["lag_period_s"] = f"{lag['period_s']:.2f}"
        vals["lag_processed"] = _pct(lag["processed"])
    fails = run.get("failures") or []
    if fails:
        fl = fails[0]
        role = {"cylinder_f1": "cylinder", "plane_removal": "plane", "color_labels": "classify"}.get(
            fl.get("check"), "callback")
        fn = facts.role(role)
        if fn is None or fn.stub:
            fn = cb  # a stub did nothing on that frame: ask from the callback instead
        if fn is not None:
            vals["fail_where"], vals["fail_what"] = fl["where"], fl["what"]
            _put_ref(vals, refs, "fail_fn", Ref(fn.file, fn.line, fn.end, _def_line(facts, fn)))


def _function_lists(facts: Facts) -> dict[str, list[dict[str, Any]]]:
    """Lists: loops over points, stubs, uncalled functions, walk-throughs."""
    lists: dict[str, list[dict[str, Any]]] = {}
    lists["loops"] = [
        {"values": {"loop_line": lp["ref"].line, "loop_text": quote(lp["ref"].text),
                    "loop_over": lp["over"]}, "refs": {"loop": lp["ref"]}}
        for lp in facts.loops
    ]
    vox = facts.voxel
    stubs, uncalled, walk = [], [], []
    for f in facts.functions:
        if f.role not in PIPELINE_ROLES:
            continue
        ref = Ref(f.file, f.line, f.end, _def_line(facts, f))
        if f.stub:
            if vox.get("how") == "stub" and f.qualname == vox.get("function"):
                continue  # the voxel-stub template covers it
            stubs.append({"values": {"stub_name": f.name, "stub_line": f.line,
                                     "stub_text": quote(ref.text)}, "refs": {"stub": ref}})
        elif not f.called:
            uncalled.append({"values": {"uncalled_name": f.name, "uncalled_line": f.line,
                                        "uncalled_text": quote(ref.text)}, "refs": {"uncalled": ref}})
        elif f.length >= 4:
            walk.append({"values": {"walk_name": f.name, "walk_span": f"{f.line}–{f.end}",
                                    "walk_line": f.line, "walk_text": quote(ref.text),
                                    "walk_title": ROLE_TITLES.get(f.role or "", "function")},
                         "refs": {"walk": ref}})
    walk.sort(key=lambda w: -int(w["refs"]["walk"].end - w["refs"]["walk"].line))
    lists["stubs"], lists["uncalled"], lists["walk"] = stubs, uncalled, walk
    return lists


def fill_values(facts: Facts, run: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Ref],
                                                           dict[str, list[dict[str, Any]]]]:
    """Turn facts and run facts into template values, code places and per-item lists.

    Each part of the code (RANSAC, geometry, hue, box, callback, what the run did) fills its
    own values and places, in this order: a later part may move a place an earlier one set.

    Args:
        facts: Code facts (:func:`grader.checkoff.facts.extract_facts`).
        run: Run facts (:func:`run_facts`), possibly empty.

    Returns:
        ``(values, refs, lists)``: scalar values, named code places, and for ``each`` templates a
        list of ``{"values": ..., "refs": ...}`` per list name.
    """
    vals: dict[str, Any] = {}
    refs: dict[str, Ref] = {}
    _ransac_values(facts, run, vals, refs)
    _geometry_values(facts, run, vals, refs)
    _hue_values(facts, run, vals, refs)
    _box_values(facts, vals, refs)
    cb = facts.role("callback")
    if cb is not None:
        vals["callback_name"] = cb.name
        vals["callback_span"] = f"{cb.line}–{cb.end}"
        ref = Ref(cb.file, cb.line, cb.end, _def_line(facts, cb))
        _put_ref(vals, refs, "callback", ref)
    _run_values(facts, run, cb, vals, refs)
    return vals, refs, _function_lists(facts)


def _def_line(facts: Facts, f) -> str:
    # The def line's own text (decorators are not part of the ast-grep range start).
    for r in (facts.ransac.get("plane", {}).get("ref"), facts.ransac.get("cylinder", {}).get("ref")):
        if r is not None and r.file == f.file and r.line == f.line:
            return r.text
    return f"def {f.name}(" + ", ".join(f.params) + "):"


class _Missing(dict):
    def __missing__(self, key: str) -> str:
        raise KeyError(key)


def build_questions(facts: Facts, run: dict[str, Any], bank: dict[str, Any],
                    sources: dict[str, str] | None = None) -> list[Question]:
    """Select and fill 8 to 12 questions for one submission.

    Args:
        facts: Code facts.
        run: Run facts (may be empty when the run is not known).
        bank: The question bank (:func:`load_bank`).
        sources: Source text by path: a reference whose line does not hold the quoted text is
            dropped (a stale fact never reaches the sheet).

    Returns:
        The questions, most specific first.
    """
    vals, refs, lists = fill_values(facts, run)
    lo, hi = int(bank.get("min_questions", 8)), int(bank.get("max_questions", 12))
    templates = sorted(bank["questions"], key=lambda q: (int(q.get("priority", 50)), q["id"]))
    out: list[Question] = []
    fallback: list[Question] = []
    for tpl in templates:
        items = lists.get(tpl["each"], []) if tpl.get("each") else [{"values": {}, "refs": {}}]
        made = 0
        for item in items:
            v = {**vals, **item["values"]}
            r = {**refs, **item["refs"]}
            if any(v.get(n) in (None, "") for n in tpl.get("needs", [])):
                continue
            try:
                text = " ".join(str(tpl["ask"]).format_map(_Missing(v)).split())
                listen = " ".join(str(tpl.get("listen", "")).format_map(_Missing(v)).split())
            except (KeyError, ValueError, IndexError):
                continue
            q = Question(tpl["id"] + (f"-{made + 1}" if tpl.get("each") else ""),
                         str(tpl.get("topic", "")), text, listen,
                         [r[n] for n in tpl.get("refs", []) if n in r])
            if sources is not None and not _refs_hold(q, sources):
                continue
            (fallback if tpl["id"] == "walkthrough" else out).append(q)
            made += 1
            if tpl.get("each") and made >= 3:
                break
    out = out[:hi]
    for q in fallback:
        if len(out) >= max(lo, min(hi, len(out))):
            break
        if not any(r.line == q.refs[0].line for x in out for r in x.refs if q.refs):
            out.append(q)
    return out


def _refs_hold(q: Question, sources: dict[str, str]) -> bool:
    for r in q.refs:
        lines = sources.get(r.file, "").splitlines()
        if not (0 < r.line <= len(lines)):
            return False
        if r.text and " ".join(r.text.split())[:20] not in " ".join(lines[r.line - 1].split()):
            return False
    return True


# -- run facts ---------------------------------------------------------------------------------


def _mean_hsv(rgb: np.ndarray) -> tuple[list[float], float, float, float]:
    m = rgb.reshape(-1, 3).astype(np.float64).mean(axis=0) / 255.0
    h, s, v = colorsys.rgb_to_hsv(*m)
    return [round(float(x), 4) for x in m], round(h * 360.0, 1), round(s, 3), round(v, 3)


def cylinder_colors(truths: dict[str, Any], limit: int = 8) -> list[dict[str, Any]]:
    """Mean colour and HSV of each truth cylinder's points (first frame it is best seen in)."""
    # Counts first, colours after for the frames that win: a colour per win costs a gather.
    best: dict[tuple[str, str], tuple[int, Any, int]] = {}
    for name, rt in (truths or {}).items():
        for ft in rt.frames:
            if ft.truth is None or ft.cylinder_index is None or ft.cloud.rgb is None:
                continue
            ci = np.asarray(ft.cylinder_index)
            for j, cyl in enumerate(ft.truth.cylinders):
                n = int(np.count_nonzero(ci == j))
                if n < 20:
                    continue
                key = (name, cyl.color)
                if key in best and best[key][0] >= n:
                    continue
                best[key] = (n, ft, j)
    out = []
    for (name, color), (n, ft, j) in list(best.items())[:limit]:
        sel = np.asarray(ft.cylinder_index) == j
        rgb, h, s, v = _mean_hsv(np.asarray(ft.cloud.rgb)[sel])
        out.append({"recording": name, "frame": ft.index, "color": color,
                    "rgb": rgb, "h": h, "s": s, "v": v, "points": n})
    return out


def inlier_ratios(truths: dict[str, Any], box: tuple[list[float], list[float]] | None
                  ) -> tuple[float | None, float | None]:
    """Floor share of the points in the box, and one cylinder's share of what planes leave."""
    lo = np.array(box[0] if box else [-1.0, -0.6, 0.2])
    hi = np.array(box[1] if box else [1.0, 0.6, 2.0])
    wp, wc = [], []
    for rt in (truths or {}).values():
        for ft in rt.frames[:5]:
            if ft.truth is None or ft.plane_index is None or ft.cylinder_index is None:
                continue
            inb = input_box(ft, lo, hi).rows  # the checks' (cached) rows inside the box
            n = len(inb)
            if n == 0:
                continue
            pi, ci = np.asarray(ft.plane_index)[inb], np.asarray(ft.cylinder_index)[inb]
            floors = [k for k, p in enumerate(ft.truth.planes) if p.kind == "floor"]
            if floors:
                wp.append(float(np.isin(pi, floors).sum()) / n)
            rest = pi < 0
            if rest.sum() and len(ft.truth.cylinders):
                counts = np.bincount(ci[rest & (ci >= 0)].astype(np.int64),
                                     minlength=len(ft.truth.cylinders))
                if counts.max() > 0:
                    wc.append(float(counts.max()) / float(rest.sum()))
    return (round(float(np.mean(wp)), 4) if wp else None,
            round(float(np.mean(wc)), 4) if wc else None)


def _student_error(err) -> dict[str, Any] | None:
    if err is None:
        return None
    return {"message": err.message, "file": err.file, "line": err.line, "text": err.text,
            "kind": err.kind}


def first_crash(evidence) -> dict[str, Any] | None:
    """The first error in the student's own code: import, construction, a frame, or a probe."""
    if evidence is None:
        return None
    for where, err in (("import", evidence.import_error), ("construction", evidence.construct_error)):
        d = _student_error(err)
        if d:
            return {**d, "where": f"{where} of your node"}
    for name, rec in evidence.recordings.items():
        for fr in rec.frames:
            d = _student_error(fr.error)
            if d and d.get("line"):
                return {**d, "where": f"frame {fr.index} of {name}"}
    ok_methods = {pr.method for pr in evidence.probes.values() if pr.ok}
    for name, pr in evidence.probes.items():
        if pr.method in ok_methods:
            continue  # another way of calling it worked: the grader's guess failed, not the code
        d = _student_error(pr.error)
        if d and d.get("line"):
            return {**d, "where": f"a direct call of {pr.method or name}()"}
    d = _student_error(evidence.stopped)
    if d:
        return {**d, "where": "the run"}
    return None


def run_facts(results: dict[str, Any], context: dict[str, Any]) -> dict[str, Any]:
    """Facts from the run for the questions (JSON-able; saved beside the results).

    Args:
        results: The results document.
        context: The report context (may be empty or a fault).

    Returns:
        ``plane_inlier_ratio``, ``cyl_inlier_ratio``, ``cylinder_colors``, ``crash``,
        ``banned``, ``lag``, ``failures``, ``center_bias``, ``checks``.
    """
    context = context or {}
    tests = {t.get("extra_data", {}).get("check") or t.get("name"): t
             for t in results.get("tests", [])}
    out: dict[str, Any] = {"checks": {k: {"score": t.get("score"), "max": t.get("max_score"),
                                          "status": t.get("status")} for k, t in tests.items()}}
    box = None
    box_d = (tests.get("box_filter") or {}).get("extra_data", {}).get("details", {}).get("box")
    if box_d:
        box = (box_d.get("min"), box_d.get("max"))
    truths = context.get("truths") or {}
    if not context.get("public_only"):
        out["plane_inlier_ratio"], out["cyl_inlier_ratio"] = inlier_ratios(truths, box)
        out["cylinder_colors"] = cylinder_colors(truths)
    out["crash"] = first_crash(context.get("evidence"))
    banned = []
    for d in results.get("extra_data", {}).get("deductions", []):
        if d.get("id") == "banned_libraries":
            banned += [{"file": e.get("file"), "line": e.get("line"), "text": e.get("text")}
                       for e in d.get("evidence", [])]
    src = context.get("sources") or {}
    for b in banned:  # the scan's text is the module name; the question quotes the line
        lines = src.get(b["file"] or "", "").splitlines()
        if b["line"] and 0 < b["line"] <= len(lines):
            b["text"] = lines[b["line"] - 1].strip()
    out["banned"] = banned
    lag = (tests.get("lag") or {}).get("extra_data", {}).get("details", {})
    if lag.get("durations"):
        sim = lag.get("simulation") or {}
        out["lag"] = {"median_ms": float(np.median(lag["durations"])) * 1000.0,
                      "period_s": float(lag.get("period") or 0.0),
                      "processed": float(sim.get("processed_fraction", 0.0))}
    # The frames that cost points, costliest first: the ledger the report's Frames section reads.
    failures = []
    for f in frame_costs(results, truths).frames:
        c = f.costs[0]
        what = "; ".join(c.why.split("; ")[:2])
        if what:
            failures.append({"check": c.check, "where": f"{f.recording} frame {f.frame}",
                             "what": what, "cost": round(f.lost, 4)})
    cyl = (tests.get("cylinder_f1") or {}).get("extra_data", {}).get("details", {})
    out["failures"] = failures[:20]
    bias = cyl.get("bias", {}).get("mean_toward_camera")
    out["center_bias"] = bias
    return out
