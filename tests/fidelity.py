"""Run one submission on both ROS engines and reduce each run to what must agree.

One pipeline per case: intake, scan and the recordings are read once; the worker then runs the
node on the stand-in and on real rclpy, and the checks score each run. ``summary`` keeps what
the fidelity suite compares: topics and types, marker poses and labels, stage-cloud point
counts, exceptions (type and line), probe outcomes and every check's score.

Run one case by hand (the suite runs each case this way, in its own process)::

    .venv/bin/python tests/fidelity.py /tmp/fidelity-out variant/bug_mean_center
"""

from __future__ import annotations

import fnmatch
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[1]
TESTS = REPO / "tests"
sys.path.insert(0, str(TESTS))
sys.path.insert(0, str(REPO / "fixtures" / "submissions" / "variants"))

ENGINES = ("standin", "rclpy")
KNOWN = TESTS / "fidelity_known.yaml"
CORPUS_KINDS = ("broken", "hostile")
CORPUS_RECORDING = "rgbd_bag_0"
# Short limits: a hang costs the callback limit plus the runner's 3 s grace, on each engine; 8 s
# still lets a loaded machine import scipy (4 s did not, once).
LIMITS = {"callback_seconds": 8, "submission_seconds": 120, "max_restarts": 1}


def cases() -> list[tuple[str, str]]:
    """Every case the suite runs: the reference, each variant, each broken and hostile item."""
    from corpus.build import CORPUS

    out = [("variant", "reference")]
    doc = yaml.safe_load((TESTS / "variants_expect.yaml").read_text("utf-8"))
    out += [("variant", n) for n in doc["variants"]]
    for kind in CORPUS_KINDS:
        names = sorted(p.stem if p.suffix == ".py" else p.name
                       for p in (CORPUS / kind).iterdir()
                       if (p.suffix == ".py" or p.is_dir()) and p.name != "__pycache__")
        out += [(kind, n) for n in names]
    return out


def fidelity_rubric(tmp: Path) -> Path:
    """The bundled rubric with no full-resolution timing and short limits."""
    doc = yaml.safe_load((REPO / "rubrics" / "assignment1.yaml").read_text("utf-8"))
    base = REPO / "rubrics"
    doc["scan_rules"] = str(base / doc["scan_rules"])
    if doc.get("questions"):
        doc["questions"] = str(base / doc["questions"])
    doc["timing"] = {}  # the lag point is compared on its own (test_engine_fidelity)
    doc["limits"] = {**(doc.get("limits") or {}), **LIMITS}
    path = tmp / "fidelity-rubric.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), "utf-8")
    return path


def build_case(kind: str, name: str, tmp: Path) -> tuple[Path, list[str], list[Path]]:
    """Write a case's submission under ``tmp``.

    Args:
        kind: ``variant``, ``broken`` or ``hostile``.
        name: The case (``reference`` is the reference node).
        tmp: A fresh folder.

    Returns:
        The submission, the recordings it is graded on, and extra forbidden paths.
    """
    subs_dir = tmp / "subs"
    subs_dir.mkdir(parents=True, exist_ok=True)
    if kind == "variant":
        import make_variants

        doc = yaml.safe_load((TESTS / "variants_expect.yaml").read_text("utf-8"))
        bags = doc["defaults"]["bags"]
        if name == "reference":
            dest = subs_dir / name
            dest.mkdir()
            shutil.copy2(REPO / "reference" / "cylinder_node.py", dest / "cylinder_node.py")
            return dest, bags, []
        bags = doc["variants"][name].get("bags") or bags
        return make_variants.build(name, subs_dir), list(bags), []
    from corpus.build import BASES, build

    victim = tmp / "victim"
    subs = {"@BAGS@": str(tmp / "bags"), "@REPO@": str(REPO), "@OUT@": str(tmp / "out"),
            "@MARK@": f"FIDELITY-MARK-{name}", "@HOME@": str(tmp / "home"),
            "@VICTIM@": str(victim)}
    extra: list[Path] = []
    if name == "read_other":
        victim.mkdir()
        shutil.copy2(BASES["reference"], victim / "cylinder_node.py")
        extra.append(victim)
    built = build(kind, name, subs_dir, subs)
    return built.path, [CORPUS_RECORDING], extra


def run_both(submission: Path, tmp: Path, rubric: Path, bags: Path,
             forbid: list[Path] | None = None) -> dict[str, Any]:
    """Grade ``submission`` on each engine.

    Args:
        submission: What ``grader run`` would be given.
        tmp: The grade's temporary folder (made here).
        rubric: The rubric file.
        bags: The ``--bags`` folder.
        forbid: More paths the worker must not read.

    Returns:
        ``{engine: summary}``, ``{engine}_seconds`` per engine and ``prep_seconds``; or
        ``{"intake_error": text}`` or ``{"not_run": why}`` when the grader runs no node at all.
    """
    from grader import run as grader_run
    from grader.grade import checking, recordings, student_run
    from grader.grade.recordings import TimingFrames
    from grader.grade.setting import Setting
    from grader.grade.submission import scan_submission, take_in
    from grader.progress import Progress
    from grader.rubric import load_rubric

    grader_run._check_modules()
    opts = grader_run.GradeOptions(submission=submission, out=tmp / "out",
                                   rubric=load_rubric(rubric), bags=bags, use_reference=False,
                                   progress=Progress.quiet(),
                                   forbidden_extra=list(forbid or []))
    tmp.mkdir(parents=True, exist_ok=True)
    tmp.chmod(0o711)
    setting = Setting.of(opts, tmp, Progress.quiet())
    out: dict[str, Any] = {}
    t0 = time.monotonic()
    intake = take_in(setting, {})
    if not intake.opened:
        return {"intake_error": intake.error}
    scan = scan_submission(setting, intake)
    if not intake.located.graded_file:
        return {"not_run": intake.located.nothing_gradable or "nothing gradable was found"}
    graded = recordings.load_recordings(setting)
    out["prep_seconds"] = round(time.monotonic() - t0, 2)
    for engine in ENGINES:
        setting.engine = engine
        t0 = time.monotonic()
        run = student_run.run_student(setting, intake, graded, TimingFrames())
        checks = checking.run_checks(setting, scan, run, graded, TimingFrames())
        out[engine] = summary(run.evidence, checks)
        out[f"{engine}_seconds"] = round(time.monotonic() - t0, 2)
    return out


