"""Where a whole grade's time goes: the grader's own work per 1280x720 frame, stage by stage.

Usage::

    .venv/bin/python bench/grading_cost.py [--bags DIR | --recordings rgbd_bag_2 ...]
        [--subjects reference bug_python_normals] [--before /tmp/base] [--json out.json]

Each subject (the reference, or a variant of ``fixtures/submissions/variants/make_variants.py``)
is graded by the real ``grader run`` on full-resolution recordings: ``--bags DIR``, or the
rubric's recordings rendered at 1280x720 (``grader fixtures make --full``) into the cache. Each
grade runs twice: cold (an empty frame and parsed cache, so decode and truth labels run) and
warm (the same caches, as a regrade or a second student in a batch sees them). ``--before
DIR`` also grades with the code exported to DIR (e.g. ``git archive HEAD | tar -x -C DIR``),
interleaved with the current code so both see the same machine load; the old code runs from a
small venv whose path file puts DIR first, so its sandbox workers run the old code too.

Stages are timed inside the grading process by wrapping the pipeline's steps (the same wrappers
for old and new code): intake, scan, decode (reading, decompressing and caching frames),
labels (truth labels and point indexes while decoding), each check, the reference's timing run,
and results + report. ``student`` is the submission's own run and is not the grader's work.
Seconds are per graded frame (frames of the graded recordings, not the timing frames).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BUDGET_OWN_MS = 150.0
BUDGET_COLD_DECODE_MS = 60.0
BUDGET_WARM_DECODE_MS = 10.0
OWN = "= grader's own work"


# -- inside the grading process ------------------------------------------------------------------


def _driver(argv: list[str]) -> int:
    """Grade once with timers wrapped around the pipeline's steps; write them as JSON.

    Runs with the code under test first on ``sys.path`` (``PYTHONPATH``), so the same wrappers
    time old and new code.
    """
    timings_path = Path(argv[0])
    cli_args = argv[1:]
    from grade_steps import graded_frames, wrap, wrap_checks

    from grader import run as R
    from grader.recordings import labels as L

    sec: dict[str, float] = {}
    cpu_sec: dict[str, float] = {}
    state = {"decoding": False, "frames": 0}

    def cpu() -> float:
        # This process and its finished children (the reference's worker is one).
        s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime

    def add(key: str, t0: tuple[float, float]) -> None:
        sec[key] = sec.get(key, 0.0) + time.perf_counter() - t0[0]
        cpu_sec[key] = cpu_sec.get(key, 0.0) + cpu() - t0[1]

    def now() -> tuple[float, float]:
        return time.perf_counter(), cpu()

    def timed(key: str, fn, only_decoding: bool = False):
        def wrapper(*a, **k):
            if only_decoding and not state["decoding"]:
                return fn(*a, **k)
            t0 = now()
            try:
                return fn(*a, **k)
            finally:
                add(key, t0)
        return wrapper

    # Labels and point indexes made while decoding (checks may call label_points too).
    L.label_points = timed("labels", L.label_points, only_decoding=True)
    try:
        from grader.recordings import pointindex as PI

        build = PI.PointIndex.build.__func__
        PI.PointIndex.build = classmethod(
            timed("labels", lambda cls, *a, **k: build(cls, *a, **k), only_decoding=True)
        )
    except ImportError:  # the code before point indexes
        pass

    def decoding(fn, key: str = "decode"):
        def wrapper(*a, **k):
            state["decoding"] = True
            t0 = now()
            try:
                return fn(*a, **k)
            finally:
                state["decoding"] = False
                add(key, t0)
        return wrapper

    def load_recordings(fn):
        def wrapper(*a, **k):
            out = decoding(fn)(*a, **k)
            state["frames"] = graded_frames(a, out)
            return out
        return wrapper

    wrap("load_recordings", load_recordings)
    wrap("timing_frames", lambda fn: decoding(fn, "timing frames"))
    for step, key in (("intake", "intake"), ("scan", "scan"), ("run_student", "student"),
                      ("run_reference", "reference")):
        wrap(step, (lambda k: lambda fn: timed(k, fn))(key))

    wrap_checks(lambda cid, check: timed(f"check:{cid}", check))
    for name in ("build_results", "write_results", "_render_report"):
        if hasattr(R, name):
            setattr(R, name, timed("report", getattr(R, name)))

    from grader.cli import main

    t0 = now()
    rc = main(cli_args)
    add("total", t0)
    timings_path.write_text(json.dumps({"rc": rc, "frames": state["frames"], "seconds": sec,
                                        "cpu": cpu_sec}))
    return 0


# -- the benchmark ---------------------------------------------------------------------------


def _build(name: str, dest: Path) -> Path:
    if name == "reference":
        return REPO / "reference" / "cylinder_node.py"
    sys.path.insert(0, str(REPO / "fixtures" / "submissions" / "variants"))
    import make_variants

    return make_variants.build(name, dest)


def _full_bags(names: list[str] | None, cache: Path) -> Path:
    """The rubric's (or the named) recordings at 1280x720, rendered once under ``cache``."""
    import yaml

    if not names:
        names = list(yaml.safe_load((REPO / "rubrics" / "assignment1.yaml").read_text())
                     ["recordings"])
    out = cache / ("bench-full-" + "-".join(names))
    if not (out / ".done").is_file():
        subprocess.run([sys.executable, "-m", "grader.cli", "fixtures", "make", "--full",
                        "--out", str(out), "--only", *names], check=True,
                       env=os.environ | {"PYTHONPATH": str(REPO)})
        (out / ".done").write_text("")
    return out


