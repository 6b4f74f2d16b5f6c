"""Gradescope: ``grader gradescope build`` makes autograder.zip; ``run`` is its run_autograder."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any

from grader.build import BuildError
from grader.container import RECOMMENDED_MB, ContainerLimits, read_limits
from grader.rubric import Rubric, RubricError, load_rubric
from grader.yamlfile import load_yaml

EXIT_OK, EXIT_USAGE, EXIT_FAULT = 0, 2, 3
GLOBAL_LIMIT = 600.0  # Gradescope's default time limit for the whole run
MARGIN = 60.0  # our own deadline comes first, so the final results.json is ours
# Of our deadline, what the grader's own work may need at 1280x720 (decode, checks, the
# reference's timing, the report) on one CPU; the student's node gets the rest, so a slow node
# is sampled rather than cut off. The grader's work is one thread: on less than one CPU
# (Gradescope's default is half of one) it takes longer in proportion, and the reserve with
# it (node_seconds): 90 s on a CPU or more, 180 s on half a CPU (the node gets 450 s or 360 s
# of 540). Measured by bench/container.py on 2 cores shared at load 8: all but the node's run
# took 24 s for the reference (every frame of the 8 recordings checked) and 25 s for a node
# publishing five full-size clouds (sampled) at 0.5 CPU, 35 s for the latter at 1 CPU.
# Not applied to a deadline too short to split (tests).
GRADER_RESERVE = 90.0
# However little CPU there is, the node keeps this share of the deadline.
NODE_FLOOR = 1 / 3
SUPERVISED = "GRADER_GS_SUPERVISED"  # set in the grading child of run_autograder's supervisor
HIDDEN_VISIBILITY = "after_published"
TEST_KEYS = {"name", "number", "score", "max_score", "status", "output", "output_format",
             "tags", "visibility", "extra_data", "name_format"}

SETUP_SH = """#!/usr/bin/env bash
# Gradescope image setup (Ubuntu 22.04): Python 3.10 in a venv with the grader and its
# dependencies from PyPI, then the 1280x720 recordings (and the timing recording) rendered,
# decoded and labelled into the image's cache.
# AUTOGRADER_ROOT (default /autograder) and GRADER_SETUP_PYTHON (an interpreter to make the
# venv from instead of Ubuntu's python3.10, e.g. another image's) override the defaults; the
# grader's tests install a temporary root this way, exactly as here.
set -euo pipefail
ROOT="${{AUTOGRADER_ROOT:-/autograder}}"
SRC="$ROOT/source"
PY="${{GRADER_SETUP_PYTHON:-}}"
if [ -z "$PY" ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update
  apt-get install -y --no-install-recommends python3.10 python3.10-venv python3-pip ca-certificates
  PY=python3.10
fi
"$PY" -m venv "$ROOT/venv"
"$ROOT/venv/bin/python" -m pip install --upgrade pip
"$ROOT/venv/bin/python" -m pip install "$SRC"/{wheel}
# Installed, the wheel (every recording's truth inside) is not needed again. The student's
# worker never sees source/ or the venv beyond its site-packages (its allowlist root); removing
# and locking (prepare, below) are a second line, not the protection.
rm -f "$SRC"/{wheel}
chmod 755 "$ROOT" "$ROOT/venv"
GRADER_CACHE="$ROOT/cache" "$ROOT/venv/bin/python" -m grader.gradescope prepare \\
    --root "$ROOT" --rubric "$SRC/rubric/{rubric}"
"""

RUN_AUTOGRADER = """#!/usr/bin/env bash
# Gradescope entry point: grades /autograder/submission into /autograder/results/results.json.
# AUTOGRADER_ROOT, GRADER_PYTHON, GRADER_CACHE, GRADER_GS_TIMEOUT and GRADER_GS_QUICK (1: the
# bundled 320x180 recordings, for tests) override the defaults.
ROOT="${{AUTOGRADER_ROOT:-/autograder}}"
export GRADER_CACHE="${{GRADER_CACHE:-$ROOT/cache}}"
PY="${{GRADER_PYTHON:-$ROOT/venv/bin/python}}"
# Not the caller's folder: python -m puts it first on sys.path.
cd "$ROOT"
exec "$PY" -m grader.gradescope run --root "$ROOT" --rubric "$ROOT/source/rubric/{rubric}"
"""


# -- building the zip ---------------------------------------------------------------------


def build_grader_wheel(out_dir: Path, root: Path | None = None) -> Path:
    """Build the full (instructor) wheel: reference, every check and recording included."""
    from grader.resources import package_dir

    root = root or package_dir().parent
    if not (root / "pyproject.toml").is_file():
        raise BuildError(f"{root}: no pyproject.toml (build from a checkout of the grader)")
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out_dir)]
    try:
        import hatchling  # noqa: F401 - present: build offline, without isolation
        cmd.append("--no-build-isolation")
    except ImportError:
        pass
    proc = subprocess.run([*cmd, str(root)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"pip wheel failed:\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
    built = sorted(Path(out_dir).glob("*.whl"))
    if len(built) != 1:
        raise BuildError(f"pip wheel made {len(built)} wheels, expected one")
    return built[0]


def _add(zf: zipfile.ZipFile, name: str, data: bytes, mode: int = 0o644) -> None:
    info = zipfile.ZipInfo(name, date_time=(2020, 2, 2, 0, 0, 0))
    info.external_attr = (0o100000 | mode) << 16
    info.compress_type = zipfile.ZIP_DEFLATED
    zf.writestr(info, data)


def rubric_files(rubric: Rubric) -> dict[str, bytes]:
    """The rubric and the files it names, by path relative to the zip's ``rubric/``.

    Support files outside the rubric's folder are brought beside it and the YAML's paths
    rewritten, so the copy in the zip is self-contained.
    """
    import yaml

    path = Path(rubric.path)
    base = path.parent.resolve()
    files: dict[str, bytes] = {}
    moved = {}
    for key, p in (("scan_rules", rubric.scan_rules), ("questions", rubric.questions)):
        if p is None or not Path(p).is_file():
            continue
        try:
            rel = Path(p).resolve().relative_to(base).as_posix()
        except ValueError:
            rel = f"{path.stem}/{Path(p).name}"
            moved[key] = rel
        files[rel] = Path(p).read_bytes()
    if moved:
        doc = load_yaml(path.read_text("utf-8"))
        doc.update(moved)
        files[path.name] = yaml.safe_dump(doc, sort_keys=False).encode()
    else:
        files[path.name] = path.read_bytes()
    return files


def build_autograder_zip(out: Path, rubric: Rubric) -> Path:
    """Write autograder.zip: setup.sh and run_autograder at the root, the grader's wheel
    (rubrics, reference and recordings inside), and the rubric used under ``rubric/``.

    Args:
        out: The zip to write.
        rubric: The rubric the autograder grades with.

    Returns:
        The zip's path.

    Raises:
        BuildError: The wheel cannot be built.
    """
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="grader-gs-") as tmp:
        wheel = build_grader_wheel(Path(tmp))
        with zipfile.ZipFile(out, "w") as zf:
            name = Path(rubric.path).name
            _add(zf, "setup.sh", SETUP_SH.format(wheel=wheel.name, rubric=name).encode(), 0o755)
            _add(zf, "run_autograder", RUN_AUTOGRADER.format(rubric=name).encode(), 0o755)
            _add(zf, wheel.name, wheel.read_bytes())
            for rel, data in rubric_files(rubric).items():
                _add(zf, f"rubric/{rel}", data)
    return out


def cli_gradescope_build(args: argparse.Namespace) -> int:
    """``grader gradescope build [--out autograder.zip] [--rubric FILE]``."""
    try:
        rubric = load_rubric(args.rubric)
    except RubricError as exc:
        print(f"grader gradescope build: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        path = build_autograder_zip(Path(args.out), rubric)
    except (BuildError, ValueError) as exc:
        print(f"grader gradescope build: {exc}", file=sys.stderr)
        return EXIT_FAULT
    print(f"autograder: {path}")
    return EXIT_OK


# -- locking the grader's files away from the student's code --------------------------------


def _chmod_tree(path: Path) -> None:
    for dirpath, _dirnames, filenames in os.walk(path):
        os.chmod(dirpath, 0o700)
        for f in filenames:
            p = os.path.join(dirpath, f)
            if not os.path.islink(p):
                os.chmod(p, 0o600)


def lock_down(root: Path) -> list[str]:
    """Make the grader's private files unreadable to anyone but root.

    The student's worker drops to uid nobody after its imports (``grader.sandbox.limits``);
    what it may still read is Python, the venv's libraries, ``grader.sandbox`` and the frame
    cache. The rubric, reference, truth, checks and this source folder are closed to it.

    Args:
        root: The ``/autograder`` folder.

    Returns:
        What could not be locked, and why.
    """
    import grader
    from grader.recordings.parsedcache import parsed_root
    from grader.resources import cache_dir

    if os.geteuid() != 0:
        return ["not root: permissions left as they are"]
    notes = []
    pkg = Path(grader.__file__).resolve().parent
    # frames-truth: the decoded truth and point labels prepare caches beside the frames.
    targets = [root / "source", cache_dir() / "full", cache_dir() / "truth",
               parsed_root(cache_dir() / "frames")]
    if (pkg.parent / "pyproject.toml").exists():
        notes.append(f"{pkg} is a source checkout, not an installed grader: left readable")
    else:
        targets += [pkg / "_data", pkg / "checks"]
    for t in targets:
        if t.exists():
            try:
                _chmod_tree(t)
            except OSError as exc:
                notes.append(f"cannot lock {t}: {exc.strerror}")
    return notes


def prepare(rubric: Rubric, root: Path, quick: bool = False) -> None:
    """Image setup: render the 1280x720 recordings and the timing recording, warm the frame
    and decode caches, lock files away."""
    from types import SimpleNamespace

    from grader.grade.recordings import load_recording, recording_paths
    from grader.progress import Progress
    from grader.recordings.framecache import cached_frames
    from grader.resources import cache_dir

    frames = cache_dir() / "frames"
    progress = Progress.for_stream(sys.stderr)
    opts = SimpleNamespace(bags=None, rubric=rubric, quick=quick)
    # The 1280x720 recordings (public and hidden) rendered, decoded and labelled in the image,
    # so a run only reads them.
    for name, path, truth in recording_paths(opts, progress):
        load_recording(name, path, truth, rubric.topic, frames)
    name = rubric.timing.get("recording")
    if name:
        from grader.recordings.generate import ensure_full

        cached_frames(ensure_full(name), frames, rubric.topic)
    os.chmod(cache_dir(), 0o755)
    os.chmod(frames, 0o755)
    for note in lock_down(root):
        print(f"grader gradescope prepare: {note}", file=sys.stderr)


# -- results in Gradescope's format ---------------------------------------------------------


class _Deadline(BaseException):
    """Our own time limit (a BaseException, so no ``except Exception`` swallows it)."""


def _visibility(rubric: Rubric) -> dict[str, str]:
    return {c.id: "visible" if c.public else HIDDEN_VISIBILITY for c in rubric.checks()}


def placeholder_tests(rubric: Rubric, done: dict[str, dict], why: str) -> list[dict[str, Any]]:
    """Every rubric check as a test: those done as scored, the rest as not run (and why)."""
    vis = _visibility(rubric)
    tests = []
    for n, spec in enumerate(rubric.checks(), start=1):
        if spec.id in done:
            t = dict(done[spec.id])
        else:
            t = {"name": spec.name, "score": 0.0, "max_score": spec.points, "status": "failed",
                 "output": f"Not run: {why}", "output_format": "text",
                 "tags": [spec.category, spec.id]}
        t["number"] = str(n)
        t["visibility"] = vis[spec.id]
        tests.append(t)
    return tests


def _test_from_check(res: Any) -> dict[str, Any]:
    return {"name": res.name, "score": round(float(res.score), 4),
            "max_score": round(float(res.max_score), 4), "status": res.status,
            "output": res.output, "output_format": "text", "tags": [res.category, res.id]}


def gradescope_results(doc: dict[str, Any], rubric: Rubric) -> dict[str, Any]:
    """Turn a grader results document into what Gradescope shows, hidden checks kept hidden.

    Hidden checks keep ``after_published`` visibility and lose their evidence; the top-level
    output drops their lines; deductions become visible tests so the total explains itself.

    Args:
        doc: ``results.json`` as ``grader run`` writes it.
        rubric: The rubric.

    Returns:
        A Gradescope results document.
    """
    hidden = {c.id: c.name for c in rubric.checks() if not c.public}
    tests = []
    for t in doc.get("tests", []):
        t = {k: v for k, v in t.items() if k in TEST_KEYS}
        cid = (t.get("tags") or ["", ""])[-1]
        if cid in hidden:
            t["visibility"] = HIDDEN_VISIBILITY
            t.pop("extra_data", None)
        tests.append(t)
    extra = doc.get("extra_data") or {}
    for d in extra.get("deductions") or []:
        tests.append({"name": f"Deduction: {d.get('id')}", "number": str(len(tests) + 1),
                      "score": d.get("points", 0.0), "max_score": 0.0, "status": "failed",
                      "output": d.get("reason", ""), "output_format": "text",
                      "visibility": "visible", "tags": ["deduction", str(d.get("id"))]})
    names = tuple(hidden.values())
    output = "\n".join(line for line in str(doc.get("output", "")).splitlines()
                       if not (names and line.startswith(names)))
    cats = {k: v for k, v in (extra.get("categories") or {}).items()
            if any(c.public for c in rubric.category(k).checks)} if extra.get("categories") else {}
    return {
        "score": float(doc.get("score", 0.0)),
        "execution_time": float(doc.get("execution_time", 0.0)),
        "output": output,
        "output_format": "text",
        "visibility": "visible",
        "stdout_visibility": "hidden",
        "tests": tests,
        "extra_data": {
            "grader_version": extra.get("grader_version"),
            "rubric": extra.get("rubric"),
            "submission_sha256": extra.get("submission_sha256"),
            "graded_file": extra.get("graded_file"),
            "grader_fault": bool(extra.get("grader_fault")),
            "categories": cats,
            "review": [r for r in extra.get("review") or [] if r.get("kind") not in hidden],
            "isolation": extra.get("isolation") or [],
            "container": extra.get("container"),
        },
    }


def _write(doc: dict[str, Any], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n", "utf-8")
    tmp.replace(path)


def node_seconds(timeout: float, limits: ContainerLimits) -> float | None:
    """Of our deadline, the seconds the student's node gets: what the grader's work leaves.

    The grader's own work (:data:`GRADER_RESERVE` on one CPU) runs on one thread, so it
    takes ``GRADER_RESERVE / cpus`` on less than one CPU: at Gradescope's default half CPU,
    180 s of a 540 s deadline, leaving the node 360 s. The node keeps at least
    :data:`NODE_FLOOR` of the deadline.

    Args:
        timeout: Our deadline in seconds.
        limits: The container's limits.

    Returns:
        The node's seconds; None for a deadline too short to split (tests): the rubric's own.
    """
    if timeout <= 2 * GRADER_RESERVE:
        return None
    return max(timeout - limits.wall_seconds(GRADER_RESERVE), NODE_FLOOR * timeout)


def settings_advice(limits: ContainerLimits) -> str:
    """What to choose in the assignment's Autograder Settings, for the TA."""
    return (f"In the assignment's Autograder Settings, choose at least {RECOMMENDED_MB} MB of "
            f"memory (this container has {limits.available_mb} MB), then regrade.")


def memory_results(rubric: Rubric, limits: ContainerLimits, why: str,
                   previous: dict[str, Any] | None, execution_time: float) -> dict[str, Any]:
    """A visible result for a container too small for the grader itself.

    Checks the grade had scored before (``previous``: the partial results.json) keep their
    score; the rest say why they did not run. A grader fault: the student is not charged.

    Args:
        rubric: The rubric.
        limits: The container's limits.
        why: What happened ("the grader was killed by the kernel's OOM killer ...").
        previous: The partial results written so far, if any.
        execution_time: Seconds since the run began.

    Returns:
        The results document.
    """
    done = {}
    for t in (previous or {}).get("tests") or []:
        cid = (t.get("tags") or ["", ""])[-1]
        if not str(t.get("output", "")).startswith("Not run"):
            done[cid] = {k: v for k, v in t.items() if k not in ("number", "visibility")}
    output = (f"The autograder ran out of memory: {why}. This is not the submission's fault, "
              f"and a TA has been told. Checks not listed as scored did not run. "
              f"{settings_advice(limits)}")
    return {"score": round(sum(float(t["score"]) for t in done.values()), 4),
            "execution_time": round(execution_time, 3), "output": output,
            "output_format": "text", "visibility": "visible", "stdout_visibility": "hidden",
            "tests": placeholder_tests(rubric, done, f"the autograder ran out of memory ({why})"),
            "extra_data": {"partial": True, "out_of_memory": True, "grader_fault": True,
                           "container": limits.to_dict(),
                           "review": [{"item": "container", "kind": "container-memory",
                                       "why": f"{why}. {settings_advice(limits)}"}]}}


def run_autograder(root: Path, rubric: Rubric, timeout: float,
                   quick: bool = False, limits: ContainerLimits | None = None) -> dict[str, Any]:
    """Grade ``root/submission`` into ``root/results/results.json``, partial results first.

    A results.json with every check "not run yet" is written before grading starts and again
    after each check, so a run killed by Gradescope's global limit still shows per-check
    output. Our own deadline (``timeout``) comes before that limit and ends the run cleanly.
    The node's share of it is planned on the CPUs the container has (:func:`node_seconds`);
    a container with less memory than the grader itself needs gets a result saying which
    Autograder Settings to choose, without grading.

    Args:
        root: The ``/autograder`` folder.
        rubric: The rubric.
        timeout: Seconds before we stop and write what we have.
        quick: Grade on the bundled 320x180 recordings (tests), not the 1280x720 default.
        limits: The container's limits (default: read from the cgroup).

    Returns:
        The final results document.
    """
    from grader.run import GradeOptions, grade

    started = time.monotonic()
    limits = limits or read_limits()
    results = root / "results" / "results.json"
    if limits.too_small():
        doc = memory_results(rubric, limits, f"the container has {limits.memory_mb} MB, less "
                             "than the grader itself needs", None, time.monotonic() - started)
        _write(doc, results)
        return doc
    notes = lock_down(root)
    done: dict[str, dict] = {}
    pending = ("the autograder stopped before this check ran (the whole run hit its time "
               "limit, or is still running)")
    share = node_seconds(timeout, limits)
    container = {**limits.to_dict(), "deadline_seconds": round(timeout, 1),
                 "node_seconds": None if share is None else round(share, 1)}

    def partial(why: str, output: str) -> dict[str, Any]:
        return {"score": round(sum(float(t["score"]) for t in done.values()), 4),
                "execution_time": round(time.monotonic() - started, 3), "output": output,
                "output_format": "text", "visibility": "visible", "stdout_visibility": "hidden",
                "tests": placeholder_tests(rubric, done, why),
                "extra_data": {"partial": True, "notes": notes, "container": container}}

    running = ("Grading is running, or was stopped by the time limit before it finished. "
               "Checks not listed as scored did not run.")
    _write(partial(pending, running), results)

    def on_check(res: Any) -> None:
        done[res.id] = _test_from_check(res)
        _write(partial(pending, running), results)

    def alarm(_sig: int, _frame: Any) -> None:
        raise _Deadline()

    opts = GradeOptions(submission=root / "submission", out=root / "results" / "grader",
                        rubric=rubric, on_check=on_check, label="submission", quick=quick,
                        submission_seconds=share, container=limits)
    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, max(1.0, timeout))
    try:
        graded = grade(opts)
    except _Deadline:
        why = f"grading ran past the autograder's {timeout:.0f} s limit"
        doc = partial(why, f"Grading did not finish: {why}. Checks that finished are scored; "
                      "the rest did not run. A TA has been told.")
        doc["extra_data"].update(partial=True, timed_out=True)
        _write(doc, results)
        return doc
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    doc = gradescope_results(graded.results, rubric)
    doc["extra_data"]["notes"] = notes
    doc["extra_data"]["container"] = {**(doc["extra_data"].get("container") or {}), **container}
    _write(doc, results)
    return doc


