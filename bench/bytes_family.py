"""Whether nodes that share one bytes-publishing callback get one lag verdict, grade after grade.

Usage::

    python bench/bytes_family.py [--conditions idle busy] [--nodes 14] [--before DIR]
        [--full] [--json out.json]

The family: example submissions of ``fixtures/submissions/variants`` with one bug that does not
touch the callback's speed (a centre, a colour, a name, a return convention), each with every
stage cloud's data assigned as ``bytes`` (``make_variants.BYTES_DATA``, the common student
form: under Humble most of the callback is the setter's per-byte check, charged at the
rubric's rate). They are graded one after another by the real ``grader run`` under each
condition of ``bench/timing_stability.py`` (``idle``; ``busy``: two spinning processes beside),
and the bench prints each grade's lag verdict, its scaled median (what the verdict rests on),
the modelled share of it and the grade's time, then whether the verdict was one and how far the
scaled medians spread. ``--before DIR`` grades each node with the code exported to DIR too,
right after the current code's grade, for the grade time before and after (the old code's
verdicts rest on its measured setters). The recordings are graded at 320x180 (``--quick``)
unless ``--full``; the timing frames are always 1280x720.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))
sys.path.insert(0, str(REPO / "fixtures" / "submissions" / "variants"))

# Single bugs away from the callback's speed: each publishes the same stage clouds as the
# reference (box, voxels, planes removed) and differs in a centre, colour, name or convention.
FAMILY = ("bug_surface_axis", "bug_mean_center", "bug_identity_orientation", "bug_red_pink",
          "name_renamed", "name_helpers", "name_topics", "label_colour_only", "label_text_only",
          "label_ns_only", "ret_plane_model_mask", "ret_plane_points_mask",
          "ret_cyl_found_mask_axis", "ret_hsv_unit")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--conditions", nargs="+", default=["idle", "busy"],
                    choices=["idle", "busy", "quota"])
    ap.add_argument("--nodes", type=int, default=len(FAMILY), help="the first N of the family")
    ap.add_argument("--before", type=Path, help="an export of the code to compare with")
    ap.add_argument("--full", action="store_true", help="the recordings at 1280x720 too")
    ap.add_argument("--json", type=Path, help="also write every grade here")
    args = ap.parse_args(argv)

    import make_variants
    from timing_stability import Condition, _grade, _python_for, _rubric

    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bytes-family-") as name:
        tmp = Path(name)
        rubric = _rubric(tmp, None)
        codes = {"after": REPO} if args.before is None else {"after": REPO,
                                                             "before": args.before.resolve()}
        pythons = {k: _python_for(v, tmp) for k, v in codes.items()}
        subs = {n: make_variants.build(n, tmp / "subs", also=(make_variants.BYTES_DATA,))
                for n in FAMILY[: args.nodes]}
        print(f"{'node':<26} {'code':<6} {'cond':<5} {'lag':>4} {'share':>6} {'scaled':>7} "
              f"{'model':>6} {'model%':>6} {'grade s':>7} {'load':>5}", flush=True)
        k = 0
        for cond_name in args.conditions:
            for node, sub in subs.items():
                for code_name, code in codes.items():
                    k += 1
                    with Condition(cond_name, tmp) as cond:
                        row = _grade(pythons[code_name], code, sub, tmp / f"out{k}", rubric,
                                     not args.full, cond, None)
                    shutil.rmtree(tmp / f"out{k}", ignore_errors=True)
                    row.update(node=node, code=code_name, cond=cond_name)
                    rows.append(row)
                    print(f"{node:<26} {code_name:<6} {cond_name:<5} {row['lag']:>4} "
                          f"{row['share']:>6.1%} {row['scaled'] * 1000:>7.0f} "
                          f"{row['modelled'] * 1000:>6.0f} {row['modelled_share']:>6.0%} "
                          f"{row['seconds']:>7} {row['load']:>5}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    _report(rows, list(codes), args.conditions)
    return 0


def _report(rows: list[dict[str, Any]], codes: list[str], conditions: list[str]) -> None:
    """Per code: the verdicts, how far the scaled medians spread, the grade times."""
    print()
    for code_name in codes:
        mine = [r for r in rows if r["code"] == code_name]
        scaled = [r["scaled"] for r in mine]
        print(f"{code_name}: {len(mine)} grades, lag verdicts {sorted({r['lag'] for r in mine})}; "
              f"scaled median {min(scaled) * 1000:.0f}-{max(scaled) * 1000:.0f} ms "
              f"({(max(scaled) - min(scaled)) / min(scaled):.0%} apart); modelled share "
              f"{np.median([r['modelled_share'] for r in mine]):.0%}; grade time median "
              f"{np.median([r['seconds'] for r in mine]):.0f} s")
        for cond_name in conditions:
            c = [r for r in mine if r["cond"] == cond_name]
            print(f"  {cond_name}: verdicts {sorted({r['lag'] for r in c})}, scaled median "
                  f"{np.median([r['scaled'] for r in c]) * 1000:.0f} ms, grade time median "
                  f"{np.median([r['seconds'] for r in c]):.0f} s, load "
                  f"{min(r['load'] for r in c):.2f}-{max(r['load'] for r in c):.2f}")


if __name__ == "__main__":
    raise SystemExit(main())
