"""Record every check's verdict (score and output text) for many submissions, and diff two records.

A change that only makes the checks faster must leave every verdict as it was. Record before
the change (e.g. with ``PYTHONPATH`` pointing at an export of the old commit), record after,
then diff:

    python bench/verdicts.py record /tmp/before.json                 # bundled recordings
    python bench/verdicts.py record /tmp/before-full.json --bags DIR --only reference bug_no_voxel
    python bench/verdicts.py diff /tmp/before.json /tmp/after.json

Subjects are the reference, the skeleton and every variant of
``fixtures/submissions/variants/make_variants.py``; each is graded by the real ``grader run`` on
the small rubric of ``tests/graderun.py``, on the recordings its expectation names (bundled) or
on ``--bags DIR``. The lag check's text quotes measured times, so only its score is kept.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "fixtures" / "submissions" / "variants"))

import make_variants  # noqa: E402
from graderun import REFERENCE, SKELETON, bags, small_rubric  # noqa: E402

EXPECT = yaml.safe_load((REPO / "tests" / "variants_expect.yaml").read_text())
TIMED = {"lag"}  # checks whose output quotes measured times


def subjects() -> list[str]:
    """Every subject name: reference, skeleton, then the variants in file order."""
    return ["reference", "skeleton", *[v.name for v in make_variants.VARIANTS]]


def _build(name: str, dest: Path) -> Path:
    if name == "reference":
        return REFERENCE
    if name == "skeleton":
        return SKELETON
    return make_variants.build(name, dest)


def _bags_for(name: str) -> list[str]:
    v = EXPECT["variants"].get(name) or {}
    return list(v.get("bags") or EXPECT["defaults"]["bags"])


def verdicts(doc: dict[str, Any]) -> dict[str, Any]:
    """The parts of a results.json that a check's verdict is made of."""
    out: dict[str, Any] = {}
    for t in doc.get("tests", []):
        cid = t["tags"][1]
        out[cid] = {"score": t["score"]}
        if cid not in TIMED:
            out[cid]["output"] = t.get("output", "")
    out["_deductions"] = [
        {"id": d.get("id"), "points": d.get("points"), "reason": d.get("reason")}
        for d in doc.get("extra_data", {}).get("deductions", [])
    ]
    out["_score"] = doc.get("score")
    return out


def grade(name: str, tmp: Path, rubric: Path, bag_dir: Path) -> tuple[str, dict[str, Any]]:
    """Grade one subject with ``python -m grader.cli run`` and return its verdicts."""
    sub = _build(name, tmp / "subs")
    out = tmp / "out" / name
    t0 = time.monotonic()
    p = subprocess.run(
        [sys.executable, "-m", "grader.cli", "run", str(sub), "--out", str(out),
         "--rubric", str(rubric), "--bags", str(bag_dir)],
        capture_output=True, text=True, timeout=3600, env=dict(os.environ),
    )
    res = out / "results.json"
    if not res.is_file():
        return name, {"_error": f"exit {p.returncode}: {p.stderr[-2000:]}"}
    doc = json.loads(res.read_text())
    got = verdicts(doc)
    got["_seconds"] = round(time.monotonic() - t0, 1)
    got["_grader_seconds"] = doc.get("extra_data", {}).get("seconds")
    return name, got


def record(path: Path, only: list[str] | None, bags_dir: Path | None, jobs: int) -> int:
    """Grade the subjects and write their verdicts to ``path`` as JSON."""
    names = only or subjects()
    tmp = Path(tempfile.mkdtemp(prefix="verdicts-"))
    rubric = small_rubric(tmp)
    bag_dirs: dict[tuple[str, ...], Path] = {}
    tasks = []
    for n in names:
        if bags_dir is not None:
            tasks.append((n, bags_dir))
            continue
        key = tuple(_bags_for(n))
        if key not in bag_dirs:
            d = tmp / ("bags-" + "-".join(key))
            d.mkdir()
            bag_dirs[key] = bags(d, list(key))
        tasks.append((n, bag_dirs[key]))
    with ThreadPoolExecutor(jobs) as ex:
        done = {}
        for name, got in ex.map(lambda t: grade(t[0], tmp, rubric, t[1]), tasks):
            done[name] = got
            print(f"{name}: {got.get('_score', got.get('_error'))} ({got.get('_seconds')} s)",
                  flush=True)
    path.write_text(json.dumps(done, indent=1, sort_keys=True))
    return 0


def diff(a_path: Path, b_path: Path) -> int:
    """Print every verdict that differs between two records; exit 1 when any does."""
    a, b = json.loads(a_path.read_text()), json.loads(b_path.read_text())
    bad = 0
    for name in sorted(set(a) | set(b)):
        va, vb = a.get(name), b.get(name)
        if va is None or vb is None:
            print(f"{name}: only in {'the first' if vb is None else 'the second'} record")
            continue
        for key in sorted((set(va) | set(vb)) - {"_seconds", "_grader_seconds"}):
            if va.get(key) != vb.get(key):
                bad += 1
                print(f"{name} {key}:\n  before: {va.get(key)!r}\n  after:  {vb.get(key)!r}")
    print(f"{bad} verdicts differ" if bad else "all verdicts identical")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("out", type=Path)
    r.add_argument("--only", nargs="*")
    r.add_argument("--bags", type=Path, help="grade every subject on this folder instead")
    r.add_argument("--jobs", type=int, default=2)
    d = sub.add_parser("diff")
    d.add_argument("a", type=Path)
    d.add_argument("b", type=Path)
    args = ap.parse_args(argv)
    if args.cmd == "record":
        return record(args.out, args.only, args.bags, args.jobs)
    return diff(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