def _set_oom_score(value: int) -> None:
    try:
        with open("/proc/self/oom_score_adj", "w") as fh:
            fh.write(str(value))
    except OSError:
        pass  # not root (lowering needs it), or no /proc: the kernel's own choice stands


def supervise(argv: list[str], root: Path, rubric: Rubric) -> int:
    """Run the grade in a child process; if the kernel kills it, say so in results.json.

    In a container the kernel's OOM killer ends a process that takes the container past its
    memory limit with SIGKILL, which nothing in that process can catch; Gradescope would
    show a bare "Killed". This parent only waits (a few MB, never the OOM killer's choice), so
    it can write a result that names the container's memory and the settings to choose.

    Args:
        argv: The command line of ``run``, passed on to the child.
        root: The ``/autograder`` folder.
        rubric: The rubric (for the tests of the result).

    Returns:
        The exit status for run_autograder: 0 whenever a result was written.
    """
    limits = read_limits()
    kills = limits.oom_kills()
    started = time.monotonic()
    _set_oom_score(-500)
    proc = subprocess.Popen([sys.executable, "-m", "grader.gradescope", *argv],
                            env=dict(os.environ, **{SUPERVISED: "1"}),
                            preexec_fn=lambda: _set_oom_score(0))
    while True:
        try:
            rc = proc.wait()
            break
        except KeyboardInterrupt:
            continue
    if rc >= 0:
        return rc
    after = limits.oom_kills()
    results = root / "results" / "results.json"
    try:
        previous = json.loads(results.read_text("utf-8"))
    except (OSError, ValueError):
        previous = None
    mem = f"{limits.memory_mb} MB" if limits.memory_bytes is not None else (
        f"no memory limit of its own ({limits.available_mb} MB machine)")
    if kills is not None and after is not None and after > kills:
        why = f"the grader was killed by the kernel's OOM killer: the container has {mem}"
    else:
        why = (f"the grader was killed ({_signal_name(-rc)}), most likely out of memory: the "
               f"container has {mem}")
    _write(memory_results(rubric, limits, why, previous, time.monotonic() - started), results)
    print(f"grader gradescope: {why}", file=sys.stderr)
    return EXIT_OK


