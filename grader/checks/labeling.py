"""Semantic labelling: rgb_to_hsv against colorsys, cylinder colour labels, the pink bonus."""

from __future__ import annotations

import colorsys
from collections import Counter
from typing import Any

import numpy as np

from grader.checks.base import CheckContext, CheckResult, register
from grader.checks.conventions import HsvAgreement, hsv_agreement, hsv_triples, probe_seed
from grader.checks.cylinders import RecordingMatches, match_recordings
from grader.checks.matching import FrameMatch, run_problem
from grader.evidence import ProbeResult, ProbeSpec

CATEGORY = "semantic_labeling"
HSV_METHODS = ["rgb_to_hsv", "rgb2hsv", "convert_rgb_to_hsv", "to_hsv", "hsv"]
# Probe names, in the order they are preferred when several agree equally.
HSV_SCALAR, HSV_MODULE, HSV_ARRAYS, HSV_MATRIX, HSV_MATRIX_255 = (
    "rgb_to_hsv",
    "rgb_to_hsv_module",
    "rgb_to_hsv_arrays",
    "rgb_to_hsv_matrix",
    "rgb_to_hsv_matrix_255",
)
# One colour a call as one (3,) array, in [0, 1] or 0-255 (``rgb_to_hsv(rgb)``), on the
# pipeline and on the module functions: a helper that takes one triple reads as written.
HSV_TRIPLE, HSV_TRIPLE_MODULE, HSV_TRIPLE_255, HSV_TRIPLE_255_MODULE = (
    "rgb_to_hsv_triple",
    "rgb_to_hsv_triple_module",
    "rgb_to_hsv_triple_255",
    "rgb_to_hsv_triple_255_module",
)
HSV_PROBES = (HSV_SCALAR, HSV_MODULE, HSV_ARRAYS, HSV_MATRIX, HSV_MATRIX_255, HSV_TRIPLE,
              HSV_TRIPLE_MODULE, HSV_TRIPLE_255, HSV_TRIPLE_255_MODULE)
# How each probe called the function, as the report says it.
HSV_CALLED = {
    HSV_SCALAR: "one colour per call",
    HSV_MODULE: "one colour per call (module function)",
    HSV_ARRAYS: "vectorized, three arrays r, g, b",
    HSV_MATRIX: "vectorized, one (N, 3) array",
    HSV_MATRIX_255: "vectorized, one (N, 3) array of 0–255 values",
    HSV_TRIPLE: "one colour per call as one (3,) array in [0, 1]",
    HSV_TRIPLE_MODULE: "one colour per call as one (3,) array in [0, 1] (module function)",
    HSV_TRIPLE_255: "one colour per call as one (3,) array of 0–255 values",
    HSV_TRIPLE_255_MODULE: "one colour per call as one (3,) array of 0–255 values (module function)",
}
HSV_DEFAULTS: dict[str, Any] = {
    "samples": 1000,
    "hue_tolerance_deg": 0.5,
    "sv_tolerance": 0.005,
    "agree_fraction": 0.99,
}
LABEL_DEFAULTS: dict[str, Any] = {
    "match_distance": 0.10,
    "accuracy_for_full": 0.9,
    "min_visible_points": 200,
}
PINK_DEFAULTS: dict[str, Any] = {
    "fraction": 0.70,
    "match_distance": 0.10,
    "min_visible_points": 200,
}
RGB = ("red", "green", "blue")
N_FIXED = 18  # edge-case colours at the head of every probe, whatever the seed


def hsv_probe_colors(seed: int, samples: int = 1000) -> np.ndarray:
    """The colours sent to rgb_to_hsv: edge cases first, then seeded 8-bit colours.

    Args:
        seed: Seeds the random colours.
        samples: How many colours in all.

    Returns:
        (samples, 3) floats in [0, 1], each a multiple of 1/255 (as decoded from a cloud).
    """
    fixed = np.array(
        [
            [0, 0, 0], [255, 255, 255], [128, 128, 128], [255, 0, 0], [0, 255, 0], [0, 0, 255],
            [255, 255, 0], [0, 255, 255], [255, 0, 255], [255, 128, 0], [200, 10, 60], [60, 200, 10],
            [10, 60, 200], [255, 192, 203], [180, 150, 160], [150, 160, 145], [100, 110, 190], [1, 0, 0],
        ],
        dtype=float,
    )  # fmt: skip
    assert len(fixed) == N_FIXED
    rng = np.random.default_rng(seed)
    rand = rng.integers(0, 256, size=(max(samples - len(fixed), 0), 3)).astype(float)
    return (np.vstack([fixed, rand])[:samples]) / 255.0


