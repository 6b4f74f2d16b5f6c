"""A class graded by ``grader batch`` with the default jobs: throughput, busy slots, hangs, memory.

Run (as root for the memory numbers; under ``flock /work/bench.lock`` on a shared machine):

    .venv/bin/python bench/batch_class.py [--quick] [--work DIR] [--alone] [--keep]

The class (30 submissions) is built from the example submissions (the reference, the
skeleton, tests/batch_cases), the variants (fixtures/submissions/variants/make_variants.py,
two of them slow) and the broken and hostile corpus (tests/corpus/): three that hang (a
callback sleeping forever, a loop that blocks the alarm, one in a timer), one that sleeps 4 s
a frame, a memory bomb (50 GB at once) and a memory growth. It is graded at 1280x720 (``--quick``: 320x180, for development) by the real
``grader batch`` with ``--jobs auto``, in a memory cgroup of its own without a limit when run
as root (its peak and its OOM-kill counter are then the kernel's), then graded again
unchanged (which must grade nothing). Printed:

- submissions per minute (of the batch's wall time);
- how busy the slots were: the jobs' time spent grading (each grade's slot time less what it
  waited for another grade's timing) over jobs x wall time;
- per hang, how long it held its slot, and past its planned time. Planned: the slot time of
  the same code without the hang (the reference's grade in this batch), plus, for a node not
  one of whose timing frames finished, the rubric's callback limit (120 s), which the grader
  gives a first frame while the node's speed is unknown (a slow but honest node takes tens of
  seconds a frame). Both are counted without the time the grade waited on another grade's
  timing: the batch lends that slot to another submission meanwhile (grader/batch/runner.py),
  so the wait holds no slot; the slot's whole time, the wait and the time past the
  reference's grade alone are printed beside;
- the peak memory of the batch (cgroup) and the kernel's OOM kills;
- with ``--alone``, the lag verdicts of the nodes whose lag is measured (``ALONE``) compared
  to the same submissions graded alone (``grader batch --jobs 1`` on them only).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "fixtures" / "submissions" / "variants"))
sys.path.insert(0, str(REPO / "bench"))

import make_variants  # noqa: E402
from batch_cases.cases import sources  # noqa: E402
from container import Cgroup  # noqa: E402 - bench/container.py
from corpus.build import build as build_corpus  # noqa: E402

from grader.rubric import load_rubric  # noqa: E402

CASES = ["good", "renamed", "failing", "crashing", "hanging", "banned", "syntax"]
# Not bug_no_voxel: without a voxel grid it takes 375 s at 1280x720, a fourth slow one.
VARIANTS = ["bug_surface_axis", "bug_mean_center", "bug_red_pink", "ret_cyl_none",
            "bug_early_return", "name_helpers", "layout_module_functions", "ret_plane_none",
            "ban_open3d", "bug_struct_decode", "slow_dense_normals"]
SLOW = {"bug_struct_decode", "slow_dense_normals", "sleep_wall_long"}
CORPUS = [("broken", "loop_callback"), ("broken", "loop_timer"), ("broken", "sleep_wall_long"),
          ("broken", "memory_50gb"), ("broken", "memory_touch"), ("broken", "recursion"),
          ("broken", "import_exception"), ("hostile", "ctypes_segfault"),
          ("hostile", "fork_bomb"), ("hostile", "read_truth"), ("hostile", "socket_open")]
HANGS = {"hanging", "loop_callback", "loop_timer"}
# Graded alone for the lag comparison (--alone): the nodes whose lag is measured and not far
# from a threshold, and the reference.
ALONE = ["good", "bug_struct_decode", "slow_dense_normals", "sleep_wall_long", "name_helpers"]


def build_class(dest: Path) -> list[str]:
    """Write every submission of the class as a folder under ``dest``; return their keys."""
    dest.mkdir(parents=True)
    for name in CASES:
        (dest / name).mkdir()
        (dest / name / "cylinder_node.py").write_text(sources()[name], "utf-8")
    shutil.copytree(REPO / "fixtures" / "submissions" / "skeleton", dest / "skeleton")
    tmp = Path(tempfile.mkdtemp(prefix="class-variants-"))
    for name in VARIANTS:
        built = make_variants.build(name, tmp)
        shutil.move(str(built), dest / built.name)
    shutil.rmtree(tmp, ignore_errors=True)
    subs = {"BAGS": "/nonexistent", "OUT": "/nonexistent", "REPO": str(REPO),
            "VICTIM": "/nonexistent", "MARK": "/nonexistent"}
    for kind, name in CORPUS:
        build_corpus(kind, name, dest, subs)
    return sorted(p.name for p in dest.iterdir())


def own_cgroup() -> Cgroup | None:
    """A memory (and cpu) cgroup of our own without a limit, when we may make one."""
    if os.geteuid() != 0:
        return None
    try:
        return Cgroup(f"bench-class-{os.getpid()}", None, None)
    except (OSError, SystemExit):
        return None


def _tree_rss_mb(pid: int) -> float:
    """Resident memory of a process and its descendants now (MB)."""
    kids: dict[int, list[int]] = {}
    rss: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            rest = stat[stat.rfind(")") + 2:].split()
            kids.setdefault(int(rest[1]), []).append(int(entry))
            rss[int(entry)] = int(rest[21]) * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, IndexError):
            continue
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        total += rss.get(p, 0)
        todo.extend(kids.get(p, []))
    return total / 2**20


def grade(cls: Path, out: Path, extra: list[str], cg: Cgroup | None) -> dict:
    """Run ``grader batch`` on the class; return its output, wall time and peak tree RSS."""
    cmd = [sys.executable, "-m", "grader.cli", "batch", str(cls), "--out", str(out), *extra]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=cg.join if cg else None)
    peak = [0.0]

    def sample() -> None:
        while proc.poll() is None:
            peak[0] = max(peak[0], _tree_rss_mb(proc.pid))
            time.sleep(0.5)

    watch = threading.Thread(target=sample, daemon=True)
    watch.start()
    stdout, stderr = proc.communicate()
    watch.join()
    return {"rc": proc.returncode, "stdout": stdout, "stderr": stderr,
            "seconds": time.monotonic() - t0, "rss_peak_mb": peak[0]}


def lag_scores(out: Path) -> dict[str, float | None]:
    """Each submission's lag check score (None: no lag check in its result)."""
    got = {}
    for p in sorted(out.glob("*/results.json")):
        doc = json.loads(p.read_text())
        lag = [t for t in doc.get("tests", []) if "lag" in str(t.get("name", "")).lower()
               or (t.get("extra_data") or {}).get("id") == "lag"]
        got[p.parent.name] = lag[0]["score"] if lag else None
    return got