def _signal_name(sig: int) -> str:
    try:
        return signal.Signals(sig).name
    except ValueError:
        return f"signal {sig}"


def main(argv: list[str] | None = None) -> int:
    """``python -m grader.gradescope run|prepare --root DIR --rubric FILE``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(prog="python -m grader.gradescope")
    p.add_argument("action", choices=["run", "prepare"])
    p.add_argument("--root", default=os.environ.get("AUTOGRADER_ROOT", "/autograder"))
    p.add_argument("--rubric", default=None)
    p.add_argument("--timeout", type=float, default=None, help="seconds (default: under 10 min)")
    args = p.parse_args(argv)
    try:
        rubric = load_rubric(args.rubric)
    except RubricError as exc:
        print(f"grader gradescope: {exc}", file=sys.stderr)
        return EXIT_USAGE
    root = Path(args.root)
    quick = os.environ.get("GRADER_GS_QUICK") == "1"
    if args.action == "prepare":
        prepare(rubric, root, quick)
        return EXIT_OK
    if os.environ.get(SUPERVISED) != "1":
        return supervise(argv, root, rubric)
    env = os.environ.get("GRADER_GS_TIMEOUT")
    timeout = args.timeout or (float(env) if env else GLOBAL_LIMIT - MARGIN)
    run_autograder(root, rubric, timeout, quick)
    # Exit 0 whenever results.json was written (a grader fault is said inside it), so
    # Gradescope shows our explanation rather than a generic autograder failure.
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