def hsv_probes(seed: int, samples: int = 1000) -> list[ProbeSpec]:
    """Probes of rgb_to_hsv: scalar calls (pipeline method and module function), three
    vectorized variants (three arrays; one (N, 3) array in [0, 1]; the same in 0–255, as a
    helper that takes colours straight from the cloud's bytes reads them), and one (3,) array
    a call, in [0, 1] and in 0–255 (pipeline and module function each).

    Args:
        seed: The rubric's seed (the check rebuilds the input from ``CheckContext.seed``).
        samples: ``params.samples``.

    Returns:
        Nine probes; the check reads whichever agrees best.
    """
    rgb = hsv_probe_colors(seed, samples)
    calls = [[float(r), float(g), float(b)] for r, g, b in rgb]
    # Small arrays in calls travel inline (protocol.encode_probe_args), not as a file each.
    triples = [[np.array(c, dtype=np.float64)] for c in calls]
    triples_255 = [[np.array(c, dtype=np.float64) * 255.0] for c in calls]
    return [
        ProbeSpec(HSV_SCALAR, list(HSV_METHODS), target="pipeline", seed=seed, calls=calls),
        ProbeSpec(HSV_MODULE, list(HSV_METHODS), target="module", seed=seed, calls=calls),
        ProbeSpec(
            HSV_ARRAYS,
            list(HSV_METHODS),
            args=[rgb[:, 0].copy(), rgb[:, 1].copy(), rgb[:, 2].copy()],
            target="pipeline",
            seed=seed,
        ),
        ProbeSpec(HSV_MATRIX, list(HSV_METHODS), args=[rgb.copy()], target="pipeline", seed=seed),
        ProbeSpec(HSV_MATRIX_255, list(HSV_METHODS), args=[rgb * 255.0], target="pipeline",
                  seed=seed),
        ProbeSpec(HSV_TRIPLE, list(HSV_METHODS), target="pipeline", seed=seed, calls=triples),
        ProbeSpec(HSV_TRIPLE_MODULE, list(HSV_METHODS), target="module", seed=seed,
                  calls=triples),
        ProbeSpec(HSV_TRIPLE_255, list(HSV_METHODS), target="pipeline", seed=seed,
                  calls=triples_255),
        ProbeSpec(HSV_TRIPLE_255_MODULE, list(HSV_METHODS), target="module", seed=seed,
                  calls=triples_255),
    ]


def colorsys_hsv(rgb: np.ndarray) -> np.ndarray:
    """Python's colorsys HSV with H in degrees."""
    out = np.array([colorsys.rgb_to_hsv(*map(float, c)) for c in rgb]).reshape(-1, 3)
    out[:, 0] *= 360.0
    return out


def _fmt(rgb: np.ndarray) -> str:
    return "(" + ", ".join(f"{c:.3f}" for c in rgb) + ")"


def _worst(
    a: HsvAgreement, rgb: np.ndarray, truth: np.ndarray, got: np.ndarray, k: int = 5
) -> list[dict[str, Any]]:
    bad = np.flatnonzero(~a.agree)
    if len(bad) == 0:
        return []
    err = np.nan_to_num(a.hue_err[bad] / max(a.hue_tol, 1e-9), nan=0.0) + np.nan_to_num(
        np.maximum(a.s_err[bad], a.v_err[bad]) / max(a.sv_tol, 1e-9), nan=1e9
    )
    order = bad[np.argsort(-err, kind="stable")][:k]
    return [
        {
            "rgb": [round(float(x), 4) for x in rgb[i]],
            "expected_hsv": [round(float(x), 4) for x in truth[i]],
            "returned": [None if not np.isfinite(x) else round(float(x), 4) for x in got[i]],
        }
        for i in order
    ]


