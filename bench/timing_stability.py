"""How far a node's lag verdict, measured cost and judged frames move with the machine's load.

Usage::

    python bench/timing_stability.py [--before DIR] [--repeats 5] [--quick] [--timing-frames 8]
        [--conditions idle busy quota batch] [--nodes threshold slow reference] [--json out.json]

Three nodes are graded by the real ``grader run``: the reference; ``threshold``, the reference
plus a fixed CPU cost a callback (a pure-Python loop whose length is fixed once, at the start,
from the reference's measured callback, so the node answers 85-95% of the clouds at 0.5x); and
``slow``, the struct-per-point decoder of ``fixtures/submissions/variants`` (13 to 17 times
the reference's CPU time on a 1280x720 frame, on the half threshold). Each is graded
``--repeats`` times under each condition:

- ``idle``: nothing added (on a shared machine, whatever else runs there; see the load column);
- ``busy``: two processes spinning on the CPU beside the grade;
- ``quota``: the grade in a cgroup v1 ``cpu`` child with a 0.5-vCPU quota (50 ms per 100 ms;
  needs root; the child cgroup is removed afterwards);
- ``batch``: ``grader batch --jobs 2`` grading the node and a slow node beside it.

``--before DIR`` also grades with the code exported to DIR (``git archive main | tar -x -C DIR``),
interleaved grade by grade with this file's code so both see the same load; code other than
the installed one runs from a small venv whose path file puts it first, so its sandbox workers
run it too (run the bench from an export of a commit to keep editing meanwhile).

It prints every grade (lag score; the score the same measurements get with the old 5% edge
band; the share of clouds processed, the median measured cost per timing frame, the scaled
cost the verdict rests on and the share of it modelled (Humble's setter checks charged at the
rubric's rate), the judged frames), then per node and code whether the verdict and the judged frames were the same in
every grade, and how far the median cost moved between conditions.
``--quick`` grades the recordings at 320x180 (the timing frames are always 1280x720) and
``--timing-frames`` shortens the timing run, for a run that fits a shared machine's time.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))
sys.path.insert(0, str(REPO / "fixtures" / "submissions" / "variants"))

CGROUP_CPU = Path("/sys/fs/cgroup/cpu")
# The rubric's lag thresholds and playback length, for verdicts recomputed with another band.
_RUBRIC = yaml.safe_load((REPO / "rubrics" / "assignment1.yaml").read_text())
LAG = {"simulate_seconds": float(_RUBRIC["timing"]["simulate_seconds"]),
       **next(c["params"] for cat in _RUBRIC["categories"].values() for c in cat["checks"]
              if c["id"] == "lag")}
# Of the clouds the threshold node answers at 0.5x: inside the 85-95%, over the full
# point's 1.0 s a frame (a flat backlog), and inside the lag check's edge band (the full point up
# to about 1.28 s) by more than its cost moves between grades (8% in one condition, 17% over
# all: a node placed at 90%, 1.11 s, was measured at 1.15-1.35 s and got 1 or 0.5).
TARGET_SHARE = 0.93
SPIN = "import signal, sys\nsignal.signal(signal.SIGTERM, lambda *a: sys.exit(0))\nwhile True:\n    pass\n"
# The fixed CPU cost added to the reference's callback: a loop of a fixed length (no memory
# traffic, so its CPU time is what the machine's speed makes it).
BURN = '''
def _bench_burn(n={n}):
    acc = 0
    for i in range(n):
        acc += i * i & 7
    return acc
'''


def _python_for(code: Path, tmp: Path) -> str:
    """A Python that imports ``grader`` from ``code``, in the grader and in its workers (the
    sandbox scrubs the worker's environment, so only a venv's path file reaches it)."""
    installed = subprocess.run([sys.executable, "-I", "-c", "import grader; print(grader.__file__)"],
                               capture_output=True, text=True).stdout.strip()
    if installed and Path(installed).resolve().parents[1] == code.resolve():
        return sys.executable  # the code this environment installed (what its workers run)
    from grading_cost import venv_running

    return venv_running(code, tmp)


def _rubric(tmp: Path, timing_frames: int | None) -> Path:
    doc = yaml.safe_load((REPO / "rubrics" / "assignment1.yaml").read_text())
    if timing_frames:
        doc["timing"]["frames"] = timing_frames
    doc["scan_rules"] = str(REPO / "rubrics" / doc["scan_rules"])
    doc["questions"] = str(REPO / "rubrics" / doc["questions"])
    out = tmp / "rubric.yaml"
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


def _burn_per_iteration() -> float:
    """CPU seconds of one iteration of the burn loop here (the least of a few tries)."""
    ns: dict[str, Any] = {}
    exec(BURN.format(n=2_000_000), ns)  # noqa: S102 - the bench's own loop
    best = float("inf")
    for _ in range(5):
        t0 = time.process_time()
        ns["_bench_burn"]()
        best = min(best, time.process_time() - t0)
    return best / 2_000_000


def _target_seconds(stamps: int) -> float:
    """The callback seconds at which a node answers ``TARGET_SHARE`` of the clouds."""
    from grader.checks.timing import simulate_playback

    st = [1765000000_500000000 + i * 500_000_000 for i in range(stamps)]
    lo, hi = 0.5, 3.0
    for _ in range(40):
        mid = (lo + hi) / 2
        p = simulate_playback(st, [mid] * stamps, rate=0.5, depth=10, seconds=60.0)
        lo, hi = (mid, hi) if p.processed_fraction > TARGET_SHARE else (lo, mid)
    return (lo + hi) / 2


def _threshold_node(dest: Path, iterations: int) -> Path:
    src = (REPO / "reference" / "cylinder_node.py").read_text()
    hook = "    def listener_callback(self, msg"
    if hook not in src:
        raise SystemExit("the reference's callback was not found")
    out = dest / "threshold"
    out.mkdir(parents=True, exist_ok=True)
    body = src
    # The burn runs first in the callback, before the reference's own work.
    lines = body.splitlines(keepends=True)
    for k, line in enumerate(lines):
        if line.startswith(hook):
            j = k
            while not lines[j].rstrip().endswith(":"):
                j += 1
            lines.insert(j + 1, "        _bench_burn()\n")
            break
    (out / "cylinder_node.py").write_text(BURN.format(n=iterations) + "".join(lines))
    return out


def _verdict_at(det: dict[str, Any], band: float) -> float | None:
    """The lag verdict these measurements would get with another edge band: the same grade
    judged by the check's own verdict with the rubric's thresholds."""
    from grader.checks.preprocessing import lag_verdict
    from grader.checks.timing import scaled_costs, simulate_playback

    durs, stamps = det.get("durations"), det.get("stamps")
    if not durs or not stamps:
        return None
    # What the check's playback ran (each frame at its group's median), where it says so.
    costs = ((det.get("seconds") or {}).get("typical")
             or scaled_costs(durs, float(det.get("stretch") or 1.0), det.get("modelled")))
    skipped_at = set(det.get("skipped_frames") or [])
    skipped = [i in skipped_at for i in range(len(durs))]

    def play(factor: float) -> Any:
        return simulate_playback(stamps, [c * factor for c in costs],
                                 rate=float(det.get("rate", 0.5)), depth=int(det.get("depth", 10)),
                                 seconds=LAG["simulate_seconds"], skipped=skipped)

    return lag_verdict(play, bool(det.get("did_work")), LAG["full_fraction"],
                       LAG["half_fraction"], band)[0]


def _summary(doc: dict) -> dict[str, Any]:
    """What the bench prints of one results.json."""
    lag = next((t for t in doc["tests"] if "lag" in t.get("tags", [])), None)
    det = (lag or {}).get("extra_data", {}).get("details", {})
    sim = det.get("simulation") or {}
    share = sim.get("answered_fraction", sim.get("processed_fraction"))
    durs = det.get("durations") or []
    extra = doc.get("extra_data", {})
    judged = {}
    for name, rec in sorted((extra.get("recordings") or {}).items()):
        judged[name] = rec.get("frames_run", list(range(int(rec.get("frames", 0)))))
    stretch = float(det.get("stretch") or 1.0)
    measured = det.get("seconds") or {}  # the current code's per-frame wall, CPU and waits
    raw = {k: float(np.median(v)) for k, v in measured.items()
           if k in ("wall", "cpu", "waited") and isinstance(v, list) and v}
    ref = det.get("reference_durations") or []
    from grader.checks.timing import scaled_costs

    # What the verdict rests on: the measured cost after the reference's scaling, plus the
    # modelled (Humble's setter checks at the rubric's rate; none before they were modelled).
    modelled = det.get("modelled") or []
    scaled = float(np.median(scaled_costs(durs, stretch, modelled))) if durs else None
    return {"lag": lag["score"] if lag else None, "lag_5": _verdict_at(det, 0.05), "share": share,
            "raw": raw, "reference": float(np.median(ref)) if ref else None,
            "runs": measured.get("runs"), "spread": measured.get("spread"),
            "cost": float(np.median(durs)) if durs else None,
            "scaled": scaled,
            "modelled": float(np.median(modelled)) if modelled else 0.0,
            "modelled_share": (float(np.median(modelled)) / scaled if modelled and scaled
                               else 0.0),
            "measure": det.get("measure", "wall"), "judged": judged,
            "score": doc.get("score")}


class Condition:
    """Sets up and tears down the load one grade runs under."""

    def __init__(self, name: str, tmp: Path) -> None:
        self.name, self.tmp = name, tmp
        self.spinners: list[subprocess.Popen] = []
        self.cgroup: Path | None = None

    def __enter__(self) -> Condition:
        if self.name == "busy":
            self.spinners = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(2)]
        elif self.name == "quota":
            self.cgroup = CGROUP_CPU / f"timing-bench-{os.getpid()}"
            self.cgroup.mkdir(exist_ok=True)
            (self.cgroup / "cpu.cfs_period_us").write_text("100000")
            (self.cgroup / "cpu.cfs_quota_us").write_text("50000")
        return self

    def preexec(self) -> Any:
        if self.cgroup is None:
            return None
        procs = self.cgroup / "cgroup.procs"
        return lambda: procs.write_text(str(os.getpid()))

    def __exit__(self, *exc: Any) -> None:
        for p in self.spinners:
            p.terminate()
        for p in self.spinners:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if self.cgroup is not None:
            for _ in range(50):  # every process of the grade has left it by now; rmdir may race
                try:
                    self.cgroup.rmdir()
                    break
                except OSError:
                    time.sleep(0.2)


def _grade(python: str, code: Path, sub: Path, out: Path, rubric: Path, quick: bool,
           cond: Condition, beside: Path | None) -> dict[str, Any]:
    env = os.environ | {"PYTHONPATH": str(code)}
    q = ["--quick"] if quick else []
    t0 = time.monotonic()
    load0 = os.getloadavg()[0]
    if cond.name == "batch":
        subs = out / "subs"
        subs.mkdir(parents=True)
        shutil.copytree(sub, subs / "node")
        shutil.copytree(beside, subs / "beside")
        cmd = [python, "-m", "grader.cli", "batch", str(subs), "--out", str(out / "class"),
               "--jobs", "2", "--rubric", str(rubric), "--no-similarity", *q]
        res_path = out / "class" / "node" / "results.json"
    else:
        cmd = [python, "-m", "grader.cli", "run", str(sub), "--out", str(out), "--rubric",
               str(rubric), *q]
        res_path = out / "results.json"
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=code,
                       preexec_fn=cond.preexec())
    if not res_path.is_file():
        raise SystemExit(f"grading failed ({p.returncode}):\n{p.stderr[-3000:]}")
    row = _summary(json.loads(res_path.read_text()))
    row.update(seconds=round(time.monotonic() - t0, 1), load=round(load0, 2))
    return row


def _moved(by: dict[str, float]) -> float:
    """How far the per-condition medians spread: (most - least) / least."""
    return (max(by.values()) - min(by.values())) / min(by.values()) if by else 0.0


def _judged_words(judged: dict[str, list[int]]) -> str:
    return " ".join(f"{k[:12]}:{','.join(map(str, v))}" for k, v in judged.items())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--before", type=Path, help="an export of the code to compare with")
    ap.add_argument("--repeats", type=int, default=5, help="grades per node and condition")
    ap.add_argument("--quick", action="store_true", help="the recordings at 320x180")
    ap.add_argument("--timing-frames", type=int, default=None,
                    help="timing frames in the rubric (default: the rubric's)")
    ap.add_argument("--conditions", nargs="+", default=["idle", "busy", "quota", "batch"],
                    choices=["idle", "busy", "quota", "batch"])
    ap.add_argument("--nodes", nargs="+", default=["threshold", "slow", "reference"],
                    choices=["threshold", "slow", "reference"])
    ap.add_argument("--iterations", type=int, help="the threshold node's loop length "
                    "(default: fixed from the reference's measured callback)")
    ap.add_argument("--json", type=Path, help="also write every grade here")
    args = ap.parse_args(argv)
    if "quota" in args.conditions and not os.access(CGROUP_CPU, os.W_OK):
        raise SystemExit(f"the quota condition needs root and {CGROUP_CPU} (cgroup v1 cpu)")

    import make_variants

    tmp = Path(tempfile.mkdtemp(prefix="timing-stability-"))
    try:
        rubric = _rubric(tmp, args.timing_frames)
        frames = int(yaml.safe_load(rubric.read_text())["timing"]["frames"])
        codes = {"after": REPO} if args.before is None else {"before": args.before.resolve(),
                                                             "after": REPO}
        pythons = {k: _python_for(v, tmp) for k, v in codes.items()}
        subs = {"reference": REPO / "reference",
                "slow": make_variants.build("bug_struct_decode", tmp / "subs")}
        beside = make_variants.build("bug_read_points_lists", tmp / "beside")
        if "threshold" in args.nodes:
            iterations = args.iterations
            if iterations is None:
                # A first guess from the loop's speed here, then one grade by the current code
                # to correct it: the node's scaled cost is the reference's budget times its
                # cost over the reference's, so the loop's share of it is set by a ratio.
                # Two corrections: one grade's ratio moves by up to a fifth between grades.
                target = _target_seconds(frames)
                iterations = int(max(0.0, target - 0.15) / _burn_per_iteration())
                # The loop's scaled seconds per iteration, from each grade; their mean sets it.
                nominal, seen, per = 0.15, [], []
                for step in range(2):
                    with Condition("idle", tmp) as cond:
                        got = _grade(pythons["after"], REPO,
                                     _threshold_node(tmp / f"calib{step}", iterations),
                                     tmp / f"calib{step}-out", rubric, True, cond, None)
                    if got["scaled"] is None:
                        raise SystemExit(f"the calibration grade measured nothing: {got}")
                    seen.append(got["scaled"])
                    if got["scaled"] > nominal:
                        per.append((got["scaled"] - nominal) / iterations)
                        iterations = int((target - nominal) / float(np.mean(per)))
                print(f"threshold node: {iterations} loop iterations added to the reference's "
                      f"callback for a {target:.2f} s scaled callback ({TARGET_SHARE:.0%} "
                      f"answered at 0.5x; the calibration grades measured "
                      f"{', '.join(f'{x:.2f}' for x in seen)} s)", flush=True)
            subs["threshold"] = _threshold_node(tmp / "subs", iterations)
        rows: list[dict[str, Any]] = []
        print(f"{'node':<10} {'code':<7} {'cond':<6} {'#':>2} {'lag':>4} {'lag5':>4} {'share':>6} "
              f"{'cost ms':>8} {'scaled':>7} {'model%':>6} {'measure':<7} {'grade s':>7} "
              f"{'load':>5}  judged frames", flush=True)
        k = 0
        for node in args.nodes:
            for cond_name in args.conditions:
                for rep in range(args.repeats):
                    for code_name, code in codes.items():
                        k += 1
                        with Condition(cond_name, tmp) as cond:
                            row = _grade(pythons[code_name], code, subs[node], tmp / f"out{k}",
                                         rubric, args.quick, cond, beside)
                        row.update(node=node, code=code_name, cond=cond_name, rep=rep)
                        rows.append(row)
                        cost = f"{row['cost'] * 1000:.0f}" if row["cost"] is not None else "-"
                        scaled = (f"{row['scaled'] * 1000:.0f}" if row["scaled"] is not None
                                  else "-")
                        print(f"{node:<10} {code_name:<7} {cond_name:<6} {rep:>2} "
                              f"{row['lag']:>4} {row['lag_5']!s:>4} {row['share']:>6.1%} "
                              f"{cost:>8} {scaled:>7} {row['modelled_share']:>6.0%} "
                              f"{row['measure']:<7} {row['seconds']:>7} {row['load']:>5}  "
                              f"{_judged_words(row['judged'])}", flush=True)
                        shutil.rmtree(tmp / f"out{k}", ignore_errors=True)
        print("\nnode       code    verdicts same       judged same  share range    "
              "cost by condition (median ms; scaled in brackets)       moved (scaled)")
        for node in args.nodes:
            for code_name in codes:
                mine = [r for r in rows if r["node"] == node and r["code"] == code_name]
                same_v = len({r["lag"] for r in mine}) == 1
                same_5 = len({r["lag_5"] for r in mine}) == 1
                same_j = len({json.dumps(r["judged"], sort_keys=True) for r in mine}) == 1
                shares = [r["share"] for r in mine]
                by = {c: float(np.median([r["cost"] for r in mine if r["cond"] == c]))
                      for c in args.conditions}
                sc = {c: float(np.median([r["scaled"] for r in mine if r["cond"] == c]))
                      for c in args.conditions}
                costs = " ".join(f"{c} {by[c] * 1000:.0f} ({sc[c] * 1000:.0f})" for c in by)
                print(f"{node:<10} {code_name:<7} {str(same_v):<5} (5%: {str(same_5):<5}) "
                      f"{str(same_j):<12} "
                      f"{min(shares):.0%}-{max(shares):.0%}      {costs:<54} "
                      f"{_moved(by):.0%} ({_moved(sc):.0%})")
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