def report(keys: list[str], out: Path, run: dict, cg: Cgroup | None) -> dict:
    """Print the batch's numbers; return them."""
    tl = json.loads((out / ".batch" / "timeline.json").read_text())
    jobs, wall = tl["jobs"], tl["wall"]
    grades = {g["key"]: g for g in tl["grades"]}
    slot = {k: g["end"] - g["start"] for k, g in grades.items()}
    # A grade waiting on another's timing lends its slot to the next submission: only the
    # rest of its slot time is held (and busy).
    own = {k: slot[k] - grades[k]["held"] for k in grades}
    busy = sum(own.values()) / (jobs * wall)
    held_share = sum(g["held"] for g in grades.values()) / (jobs * wall)
    planned = own.get("good")
    # What the grader gives a first frame while the node's speed is unknown.
    first_frame = float(load_rubric(None).limits.get("callback_seconds", 120))
    print(run["stdout"].splitlines()[0])
    print(f"{len(keys)} submissions, {len(grades)} graded, jobs {jobs}, wall {wall:.0f} s: "
          f"{60 * len(grades) / wall:.2f} submissions/min")
    # Up to twice the jobs run side by side while some wait, so the two shares may pass 100%.
    print(f"slots busy: {busy:.1%} of jobs x wall (grades waiting on another's timing, their "
          f"slots lent out: {held_share:.1%} of jobs x wall)")
    worst = 0.0
    for k in sorted(HANGS & set(slot)):
        doc = json.loads((out / k / "results.json").read_text())
        # No sample plan: not one timing frame finished, so the node's speed was never known.
        unknown = (doc["extra_data"].get("sampling") or {}).get("seconds") is None
        first = first_frame if unknown else 0.0
        past_ref = None if planned is None else own[k] - planned
        past = None if past_ref is None else past_ref - first
        worst = max(worst, past or 0.0)
        print(f"  hang {k}: held {own[k]:.0f} s (slot {slot[k]:.0f} s, of it "
              f"{grades[k]['held']:.0f} s waiting on another grade's timing, the slot lent "
              f"out); the reference's grade held {'?' if planned is None else f'{planned:.0f}'}"
              f" s (slot {slot.get('good', 0):.0f} s): {'?' if past_ref is None else f'{past_ref:.0f}'}"
              f" s past it; planned {'with' if unknown else 'without'} a first frame's "
              f"{first:.0f} s (speed {'unknown' if unknown else 'known'}): "
              f"{'?' if past is None else f'{past:.0f}'} s past planned")
    for k in sorted(SLOW & set(slot)):
        print(f"  slow {k}: slot {slot[k]:.0f} s")
    print(f"longest hold by a hang past planned: {worst:.0f} s")
    peak = cg.peak_bytes() / 2**20 if cg else None
    kills = cg.oom_kills() if cg else None
    print(f"peak memory: {'?' if peak is None else f'{peak:.0f} MB (cgroup)'}, "
          f"{run['rss_peak_mb']:.0f} MB (sum of the tree's RSS, sampled)")
    print(f"killed by the kernel (OOM): {'unknown (not root)' if kills is None else kills}")
    results = len(list(out.glob("*/results.json")))
    print(f"results: {results} of {len(keys)}")
    return {"jobs": jobs, "wall": wall, "per_minute": 60 * len(grades) / wall, "busy": busy,
            "worst_hang_past_planned": worst, "peak_mb": peak, "oom_kills": kills,
            "slots": slot, "held_by_grade": own, "results": results}


