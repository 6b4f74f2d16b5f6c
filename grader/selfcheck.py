"""``grader check [PATH]``: a student's self-check on the public checks and public recordings."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any, TextIO

import yaml

from grader.errors import GraderError
from grader.rubric import Rubric, RubricError, load_rubric
from grader.yamlfile import load_yaml

EXIT_OK, EXIT_USAGE, EXIT_FAULT = 0, 2, 3
OUTPUT_LINES = 8  # lines of each failed check's explanation printed
FRAME_LINES = 5  # frames that lost points named under the report's path
WHY_CHARS = 160  # of a frame's why on the terminal (the report has all of it)
CACHE_CAP = "2x"  # the cache pruned after a check: twice the recordings it serves

# What to look at first when a check fails; the check's own output says what was measured.
HINTS = {
    "box_filter": "keep the points with box_min <= (x, y, z) <= box_max from your config, and "
                  "drop NaN points; publish that stage before downsampling",
    "voxel_grid": "one output point per occupied voxel: key points by floor(p / voxel_size) "
                  "and average the points (and colours) that share a key",
    "lag": "vectorise with NumPy: no Python loop over points, no struct.unpack per point, "
           "no read_points into lists; time your callback on a full 1280x720 frame",
    "plane_removal": "fit planes with RANSAC on the downsampled cloud, accept only those whose "
                     "normal is near ±y (floor, ceiling, table) and remove their inliers",
    "cylinder_f1": "the axis is one radius behind the surface along the normal, not on a "
                   "surface point; check the radius you report against the configured 5.5 cm",
    "rgb_to_hsv": "compare your rgb_to_hsv with colorsys.rgb_to_hsv on a few colours: H in "
                  "degrees [0, 360), S and V in [0, 1]",
    "color_labels": "classify on the mean hue of the cylinder's inlier points; real colours are "
                    "washed out (low saturation), so widen the hue ranges",
    "stage_clouds": "publish each stage as a PointCloud2 in the input's frame_id with "
                    "point_step matching the fields and len(data) == row_step * height",
    "markers": "publish CYLINDER markers in the input frame, upright (the skeleton's "
               "quaternion x = w = 0.7071), one per detected cylinder",
}


def hidden_recordings(rubric: Rubric) -> list[str]:
    """Recordings the rubric keeps for the real grade (key ``hidden_recordings``)."""
    try:
        doc = load_yaml(Path(rubric.path).read_text("utf-8")) or {}
    except (OSError, yaml.YAMLError):
        return []
    return [str(n) for n in doc.get("hidden_recordings") or []]


def public_rubric(rubric: Rubric) -> Rubric:
    """The rubric as the self-check runs it: public checks and public recordings only.

    A check marked ``self_check`` runs too, as a public one (the graded results keep it hidden
    until published). A category left without checks is dropped, so nothing names what the
    real grade hides.
    """
    hidden = set(hidden_recordings(rubric))
    cats = []
    for cat in rubric.categories:
        checks = [c if c.public else dataclasses.replace(c, public=True)
                  for c in cat.checks if c.public or c.self_check]
        if checks:
            cats.append(dataclasses.replace(cat, checks=checks,
                                            max_score=sum(c.points for c in checks)))
    return dataclasses.replace(
        rubric, recordings=[r for r in rubric.recordings if r not in hidden], categories=cats)


def public_rubric_doc(doc: dict[str, Any]) -> dict[str, Any]:
    """A rubric YAML document with hidden checks, emptied categories and hidden recordings
    removed (what the student edition ships); ``self_check`` checks stay, as public ones.

    Args:
        doc: The parsed rubric YAML.

    Returns:
        A new document.
    """
    out = dict(doc)
    hidden = set(doc.get("hidden_recordings") or [])
    out.pop("hidden_recordings", None)
    out["recordings"] = [r for r in doc.get("recordings") or [] if r not in hidden]
    cats = {}
    for cat_id, cat in (doc.get("categories") or {}).items():
        checks = [_as_public(c) for c in cat.get("checks") or []
                  if c.get("public", True) or c.get("self_check")]
        if checks:
            cats[cat_id] = {**cat, "checks": checks,
                            "max_score": sum(float(c["points"]) for c in checks)}
    out["categories"] = cats
    return out


def _as_public(chk: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in chk.items() if k != "self_check"}
    out["public"] = True
    return out


def print_check_summary(results: dict[str, Any], rubric: Rubric, stream: TextIO) -> None:
    """Per category: what passed, and for what did not, the check's explanation and a hint.

    Args:
        results: The self-check's results document.
        rubric: The rubric run (for category titles and order).
        stream: Where to print.
    """
    w = stream.write
    tests = [t for t in results.get("tests", []) if t.get("visibility", "visible") == "visible"]
    by_cat: dict[str, list[dict]] = {}
    for t in tests:
        by_cat.setdefault((t.get("tags") or ["?"])[0], []).append(t)
    for cat in rubric.categories:
        items = by_cat.get(cat.id)
        if not items:
            continue
        got = sum(float(t.get("score", 0)) for t in items)
        top = sum(float(t.get("max_score", 0)) for t in items)
        bonus = " (bonus)" if cat.bonus and "bonus" not in cat.title.lower() else ""
        w(f"\n{cat.title}{bonus}: {got:g} / {top:g}\n")
        for t in items:
            ok = t.get("status") == "passed"
            w(f"  [{'pass' if ok else 'FAIL'}] {t['name']} ({t['score']:g}/{t['max_score']:g})\n")
            if ok:
                continue
            for line in str(t.get("output", "")).splitlines()[:OUTPUT_LINES]:
                w(f"      {line}\n")
            check = (t.get("tags") or ["", ""])[-1]
            details = (t.get("extra_data") or {}).get("details") or {}
            hint = HINTS.get(check)
            if check == "rgb_to_hsv" and details.get("used_for_labels") is False:
                hint = ("your conversion is fine; use it to label the cylinders your node "
                        "publishes (marker ns, text or colour)")
            if hint and "Hint:" not in str(t.get("output", "")):
                w(f"      Hint: {hint}.\n")
    for d in results.get("extra_data", {}).get("deductions", []):
        w(f"\nDeduction: {d.get('points', 0):g} — {d.get('reason', '')}\n")


def _resolution(extra: dict[str, Any]) -> str:
    """``1280x720`` (or each size graded) from results.json's recordings."""
    sizes = sorted({f"{r.get('width')}x{r.get('height')}"
                    for r in (extra.get("recordings") or {}).values()})
    return ", ".join(sizes) or "no resolution"


