"""The grader process's own peak memory over a whole grade, cold and warm, stage by stage.

Usage::

    .venv/bin/python bench/memory.py                     # grader run of the reference, 1280x720
    .venv/bin/python bench/memory.py --command check     # a student's grader check instead
    .venv/bin/python bench/memory.py --quick --subject bug_no_voxel
    .venv/bin/python bench/memory.py --phases cold --tracemalloc 15 --json /tmp/mem.json

Each phase runs the real command line (``grader run`` or ``grader check``) in a fresh process
of its own. ``cold`` starts from empty frame caches (``frames/``, ``frames-truth/``: decode and
truth labels run, as on the first grade on a machine); ``warm`` reuses them (a regrade, the
next student of a batch, a Gradescope run whose ``setup.sh`` filled them). The full-resolution
recordings themselves are rendered once into the cache beforehand and are not part of either
phase (``--render`` makes the ``check`` cold phase render them too, as a student's very first
``grader check`` does).

Inside the grading process a thread reads ``/proc/self/status`` every few milliseconds:
``RssAnon`` (the process's own heap and arrays: what a memory limit cannot reclaim), ``VmRSS``
(with file pages it maps, which the kernel may drop under pressure) and ``VmHWM`` (the peak
resident set the kernel saw). Only the grader's own process is measured: the sandbox worker
that runs the node (a child) is not. The stage running at each sample (intake, scan, decode,
each check, the report's pictures) is recorded, so the table says where the peak is;
``--tracemalloc N`` also prints the N largest Python allocation sites live at the end of each
stage (slow: for finding, not for the numbers).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BUDGET_MB = 250.0
INTERVAL = 0.004


# -- inside the grading process ------------------------------------------------------------------


def _status() -> dict[str, float]:
    """RssAnon, RssFile, VmRSS and VmHWM of this process in MB."""
    out: dict[str, float] = {}
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            key, _, val = line.partition(":")
            if key in ("RssAnon", "RssFile", "RssShmem", "VmRSS", "VmHWM"):
                out[key] = int(val.split()[0]) / 1024.0
    return out


class _Sampler:
    """Samples this process's memory on a thread, attributing each sample to the current stage."""

    def __init__(self) -> None:
        self.stage = "start"
        self.peaks: dict[str, dict[str, float]] = {}
        self.order: list[str] = []
        self.top = {"RssAnon": 0.0, "VmRSS": 0.0}
        self.at = {"RssAnon": "", "VmRSS": ""}
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, daemon=True)

    def start(self) -> None:
        self._t.start()

    def stop(self) -> None:
        self._stop.set()
        self._t.join()
        self.sample()

    def sample(self) -> None:
        s = _status()
        st = self.stage
        if st not in self.peaks:
            self.peaks[st] = {"RssAnon": 0.0, "VmRSS": 0.0}
            self.order.append(st)
        p = self.peaks[st]
        for k in ("RssAnon", "VmRSS"):
            p[k] = max(p[k], s.get(k, 0.0))
            if s.get(k, 0.0) > self.top[k]:
                self.top[k], self.at[k] = s[k], st

    def _loop(self) -> None:
        while not self._stop.wait(INTERVAL):
            self.sample()


def _driver(argv: list[str]) -> int:
    """Run the command line in this process with the sampler on; write the peaks as JSON."""
    out_path, top_n = Path(argv[0]), int(argv[1])
    cli_args = argv[2:]
    from grade_steps import wrap, wrap_checks

    from grader import run as R

    sampler = _Sampler()
    snaps: dict[str, list[tuple[str, float]]] = {}
    if top_n:
        import tracemalloc

        tracemalloc.start(12)

    def staged(key: str, fn):
        def wrapper(*a, **k):
            outer = sampler.stage
            sampler.sample()
            sampler.stage = key
            try:
                return fn(*a, **k)
            finally:
                sampler.sample()
                if top_n:
                    snap = tracemalloc.take_snapshot()
                    stats = snap.statistics("traceback")[:top_n]
                    snaps[key] = [("; ".join(f"{fr.filename.rsplit('/', 2)[-2:]}:{fr.lineno}"
                                             for fr in st.traceback[-5:]), st.size / 2**20)
                                  for st in stats]
                sampler.stage = outer

        return wrapper

    for step, key in (("intake", "intake"), ("scan", "scan"), ("load_recordings", "decode"),
                      ("timing_frames", "timing frames"), ("run_student", "student run"),
                      ("run_reference", "reference run")):
        wrap(step, (lambda k: lambda fn: staged(k, fn))(key))

    wrap_checks(lambda cid, check: staged(f"check:{cid}", check))
    R._render_report = staged("report + pictures", R._render_report)
    R.write_results = staged("results", R.write_results)

    from grader.cli import main

    sampler.start()
    rc = main(cli_args)
    sampler.stage = "end"
    sampler.stop()
    import resource

    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out_path.write_text(json.dumps({
        "rc": rc, "peak_anon": sampler.top["RssAnon"], "peak_anon_at": sampler.at["RssAnon"],
        "peak_rss": sampler.top["VmRSS"], "peak_rss_at": sampler.at["VmRSS"],
        "vm_hwm": _status().get("VmHWM", 0.0), "ru_maxrss": maxrss,
        "stages": [[k, sampler.peaks[k]["RssAnon"], sampler.peaks[k]["VmRSS"]]
                   for k in sampler.order],
        "tracemalloc": snaps,
    }))
    return 0