def _python_for(code: Path, tmp: Path) -> str:
    """A Python that imports ``grader`` from ``code``, in the grader and in its workers.

    ``PYTHONPATH`` alone reaches only the grading process: the sandbox scrubs the worker's
    environment, so its worker would import the installed grader. A venv whose path file puts
    ``code`` before this environment's packages serves both (workers run ``sys.executable``).
    """
    if code.resolve() == REPO:
        return sys.executable
    return venv_running(code, tmp)


def venv_running(code: Path, tmp: Path) -> str:
    """A small venv in ``tmp`` whose path file puts ``code`` before this environment's
    packages: its interpreter, which grading processes and their workers run."""
    import site
    import sysconfig

    venv = tmp / f"venv-{code.name}"
    if not (venv / "bin" / "python").exists():
        subprocess.run([getattr(sys, "_base_executable", sys.executable), "-m", "venv",
                        "--without-pip", str(venv)], check=True)
        purelib = subprocess.run(
            [str(venv / "bin" / "python"), "-c",
             "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            check=True, capture_output=True, text=True).stdout.strip()
        ours = [p for p in site.getsitepackages() if Path(p).is_dir()]
        ours.append(sysconfig.get_paths()["purelib"])
        (Path(purelib) / "_bench_code.pth").write_text(
            "\n".join([str(code.resolve()), *dict.fromkeys(ours)]) + "\n")
    return str(venv / "bin" / "python")


def _grade(code: Path, sub: Path, bags: Path, frame_cache: Path, out: Path, python: str) -> dict:
    """One ``grader run`` with the code in ``code``, timed by :func:`_driver`."""
    fd, tmp = tempfile.mkstemp(suffix=".json")
    os.close(fd)
    env = os.environ | {"PYTHONPATH": str(code)}
    cmd = [python, str(Path(__file__).resolve()), "_driver", tmp, "run", str(sub),
           "--out", str(out), "--bags", str(bags), "--frame-cache", str(frame_cache)]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=code)
    try:
        doc = json.loads(Path(tmp).read_text())
    except ValueError:
        raise SystemExit(f"grading failed ({p.returncode}):\n{p.stderr[-3000:]}") from None
    finally:
        Path(tmp).unlink(missing_ok=True)
    res = json.loads((out / "results.json").read_text())
    doc["score"] = res.get("score")
    return doc


def _rows(doc: dict, kind: str = "seconds") -> list[tuple[str, float]]:
    """(stage, seconds per frame) of the grader's own work, in pipeline order, then totals.

    ``kind``: "seconds" (wall) or "cpu" (CPU seconds of the grading process and its children).
    """
    s, n = doc[kind], max(1, doc["frames"])
    checks = sorted(k for k in s if k.startswith("check:"))
    labels = s.get("labels", 0.0)
    rows = [("intake", s.get("intake", 0.0)), ("scan", s.get("scan", 0.0)),
            ("decode", s.get("decode", 0.0) - labels), ("labels", labels),
            ("timing frames", s.get("timing frames", 0.0))]
    rows += [(k, s[k]) for k in checks]
    rows += [("reference timing", s.get("reference", 0.0)), ("results + report", s.get("report", 0.0))]
    own = s["total"] - s.get("student", 0.0)
    rows.append(("other", own - sum(v for _, v in rows)))
    return [(k, v / n) for k, v in rows] + [(OWN, own / n),
                                            ("(student's run)", s.get("student", 0.0) / n)]


def _table(title: str, runs: dict[str, dict]) -> str:
    """A markdown table: one row per stage; per run (before/after x cold/warm) wall ms a frame,
    its share of the grader's own work, and CPU ms a frame (robust to other load)."""
    heads = list(runs)
    per = {h: dict(_rows(d)) for h, d in runs.items()}
    per_cpu = {h: dict(_rows(d, "cpu")) for h, d in runs.items()}
    own = {h: per[h][OWN] for h in heads}
    stages = list(dict.fromkeys(k for h in heads for k in per[h]))
    lines = [f"### {title}", "",
             "| stage | " + " | ".join(f"{h} wall ms/frame | share | cpu ms/frame" for h in heads)
             + " |",
             "|---|" + "---:|---:|---:|" * len(heads)]
    for k in stages:
        cells = []
        for h in heads:
            v = per[h].get(k)
            if v is None:
                cells += ["", "", ""]
            else:
                share = "" if k.startswith("(") else f"{100 * v / own[h]:.0f}%" if own[h] else ""
                cells += [f"{1000 * v:.0f}", share, f"{1000 * per_cpu[h][k]:.0f}"]
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    frames = {h: runs[h]["frames"] for h in heads}
    lines.append("")
    lines.append("frames graded: " + ", ".join(f"{h} {v}" for h, v in frames.items())
                 + "; score: " + ", ".join(f"{h} {runs[h]['score']}" for h in heads))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "_driver":
        return _driver(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bags", type=Path, help="full-resolution recordings with truth sidecars")
    ap.add_argument("--recordings", nargs="*", help="render these (default: the rubric's)")
    ap.add_argument("--subjects", nargs="*", default=["reference", "bug_python_normals"])
    ap.add_argument("--before", type=Path, help="an export of the code to compare with")
    ap.add_argument("--json", type=Path, help="also write every measurement here")
    args = ap.parse_args(argv)

    import yaml

    from grader.recordings.generate import ensure_full
    from grader.resources import cache_dir

    bags = args.bags or _full_bags(args.recordings, cache_dir())
    # The full-resolution timing recording is rendered once per machine: not part of a grade.
    timing = yaml.safe_load((REPO / "rubrics" / "assignment1.yaml").read_text())["timing"]
    ensure_full(timing["recording"])
    codes = {"after": REPO} if args.before is None else {"before": args.before.resolve(),
                                                         "after": REPO}
    tmp = Path(tempfile.mkdtemp(prefix="grading-cost-"))
    all_runs: dict[str, dict[str, dict]] = {}
    try:
        for name in args.subjects:
            sub = _build(name, tmp / "subs")
            runs: dict[str, dict] = {}
            caches = {c: tmp / f"frames-{name}-{c}" for c in codes}
            for phase in ("cold", "warm"):
                for c, code in codes.items():
                    if phase == "cold":
                        shutil.rmtree(caches[c], ignore_errors=True)
                    # A cold grade writes a few GB of caches: flush them, so the next run is
                    # not throttled by this one's writeback.
                    os.sync()
                    key = f"{c} {phase}" if len(codes) > 1 else phase
                    runs[key] = _grade(code, sub, bags, caches[c], tmp / "out" / key / name,
                                       _python_for(code, tmp))
                    print(f"{name} {key}: {runs[key]['seconds']['total']:.1f} s, "
                          f"score {runs[key]['score']}",
                          file=sys.stderr, flush=True)
            all_runs[name] = runs
            print(_table(f"{name} on {bags}", runs))
            print()
            for key, d in runs.items():
                r, c = dict(_rows(d)), dict(_rows(d, "cpu"))
                budget = BUDGET_COLD_DECODE_MS if key.endswith("cold") else BUDGET_WARM_DECODE_MS
                print(f"{name} {key}: own work {1000 * r[OWN]:.0f} ms/frame wall, "
                      f"{1000 * c[OWN]:.0f} cpu (budget {BUDGET_OWN_MS:.0f}); decode + labels "
                      f"{1000 * (r['decode'] + r['labels']):.0f} wall, "
                      f"{1000 * (c['decode'] + c['labels']):.0f} cpu (budget {budget:.0f})")
            print()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(all_runs, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