def print_frames(out: Path, stream: TextIO, shown: int = FRAME_LINES) -> None:
    """Say what the report pictures and which frames cost what (the report's ledger).

    Args:
        out: The self-check's output folder (its ``report-data.json`` holds the pictures and
            the ledger of what each frame cost).
        stream: Where to print.
        shown: Frames that lost points listed by name.
    """
    from grader.report.render import REPORT_DATA

    try:
        view = json.loads((out / REPORT_DATA).read_text("utf-8"))
        pics = view.get("pictures") or {}
        ledger = view.get("ledger") or {}
    except (OSError, ValueError, AttributeError):
        return
    lost, rest = pics.get("lost") or [], pics.get("rest") or []
    frames = [f for f in ledger.get("frames") or [] if isinstance(f, dict)]
    if not (lost or rest or frames):
        return
    stream.write(f"         {len(lost) + len(rest)} frame(s) pictured as your camera saw them, "
                 "with the truth, your markers and what you removed drawn on")
    if not frames:
        stream.write("; none lost points.\n")
        return
    stream.write(f"; {len(frames)} lost points (costliest first, each its share of the "
                 "points lost):\n")
    for f in frames[:shown]:
        costs = f.get("costs") or []
        why = costs[0].get("why", "") if costs else ""
        name = costs[0].get("name", "") if costs else ""
        if len(why) > WHY_CHARS:
            why = why[: WHY_CHARS - 1].rsplit(" ", 1)[0] + " …"
        stream.write(f"           {f.get('recording')} frame {f.get('frame')} "
                     f"(-{float(f.get('lost') or 0):.2f}): {name}: {why}\n")
    if len(frames) > shown:
        stream.write(f"           (and {len(frames) - shown} more in the report)\n")


def _prune_cache(stream: TextIO) -> None:
    """Keep a student's cache within twice the recordings it serves (``$GRADER_CACHE_MAX``
    sets another cap, ``0`` none): the next check remakes what was dropped."""
    from grader.cache import mb, prune_after_grade

    res = prune_after_grade(CACHE_CAP)
    if res is not None and res.removed:
        stream.write(f"cache: {mb(res.before)} -> {mb(res.after)} (kept within {mb(res.cap)}; "
                     "`grader cache` shows it)\n")


def cli_check(args: argparse.Namespace) -> int:
    """``grader check [PATH] [--out DIR] [--quick]``: the public checks on the public
    recordings (1280x720; the bundled 320x180 copies with ``--quick``)."""
    from grader.run import GradeOptions, grade

    src = Path(args.path)
    if not src.exists():
        print(f"grader check: {src}: no such file or folder", file=sys.stderr)
        return EXIT_USAGE
    try:
        rubric = public_rubric(load_rubric(getattr(args, "rubric", None)))
    except RubricError as exc:
        print(f"grader check: {exc}", file=sys.stderr)
        return EXIT_USAGE
    out = Path(args.out)
    opts = GradeOptions(submission=src, out=out, rubric=rubric, public_only=True,
                        quick=bool(getattr(args, "quick", False)), label=src.resolve().name)
    try:
        graded = grade(opts)
    except GraderError as exc:
        print(f"grader check: {exc}", file=sys.stderr)
        return EXIT_FAULT
    res = graded.results
    extra = res.get("extra_data", {})
    stream = sys.stdout
    stream.write(f"Self-check of {extra.get('graded_file') or src}\n")
    if graded.grader_fault:
        stream.write(res.get("output", "") + "\n")
    else:
        first = str(res.get("output", "")).splitlines()[:2]
        for line in first:
            if line.startswith(("Your node", "The run")):
                stream.write(line + "\n")
        print_check_summary(res, rubric, stream)
    public_total = sum(c.points for cat in rubric.categories if not cat.bonus for c in cat.checks)
    bonus_total = sum(c.points for cat in rubric.categories if cat.bonus for c in cat.checks)
    nrec = len(extra.get("recordings") or {})
    stream.write(
        f"\nPublic checks: {res.get('score', 0):g} of {public_total:g} points"
        + (f" (+{bonus_total:g} bonus)" if bonus_total else "")
        + f", on {nrec} public recording(s) at {_resolution(extra)}.\nThis is a self-check, not "
        "your grade: the real grade runs more checks, on more recordings, with the reference's "
        "timing.\n"
    )
    _prune_cache(stream)
    report = out / "report.html"
    stream.write(f"results: {graded.results_path}\n")
    if report.exists():
        stream.write(f"report:  {report}\n")
        print_frames(out, stream)
    return EXIT_FAULT if graded.grader_fault else EXIT_OK