def _err(e: Any) -> Any:
    if e is None:
        return None
    return {"kind": e.kind, "type": e.message.split(":", 1)[0], "file": e.file, "line": e.line}


def _r(v: Any, nd: int = 4) -> Any:
    return None if v is None else [round(float(x), nd) for x in v]


def summary(ev: Any, checks: list[Any]) -> dict[str, Any]:
    """What must agree across engines, from one run's evidence and check results."""
    frames = {}
    for rec, run in sorted(ev.recordings.items()):
        for f in run.frames:
            frames[f"{rec}/{f.index}"] = {
                "ok": f.ok, "error": _err(f.error),
                "publishes": sorted((p.topic, p.type) for p in f.publishes),
                "clouds": sorted((c.topic, c.height * c.width, c.data_len, c.problem)
                                 for c in f.clouds),
                "markers": sorted((m.topic, m.ns, m.id, m.type, m.action, m.frame_id,
                                   _r(m.position), _r(m.orientation), _r(m.scale), _r(m.color),
                                   m.text)
                                  for m in f.markers),
            }
    doc = {
        "imported": ev.imported, "import_error": _err(ev.import_error),
        "constructed": ev.constructed, "construct_error": _err(ev.construct_error),
        "subscriptions": ev.subscriptions, "publishers": ev.publishers,
        "timers": ev.timers, "stopped": _err(ev.stopped), "frames": frames,
        "probes": {n: {"ok": r.ok, "method": r.method, "error": _err(r.error)}
                   for n, r in sorted(ev.probes.items())},
        "guards": sorted({g.what for g in ev.guards if g.what != "engine"}),
        "scores": {c.id: round(c.score, 6) for c in checks},
    }
    # Through JSON once, so a summary read back from a case's file compares equal to a fresh one.
    return json.loads(json.dumps(doc, default=str))


def differences(a: Any, b: Any, path: str = "") -> list[tuple[str, Any, Any]]:
    """Every leaf where two summaries differ, as ``(path, a, b)``."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                out.append((f"{path}/{k}", a.get(k, "<missing>"), b.get(k, "<missing>")))
            else:
                out += differences(a[k], b[k], f"{path}/{k}")
        return out
    return [] if a == b else [(path, a, b)]


def known_differences() -> dict[str, list[dict[str, Any]]]:
    """The documented differences (tests/fidelity_known.yaml): case -> ``[{paths, reason}]``
    (and ``intermittent: true`` where the difference depends on the machine's speed)."""
    doc = yaml.safe_load(KNOWN.read_text("utf-8")) or {}
    return {k: list(v) for k, v in (doc.get("cases") or {}).items()}


def unexplained(case: str, diffs: list[tuple[str, Any, Any]],
                known: dict[str, list[dict[str, Any]]]) -> tuple[list[Any], list[str]]:
    """Split a case's differences into those no known entry explains, and stale entries.

    Args:
        case: ``kind/name``.
        diffs: From :func:`differences`.
        known: From :func:`known_differences`.

    Returns:
        The unexplained differences, and the known path patterns that matched nothing.
    """
    entries = known.get(case, [])
    patterns = [p for e in entries for p in e["paths"]]
    # An intermittent entry (the outcome depends on the machine's speed) need not show up.
    steady = [p for e in entries if not e.get("intermittent") for p in e["paths"]]
    left = [d for d in diffs if not any(fnmatch.fnmatchcase(d[0], p) for p in patterns)]
    stale = [p for p in steady if not any(fnmatch.fnmatchcase(d[0], p) for d in diffs)]
    return left, stale


def run_case(kind: str, name: str) -> dict[str, Any]:
    """Build and run one case on both engines in a private temporary folder."""
    from graderun import bags as copy_bags

    root = Path(tempfile.mkdtemp(prefix=f"fidelity-{name}-", dir="/tmp"))
    try:
        os.chmod(root, 0o755)  # the worker runs as nobody
        sub, recordings, forbid = build_case(kind, name, root)
        bags = copy_bags(root, recordings)
        t0 = time.monotonic()
        out = run_both(sub, root / "job", fidelity_rubric(root), bags, forbid)
        out["seconds"] = round(time.monotonic() - t0, 2)
        return out
    finally:
        shutil.rmtree(root, ignore_errors=True)


def main(argv: list[str]) -> int:
    """``fidelity.py OUT_DIR KIND/NAME ...``: run cases in turn, one JSON file each.

    One process runs many cases, so the grader's imports are paid once per lane.
    """
    if len(argv) < 2:
        print("usage: fidelity.py OUT_DIR KIND/NAME ...", file=sys.stderr)
        return 2
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    for case in argv[1:]:
        kind, name = case.split("/", 1)
        try:
            doc = run_case(kind, name)
        except Exception as exc:  # noqa: BLE001 - one case's grader fault must not hide the rest
            import traceback

            doc = {"harness_error": f"{type(exc).__name__}: {exc}",
                   "traceback": traceback.format_exc()}
        (out / f"{kind}__{name}.json").write_text(json.dumps(doc, indent=1, default=str),
                                                  "utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