# -- the benchmark ---------------------------------------------------------------------------


def _subject(name: str, dest: Path) -> Path:
    if name == "reference":
        return REPO / "reference" / "cylinder_node.py"
    if name == "skeleton":
        return REPO / "fixtures" / "submissions" / "skeleton"
    sys.path.insert(0, str(REPO / "fixtures" / "submissions" / "variants"))
    import make_variants

    return make_variants.build(name, dest)


def _ensure_full() -> None:
    """Render the rubric's recordings (and the timing one) at 1280x720 once, if not yet."""
    import yaml

    from grader.recordings.generate import ensure_full
    from grader.recordings.scenes import SPECS

    doc = yaml.safe_load((REPO / "rubrics" / "assignment1.yaml").read_text())
    for name in [*doc["recordings"], doc["timing"]["recording"]]:
        if name in SPECS:
            ensure_full(name)


def _measure(cmd: list[str], env: dict[str, str], top_n: int) -> dict:
    fd, tmp = tempfile.mkstemp(suffix=".json")
    os.close(fd)
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "_driver", tmp,
                        str(top_n), *cmd], env=env, capture_output=True, text=True)
    try:
        doc = json.loads(Path(tmp).read_text())
    except ValueError:
        raise SystemExit(f"grading failed ({p.returncode}):\n{p.stderr[-3000:]}") from None
    finally:
        Path(tmp).unlink(missing_ok=True)
    doc["wall"] = time.monotonic() - t0
    return doc


def _print(label: str, doc: dict) -> None:
    ok = "within" if doc["peak_anon"] <= BUDGET_MB else "OVER"
    print(f"\n### {label}: peak RssAnon {doc['peak_anon']:.0f} MB (in {doc['peak_anon_at']}; "
          f"{ok} the {BUDGET_MB:.0f} MB budget), peak VmRSS {doc['peak_rss']:.0f} MB (in "
          f"{doc['peak_rss_at']}), VmHWM {doc['vm_hwm']:.0f} MB, wall {doc['wall']:.0f} s, "
          f"score {doc.get('score')}\n")
    print("| stage | peak RssAnon MB | peak VmRSS MB |")
    print("|---|---:|---:|")
    for k, anon, rss in doc["stages"]:
        print(f"| {k} | {anon:.0f} | {rss:.0f} |")
    for stage, rows in (doc.get("tracemalloc") or {}).items():
        print(f"\ntracemalloc, live after {stage}:")
        for where, mb in rows:
            print(f"  {mb:8.1f} MB  {where}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "_driver":
        return _driver(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--command", choices=("run", "check"), default="run")
    ap.add_argument("--subject", default="reference",
                    help="reference, skeleton, or a variant of make_variants.py")
    ap.add_argument("--quick", action="store_true", help="the bundled 320x180 recordings")
    ap.add_argument("--phases", nargs="*", default=["cold", "warm"], choices=("cold", "warm"))
    ap.add_argument("--render", action="store_true",
                    help="check: the cold phase renders the recordings too (a first check)")
    ap.add_argument("--tracemalloc", type=int, default=0, metavar="N")
    ap.add_argument("--cache", type=Path,
                    help="keep the frame caches in this folder (a warm phase alone then reuses "
                         "what an earlier run left; cold empties it)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)

    from grader.resources import cache_dir

    tmp = Path(tempfile.mkdtemp(prefix="memory-bench-"))
    results: dict[str, dict] = {}
    try:
        sub = _subject(args.subject, tmp / "subs")
        # A private cache: the frame caches start empty; the rendered recordings are shared.
        cache = args.cache or tmp / "cache"
        cache.mkdir(parents=True, exist_ok=True)
        full = cache_dir() / "full"
        if not (cache / "full").exists() and not (args.render and args.command == "check"):
            # --quick too: the lag check's timing frames are always full resolution.
            _ensure_full()
            os.symlink(full, cache / "full")
        env = os.environ | {"GRADER_CACHE": str(cache), "PYTHONPATH": str(REPO)}
        for phase in args.phases:
            if phase == "cold":
                for part in cache.iterdir():
                    if part.name != "full":
                        shutil.rmtree(part)
            out = tmp / f"out-{phase}"
            cmd = [args.command, str(sub), "--out", str(out)]
            if args.quick:
                cmd.append("--quick")
            doc = _measure(cmd, env, args.tracemalloc)
            try:
                doc["score"] = json.loads((out / "results.json").read_text()).get("score")
            except (OSError, ValueError):
                doc["score"] = None
            results[phase] = doc
            _print(f"{args.command} {args.subject} {'320x180' if args.quick else '1280x720'} "
                   f"{phase}", doc)
            sizes = {}
            for part in sorted(cache.iterdir()):
                if part.is_dir() and not part.is_symlink():
                    sizes[part.name] = sum(f.stat().st_size for f in part.rglob("*")
                                           if f.is_file()) / 2**20
            print("\ncache after it: " + ", ".join(f"{k} {v:.0f} MB" for k, v in sizes.items()))
            doc["cache_mb"] = sizes
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