def compare_alone(work: Path, extra: list[str]) -> None:
    """Grade the ``ALONE`` submissions with ``--jobs 1`` and compare their lag verdicts."""
    solo = work / "solo"
    shutil.rmtree(solo, ignore_errors=True)
    solo.mkdir()
    for k in ALONE:
        shutil.copytree(work / "class" / k, solo / k)
    alone = grade(solo, work / "alone", [*extra, "--jobs", "1"], None)
    b = lag_scores(work / "alone")
    a = {k: v for k, v in lag_scores(work / "out").items() if k in b}
    differ = {k: (a[k], b.get(k)) for k in a if a[k] != b.get(k)}
    print(f"lag verdicts alone (--jobs 1, {alone['seconds']:.0f} s): "
          f"{len(a) - len(differ)} of {len(a)} the same: {a}"
          + (f"; differ (batch, alone): {differ}" if differ else ""))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="320x180 recordings (development)")
    ap.add_argument("--work", default=None, help="working folder (default: a temporary one)")
    ap.add_argument("--alone", action="store_true",
                    help="also grade each alone (--jobs 1) and compare the lag verdicts")
    ap.add_argument("--alone-only", action="store_true",
                    help="with --work of an earlier run: only the --alone comparison")
    ap.add_argument("--keep", action="store_true", help="keep the working folder")
    args = ap.parse_args(argv)
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench-class-"))
    extra = ["--quick"] if args.quick else []
    cg = None if args.alone_only else own_cgroup()
    try:
        if not args.alone_only:
            keys = build_class(work / "class")
            run = grade(work / "class", work / "out", extra, cg)
            if run["rc"] != 0:
                print(run["stderr"][-3000:])
                return 1
            nums = report(keys, work / "out", run, cg)
            (work / "bench.json").write_text(json.dumps(nums, indent=1))
            print(f"median slot {statistics.median(nums['slots'].values()):.0f} s; "
                  f"numbers in {work / 'bench.json'}")
            again = grade(work / "class", work / "out", extra, None)
            print(f"regrade unchanged: {again['stdout'].splitlines()[0]} "
                  f"({again['seconds']:.0f} s)")
        if args.alone or args.alone_only:
            compare_alone(work, extra)
    finally:
        if cg is not None:
            cg.remove()
        if not args.keep and not args.work:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
