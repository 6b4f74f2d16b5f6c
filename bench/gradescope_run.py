"""A whole Gradescope run on the full-resolution default: wall time and score per subject.

Usage::

    nice -n 5 .venv/bin/python bench/gradescope_run.py [--subjects reference bug_python_normals]
        [--rubric rubrics/assignment1.yaml] [--root DIR] [--full-from DIR] [--keep]

Does what Gradescope does with the zip ``grader gradescope build`` makes: unpacks it into
``ROOT/source``, installs its wheel into ``ROOT/venv`` (a system Python, so the worker can drop
to nobody), runs the image setup (``python -m grader.gradescope prepare``: render, decode and
label every recording at 1280x720 into ``ROOT/cache``), then for each subject puts the
submission in ``ROOT/submission`` and runs ``ROOT/source/run_autograder`` as Gradescope would,
with its default deadline (600 s). ``--full-from DIR`` seeds ``ROOT/cache/full`` with already
rendered recordings (a folder of ``NAME/``, ``NAME.truth.json``, ``NAME.generator``), so the
setup only decodes them (``--cache-from ROOT/cache`` of an earlier root: only checks them); the
render is deterministic, so this changes no grade.

Prints, per subject: wall seconds of run_autograder, the CPU seconds of it and its children,
the score, each test's score, and the sampling decision (frames fed, frames cut by the budget).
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
sys.path.insert(0, str(REPO / "tests"))

from graderun import install_autograder  # noqa: E402

SYSTEM_PYTHON = f"/usr/bin/python{sys.version_info[0]}.{sys.version_info[1]}"


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def build_root(rubric: Path, root: Path, full_from: Path | None,
               cache_from: Path | None = None) -> Path:
    """Build the zip and lay out ``root`` as Gradescope's /autograder after setup.sh."""
    zpath = root / "autograder.zip"
    subprocess.run([sys.executable, "-m", "grader.cli", "gradescope", "build", "--out",
                    str(zpath), "--rubric", str(rubric)], check=True, cwd=REPO)
    base = SYSTEM_PYTHON if Path(SYSTEM_PYTHON).exists() else sys.executable
    src, venv, _ = install_autograder(zpath, root, base)
    if cache_from is not None:
        shutil.copytree(cache_from, root / "cache", dirs_exist_ok=True)
    if full_from is not None:
        shutil.copytree(full_from, root / "cache" / "full", dirs_exist_ok=True)
    t0, c0 = time.monotonic(), _children_cpu()
    (rub,) = (src / "rubric").glob("*.yaml")
    subprocess.run([str(venv / "bin" / "python"), "-m", "grader.gradescope", "prepare",
                    "--root", str(root), "--rubric", str(rub)], cwd=root, check=True,
                   env=dict(os.environ, GRADER_CACHE=str(root / "cache")))
    print(f"setup (prepare): {time.monotonic() - t0:.1f} s wall, "
          f"{_children_cpu() - c0:.1f} s CPU", flush=True)
    return rub


def submission(name: str, dest: Path) -> Path:
    """The reference, or a variant of fixtures/submissions/variants, as a folder."""
    if name == "reference":
        out = dest / "reference"
        out.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / "reference" / "cylinder_node.py", out / "cylinder_node.py")
        return out
    sys.path.insert(0, str(REPO / "fixtures" / "submissions" / "variants"))
    from make_variants import build

    return build(name, dest)


def run_one(root: Path, sub: Path) -> dict:
    """Run run_autograder on ``sub``; the results document plus wall and CPU seconds."""
    shutil.rmtree(root / "submission", ignore_errors=True)
    shutil.rmtree(root / "results", ignore_errors=True)
    if sub.is_dir():
        shutil.copytree(sub, root / "submission")
    else:
        (root / "submission").mkdir()
        shutil.copy2(sub, root / "submission" / sub.name)
    env = dict(os.environ, AUTOGRADER_ROOT=str(root), GRADER_PYTHON=str(root / "venv/bin/python"),
               GRADER_CACHE=str(root / "cache"))
    for k in ("GRADER_GS_TIMEOUT", "GRADER_GS_QUICK"):
        env.pop(k, None)
    t0, c0 = time.monotonic(), _children_cpu()
    proc = subprocess.run(["bash", str(root / "source" / "run_autograder")], env=env,
                          capture_output=True, text=True)
    wall, cpu = time.monotonic() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-3000:], file=sys.stderr)
    doc = json.loads((root / "results" / "results.json").read_text())
    grader_doc = root / "results" / "grader" / "results.json"
    full = json.loads(grader_doc.read_text()) if grader_doc.exists() else {}
    return {"doc": doc, "full": full, "wall": wall, "cpu": cpu}


def show(name: str, r: dict) -> None:
    doc, full = r["doc"], r["full"]
    extra = full.get("extra_data") or {}
    load = os.getloadavg()
    print(f"\n== {name}: score {doc['score']:.2f}, run_autograder {r['wall']:.1f} s wall, "
          f"{r['cpu']:.1f} s CPU (load {load[0]:.2f} {load[1]:.2f}); "
          f"timed_out={bool(doc.get('extra_data', {}).get('timed_out'))}")
    for t in doc["tests"]:
        print(f"  {t['score']:7.3f} / {t.get('max_score', 0):g}  {t['name']}")
    samp = extra.get("sampling")
    if samp:
        print("  sampling:", json.dumps({k: samp[k] for k in samp if k != "why"}))
    secs = extra.get("seconds") or {}
    if secs:
        keep = {k: v for k, v in secs.items() if not k.startswith("check:")}
        print("  seconds:", json.dumps(keep))
    run = extra.get("run") or {}
    if run:
        print("  run:", json.dumps(run))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--subjects", nargs="+", default=["reference", "bug_python_normals"])
    p.add_argument("--rubric", default=str(REPO / "rubrics" / "assignment1.yaml"))
    p.add_argument("--root", default=None, help="reuse a prepared root (skips build and setup)")
    p.add_argument("--full-from", default=None)
    p.add_argument("--cache-from", default=None,
                   help="seed ROOT/cache with another prepared root's cache (same recordings)")
    p.add_argument("--json", default=None, help="write every subject's results here")
    args = p.parse_args(argv)
    if args.root and (Path(args.root) / "venv").exists():
        root = Path(args.root)
    else:
        root = Path(args.root or tempfile.mkdtemp(prefix="autograder-", dir="/tmp"))
        root.mkdir(parents=True, exist_ok=True)
        os.chmod(root, 0o755)
        build_root(Path(args.rubric), root, Path(args.full_from) if args.full_from else None,
                   Path(args.cache_from) if args.cache_from else None)
    print(f"root: {root}", flush=True)
    subs = Path(tempfile.mkdtemp(prefix="gs-subjects-"))
    out = {}
    for name in args.subjects:
        r = run_one(root, submission(name, subs))
        show(name, r)
        out[name] = {"score": r["doc"]["score"], "wall": round(r["wall"], 1),
                     "cpu": round(r["cpu"], 1), "results": r["full"]}
        sys.stdout.flush()
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, allow_nan=False))
    shutil.rmtree(subs, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