@register("rgb_to_hsv")
def rgb_to_hsv(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """Full point when the student's rgb_to_hsv agrees with colorsys on ≥ 99% of the colours.

    Args:
        ctx: The run (its rgb_to_hsv probes).
        params: ``samples``, ``hue_tolerance_deg``, ``sv_tolerance``, ``agree_fraction``,
            ``seed``, ``points``.

    Returns:
        The result.
    """
    params = {**HSV_DEFAULTS, **(params or {})}
    max_score = float(params.get("points", 1.0))
    name = "rgb_to_hsv agrees with colorsys"
    n = int(params["samples"])
    ht, st, need = (
        float(params["hue_tolerance_deg"]),
        float(params["sv_tolerance"]),
        float(params["agree_fraction"]),
    )
    measured = (
        f"Measured: your rgb_to_hsv called on {n} seeded colours (components in [0, 1]) against Python's colorsys "
        f"(H in degrees, S and V in [0, 1]); a colour agrees when H is within {ht:g}° (circularly; any H for a grey) "
        f"and S and V within {st:g}. Full marks when at least {need:.0%} agree."
    )
    review: list[dict[str, Any]] = []
    problem = run_problem(ctx.run)
    if problem:
        return CheckResult(
            "rgb_to_hsv", CATEGORY, name, 0.0, max_score, f"{problem} {measured} Score 0."
        )
    rgb = hsv_probe_colors(probe_seed(ctx, params), n)
    truth = colorsys_hsv(rgb)
    tried: list[str] = []
    best: tuple[HsvAgreement, str, ProbeResult, np.ndarray] | None = None
    for pname in HSV_PROBES:
        pr = ctx.run.probes.get(pname)
        if pr is None:
            continue
        if not pr.ok:
            tried.append(
                f"{pname} ({pr.method or 'rgb_to_hsv'}): {pr.error.short() if pr.error else pr.note or 'failed'}"
            )
            continue
        got = hsv_triples(pr.value, n)
        if got is None or len(got) != n:
            tried.append(
                f"{pname} ({pr.method}): returned something that is not {n} (h, s, v) triples"
            )
            continue
        a = hsv_agreement(got, truth, ht, st)[0]
        if best is None or a.fraction > best[0].fraction:
            best = (a, pname, pr, got)
    details: dict[str, Any] = {"samples": n, "tried": tried}
    if best is None:
        why = (
            "; ".join(tried) if tried else "no rgb_to_hsv probe was run (no such method was found)"
        )
        review.append({"item": "rgb_to_hsv", "why": why})
        return CheckResult(
            "rgb_to_hsv",
            CATEGORY,
            name,
            0.0,
            max_score,
            f"{measured}\nYour rgb_to_hsv could not be checked: {why}. Score 0 (a TA will look).",
            details,
            review,
        )
    a, pname, pr, got = best
    ok = a.fraction >= need
    # The skeleton ships a working rgb_to_hsv: the point is for a conversion the node uses to
    # label what it finds, so a node that never publishes a cylinder cannot earn it.
    from grader.checks.ros_integration import cylinder_markers

    used = bool(cylinder_markers(ctx))
    score = max_score if ok and used else 0.0
    how = HSV_CALLED[pname]
    found = pr.note.split(" on ", 1)[1].split(";", 1)[0] if " on " in pr.note else ""
    interp = [{"item": f"{pr.method} return value", "read_as": a.convention, "called": how,
               "found": found}]
    details.update(
        {
            "probe": pname,
            "method": pr.method,
            "found": found,
            "convention": a.convention,
            "agree_fraction": round(a.fraction, 4),
            "worst": _worst(a, rgb, truth, got),
        }
    )
    lines = [measured, f"Called {pr.method}" + (f" (found as the {found})" if found else "")
             + f" {how}; its values read as {a.convention}."]
    if a.convention != "degrees, S and V in [0, 1] (the skeleton's)":
        lines.append(
            f"The skeleton leaves room for this scale, so it costs nothing; it was converted before comparing (tolerance H {a.hue_tol:g}°, S/V {a.sv_tol:.4f})."
        )
    lines.append(
        f"{a.fraction:.1%} of the colours agree (need {need:.0%}): score {score:g} of {max_score:g}."
    )
    if ok and not used:
        lines.append(
            "The conversion agrees, but your node published no cylinder to label with it (the "
            "skeleton provides rgb_to_hsv; the point is for using it to label detections)."
        )
    details["used_for_labels"] = used
    if not ok and n > N_FIXED and a.agree[:N_FIXED].all() and a.agree[N_FIXED:].mean() < 0.5:
        # The fixed colours (seed-free) agree and the seeded ones do not: the probe was most
        # likely built with another seed than this check regenerated. A grader fault.
        review.append(
            {
                "item": "rgb_to_hsv",
                "why": "the seed-free colours agree but the seeded ones do not: check that params.seed matches the probe's seed",
            }
        )
    if not ok:
        # A function written for 0–255 input returns V about 255 times too small.
        v_scaled = got[:, 2] * 255.0
        if np.mean(np.abs(v_scaled - truth[:, 2]) <= st) > need:
            review.append(
                {
                    "item": "rgb_to_hsv",
                    "why": "the values look right for input in 0–255: the function divides by 255 itself",
                }
            )
            lines.append(
                "Your V comes out 255 times too small, as if the function expects colours in 0–255; a TA will look."
            )
        lines.append(
            "Worst disagreements (rgb → expected H, S, V vs yours): "
            + "; ".join(
                f"{_fmt(np.array(w['rgb']))} → {w['expected_hsv']} vs {w['returned']}"
                for w in details["worst"]
            )
            + "."
        )
    if tried and not ok:
        lines.append("Other calls that failed: " + "; ".join(tried) + ".")
    return CheckResult(
        "rgb_to_hsv", CATEGORY, name, score, max_score, "\n".join(lines), details, review, interp
    )


# ----------------------------------------------------------------------------- labels


def _label_rank(frames: list[FrameMatch]) -> tuple[int, int, int]:
    correct = matched = 0
    for fm in frames:
        for m in fm.scored_matches:
            matched += 1
            correct += fm.detections[m.det].label == fm.truth[m.truth].color
    return (-correct, -matched, sum(len(fm.detections) for fm in frames))


def _loose(params: dict[str, Any]) -> dict[str, Any]:
    """Matching for labels: any match within match_distance, accurate or not."""
    p = dict(params)
    p.update(full_center=np.inf, full_radius=np.inf, half_center=np.inf, half_radius=np.inf)
    return p


def _source_note(rms: list[RecordingMatches], colors: tuple[str, ...]) -> str:
    c = Counter(
        fm.detections[m.det].label_source
        for rm in rms
        for fm in rm.frames
        for m in fm.scored_matches
        if fm.truth[m.truth].color in colors
    )
    names = {
        "ns": "the marker's ns",
        "text": "the marker's text",
        "text-marker": "a text marker beside it",
        "colour": "the marker's colour",
        "none": "nowhere (unreadable)",
    }
    return ", ".join(f"{names.get(k, k)} for {v}" for k, v in sorted(c.items()))


@register("color_labels")
def color_labels(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """Score the labels of matched red, green and blue cylinders.

    Args:
        ctx: The run and the truth.
        params: ``match_distance``, ``accuracy_for_full``, ``min_visible_points``, ``points``.

    Returns:
        The result: ``points × min(1, accuracy / accuracy_for_full)``.
    """
    params = {**LABEL_DEFAULTS, **(params or {})}
    max_score = float(params.get("points", 2.0))
    name = "Red, green and blue cylinders labelled correctly"
    acc_full = float(params["accuracy_for_full"])
    measured = (
        f"Measured: for every red, green or blue cylinder your node detected (a marker within {params['match_distance'] * 100:.0f} cm "
        "in x–z, however accurate), whether its label names the right colour. A label is read from the marker's ns or text, "
        "else a text marker within 10 cm, else the marker's colour. "
        f"Full marks at {acc_full:.0%} correct."
    )
    problem = run_problem(ctx.run)
    if problem:
        return CheckResult(
            "color_labels", CATEGORY, name, 0.0, max_score, f"{problem} {measured} Score 0."
        )
    rms, notes = match_recordings(ctx, _loose(params), rank=_label_rank)
    review: list[dict[str, Any]] = []
    rows, wrong, doubtful = [], [], []
    correct = total = 0
    for rm in rms:
        for fm in rm.frames:
            for m in fm.scored_matches:
                color = fm.truth[m.truth].color
                if color not in RGB:
                    continue
                d = fm.detections[m.det]
                ok = d.label == color
                total += 1
                correct += ok
                rows.append(
                    {
                        "recording": rm.name,
                        "frame": fm.index,
                        "truth": color,
                        "label": d.label,
                        "source": d.label_source,
                        "how": d.label_note,
                        "correct": ok,
                    }
                )
                if not ok:
                    wrong.append(
                        f"{rm.name} frame {fm.index}: the {color} cylinder labelled {d.label or 'nothing readable'} ({d.label_note})"
                    )
                if d.ambiguous:
                    doubtful.append((rm.name, fm.index, color, d, ok))
    details: dict[str, Any] = {
        "labels": rows,
        "correct": correct,
        "matched": total,
        "topics": {rm.name: rm.topic for rm in rms},
    }
    interp = (
        [{"item": "cylinder labels", "read_as": f"read from {_source_note(rms, RGB)}"}]
        if total
        else []
    )
    if not rms:
        review.append({"item": "color_labels", "why": "no graded recording had truth frames"})
        text = f"{measured}\nNo graded recording has truth frames: nothing to judge, score 0 (a TA will look)."
        return CheckResult(
            "color_labels",
            CATEGORY,
            name,
            0.0,
            max_score,
            "\n".join([text, *notes]),
            details,
            review,
            interp,
        )
    if total == 0:
        crashed = [
            f"{rm.name} frame {fm.index}: {fm.error}" for rm in rms for fm in rm.frames if fm.error
        ]
        text = f"{measured}\nNo red, green or blue cylinder was detected, so no label could be checked: score 0."
        if crashed:
            text += " Frames with no result: " + "; ".join(crashed[:6]) + "."
        return CheckResult(
            "color_labels",
            CATEGORY,
            name,
            0.0,
            max_score,
            "\n".join([text, *notes]),
            details,
            review,
            interp,
        )
    acc = correct / total
    score = round(max_score * min(1.0, acc / acc_full if acc_full > 0 else 1.0), 4)
    lines = [
        measured,
        f"{correct} of {total} matched red/green/blue cylinders labelled right ({acc:.0%}): score {max_score:g} × min(1, {acc:.2f} / {acc_full:.2f}) = {score:g}.",
    ]
    if interp:
        lines.append(f"Labels were read from {_source_note(rms, RGB)} detection(s).")
    if wrong:
        lines.append(
            "Wrong: "
            + "; ".join(wrong[:8])
            + (f" (and {len(wrong) - 8} more)" if len(wrong) > 8 else "")
            + "."
        )
    doubtful_wrong = [d for *_x, d, ok in doubtful if not ok]
    if doubtful_wrong:
        # Only worth a TA's look when reading the doubtful labels the other way changes the score.
        alt = round(
            max_score
            * min(1.0, (correct + len(doubtful_wrong)) / total / acc_full if acc_full > 0 else 1.0),
            4,
        )
        if alt > score:
            review.append(
                {
                    "item": "color_labels",
                    "why": f"{len(doubtful_wrong)} wrong label(s) could not be read with confidence "
                    f"(e.g. {doubtful_wrong[0].label_note}); read in the student's favour the score would be {alt:g}",
                }
            )
            lines.append(
                f"{len(doubtful_wrong)} of the wrong labels could not be read with confidence; a TA will look."
            )
    lines.extend(notes)
    return CheckResult(
        "color_labels", CATEGORY, name, score, max_score, "\n".join(lines), details, review, interp
    )


def _pink_rank(frames: list[FrameMatch]) -> tuple[int, int, int]:
    pink = matched = 0
    for fm in frames:
        for m in fm.scored_matches:
            if fm.truth[m.truth].color == "pink":
                matched += 1
                pink += fm.detections[m.det].label == "pink"
    return (-pink, -matched, sum(len(fm.detections) for fm in frames))


@register("pink")
def pink(ctx: CheckContext, params: dict[str, Any]) -> CheckResult:
    """Bonus: the pink cylinder labelled pink in at least ``fraction`` of the frames it is matched.

    Args:
        ctx: The run and the truth.
        params: ``fraction``, ``match_distance``, ``min_visible_points``, ``points``.

    Returns:
        The result (a bonus item: max 1).
    """
    params = {**PINK_DEFAULTS, **(params or {})}
    max_score = float(params.get("points", 1.0))
    name = "Pink cylinder labelled pink"
    need = float(params["fraction"])
    measured = (
        f"Measured: in the frames where your node detected the pink cylinder (a marker within {params['match_distance'] * 100:.0f} cm in x–z), "
        f"the share labelled pink (need at least {need:.0%})."
    )
    problem = run_problem(ctx.run)
    if problem:
        return CheckResult(
            "pink", "pink_bonus", name, 0.0, max_score, f"{problem} {measured} Score 0."
        )
    rms, notes = match_recordings(ctx, _loose(params), rank=_pink_rank)
    review: list[dict[str, Any]] = []
    frames_with_pink = matched = labelled = 0
    rows, doubtful, others = [], [], Counter()
    for rm in rms:
        for fm in rm.frames:
            ids = [i for i, c in enumerate(fm.truth) if c.color == "pink" and fm.eligible[i]]
            if not ids:
                continue
            frames_with_pink += 1
            for m in fm.scored_matches:
                if m.truth not in ids:
                    continue
                d = fm.detections[m.det]
                matched += 1
                labelled += d.label == "pink"
                if d.label != "pink":
                    others[d.label or "nothing readable"] += 1
                if d.ambiguous and d.label != "pink":
                    doubtful.append(d.label_note)
                rows.append(
                    {
                        "recording": rm.name,
                        "frame": fm.index,
                        "label": d.label,
                        "source": d.label_source,
                        "how": d.label_note,
                    }
                )
    details = {
        "frames_with_pink": frames_with_pink,
        "matched": matched,
        "labelled_pink": labelled,
        "labels": rows,
    }
    if frames_with_pink == 0 and ctx.public_only:
        # A self-check on recordings without the pink cylinder: nothing for anyone to look at.
        return CheckResult(
            "pink", "pink_bonus", name, 0.0, max_score,
            f"{measured}\nNo recording checked here shows the pink cylinder: nothing to judge.",
            details,
        )
    if frames_with_pink == 0:
        review.append({"item": "pink", "why": "no graded frame shows the pink cylinder"})
        return CheckResult(
            "pink",
            "pink_bonus",
            name,
            0.0,
            max_score,
            f"{measured}\nNo graded frame shows the pink cylinder: nothing to judge (a TA will look).",
            details,
            review,
        )
    if matched == 0:
        errs = sum(1 for rm in rms for fm in rm.frames if fm.error)
        text = f"{measured}\nThe pink cylinder is in {frames_with_pink} frame(s) but your node never detected it: no bonus."
        if errs:
            text += f" ({errs} frame(s) had no result because the node failed.)"
        return CheckResult(
            "pink", "pink_bonus", name, 0.0, max_score, "\n".join([text, *notes]), details, review
        )
    frac = labelled / matched
    ok = frac >= need
    score = max_score if ok else 0.0
    lines = [
        measured,
        f"Detected in {matched} of {frames_with_pink} frame(s) showing it; labelled pink in {labelled} ({frac:.0%}): {'bonus earned' if ok else 'no bonus'}.",
    ]
    if others:
        lines.append(
            "Other labels it got: "
            + ", ".join(f"{k} ×{v}" for k, v in sorted(others.items()))
            + "."
        )
    if doubtful and not ok:
        review.append(
            {
                "item": "pink",
                "why": f"{len(doubtful)} label(s) of the pink cylinder could not be read with confidence: {doubtful[0]}",
            }
        )
        lines.append(
            "Some labels could not be read with confidence (e.g. a magenta marker); a TA will look."
        )
    lines.extend(notes)
    return CheckResult(
        "pink", "pink_bonus", name, score, max_score, "\n".join(lines), details, review
    )
