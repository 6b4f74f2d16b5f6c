"""Which lag rule gives grades of the same median cost the same verdict: a small simulation.

Usage::

    python bench/verdict_rule.py RESULTS.json [...] [--grades 200] [--frame-noise 0.08]
        [--grade-noise 0.10] [--seed 1]

From each grade's recorded per-frame costs (the lag check's details in ``results.json``: the
measured costs, the reference's stretch, the modelled seconds, the skipped frames), grades of
the same node are simulated at levels that sweep its cost across the full point's and the half
point's edge: each grade's measured part is the recorded one times a grade factor (the machine
and load of that grade, lognormal ``--grade-noise``) and a factor a frame (what moves between
frames' medians of runs, lognormal ``--frame-noise``); the modelled part is fixed (it is
elements times the rubric's rate) or, as before it was modelled, noisy like the measured part.
Every simulated grade is judged by ``grader.checks.preprocessing.lag_verdict`` with the check's
20% band, under two rules:

- ``frames``: the playback replays each frame at its own cost (the check before this change);
- ``median``: each frame at the median cost of the frames that ended as it did (answered,
  skipped, published nothing, raised), the rule the check uses now
  (``grader.checks.preprocessing.typical_costs``).

It prints, per rule and world, how many pairs of grades whose medians lie within 1% of each
other got different verdicts, and the band of medians over which both verdicts of a flip occur.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

_RUBRIC = yaml.safe_load((REPO / "rubrics" / "assignment1.yaml").read_text())
LAG = {"simulate_seconds": float(_RUBRIC["timing"]["simulate_seconds"]),
       **next(c["params"] for cat in _RUBRIC["categories"].values() for c in cat["checks"]
              if c["id"] == "lag")}


def _details(path: Path) -> dict[str, Any]:
    doc = json.loads(path.read_text())
    lag = next(t for t in doc["tests"] if "lag" in t.get("tags", []))
    return lag["extra_data"]["details"]


def _verdict(costs: list[float], groups: list[Any], det: dict[str, Any], rule: str) -> float:
    from grader.checks.preprocessing import EDGE, lag_verdict, typical_costs
    from grader.checks.timing import simulate_playback

    played = typical_costs(costs, groups) if rule == "median" else costs
    skipped_at = set(det.get("skipped_frames") or [])
    skipped = [i in skipped_at for i in range(len(costs))]

    def play(factor: float) -> Any:
        return simulate_playback(det["stamps"], [c * factor for c in played],
                                 rate=float(det.get("rate", 0.5)), depth=int(det.get("depth", 10)),
                                 seconds=LAG["simulate_seconds"], skipped=skipped)

    return lag_verdict(play, True, LAG["full_fraction"], LAG["half_fraction"], EDGE)[0]


def _flips(rows: list[tuple[float, float]]) -> tuple[int, int, str]:
    """Pairs within 1% of median that disagree, all such pairs, and where verdicts overlap."""
    rows.sort()
    med = np.array([m for m, _ in rows])
    ver = np.array([v for _, v in rows])
    bad = total = 0
    for i in range(len(rows)):
        j = np.searchsorted(med, med[i] * 1.01, side="right")
        total += j - i - 1
        bad += int(np.sum(ver[i + 1:j] != ver[i]))
    zones = []
    for lo, hi in zip(sorted(set(ver))[:-1], sorted(set(ver))[1:]):
        low_top = med[ver == lo].min() if (ver == lo).any() else None
        high_bottom = med[ver == hi].max() if (ver == hi).any() else None
        if low_top is not None and high_bottom is not None and low_top <= high_bottom:
            zones.append(f"{hi:g}/{lo:g} both at {low_top * 1000:.0f}-{high_bottom * 1000:.0f} ms")
        elif low_top is not None and high_bottom is not None:
            zones.append(f"{hi:g}/{lo:g} cut at {(high_bottom + low_top) / 2 * 1000:.0f} ms")
    return bad, total, "; ".join(zones) or "one verdict"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("results", nargs="+", type=Path)
    ap.add_argument("--grades", type=int, default=200, help="simulated grades a level")
    ap.add_argument("--frame-noise", type=float, default=0.08)
    ap.add_argument("--grade-noise", type=float, default=0.10)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    from grader.checks.timing import scaled_costs

    rng = np.random.default_rng(args.seed)
    print(f"{'grade':<28} {'world':<9} {'rule':<7} {'pairs within 1%':>16} {'differ':>7}  "
          "where the verdict flips (simulated medians)")
    for path in args.results:
        det = _details(path)
        stretch = float(det.get("stretch") or 1.0)
        measured = np.array(scaled_costs(det["durations"], stretch))
        modelled = np.array(det.get("modelled") or [0.0] * len(measured))
        groups = det.get("groups") or [0] * len(measured)
        total = measured + modelled
        # Levels that put the median from 0.7 s to 2.9 s: across both thresholds' edges.
        levels = np.linspace(0.7, 2.9, 45) / float(np.median(total))
        for world in ("modelled", "measured"):
            rows: dict[str, list[tuple[float, float]]] = {"frames": [], "median": []}
            for s in levels:
                for _ in range(args.grades // len(levels) + 1):
                    g = rng.lognormal(0.0, args.grade_noise)
                    e = rng.lognormal(0.0, args.frame_noise, len(total))
                    m = modelled * s
                    if world == "measured":  # the setter's check timed, as before this change
                        m = m * g * rng.lognormal(0.0, args.frame_noise, len(total))
                    costs = list(measured * s * g * e + m)
                    med = float(np.median(costs))
                    for rule in rows:
                        rows[rule].append((med, _verdict(costs, groups, det, rule)))
            for rule, got in rows.items():
                bad, pairs, zone = _flips(got)
                print(f"{path.parent.name[:28]:<28} {world:<9} {rule:<7} {pairs:>16} "
                      f"{bad / max(1, pairs):>7.1%}  {zone}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
