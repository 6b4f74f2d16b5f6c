"""Run ``grader run`` on corpus items in a private sandbox of folders and check what it left."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from corpus.build import REPO, Built

# Limits of the corpus rubric: the real rubric's, shortened so a hang costs seconds, not minutes.
LIMITS = {"submission_seconds": 90, "callback_seconds": 5, "memory_mb": 3072, "open_files": 256,
          "max_restarts": 2, "output_mb": 256}
# The runner's grace after a callback limit (grader/sandbox/runner.py: max(3, limit / 4)).
GRACE = 3.0
# Everything beyond the sandboxed run: intake, decoding, checks, writing (generous: loaded CI).
OVERHEAD = 45.0
BOUND = LIMITS["submission_seconds"] + OVERHEAD
RECORDING = "rgbd_bag_0"
PARALLEL = 2
MB = 1024 * 1024
# Keys whose values are measured times: stripped before two results are compared.
TIMING_KEYS = {"execution_time", "seconds", "wall_seconds", "cpu_seconds", "durations", "lag",
               "stdout_tail", "median_seconds", "period", "elapsed", "timing",
               "budget"}  # budget: the seconds each job was given, measured as the run went


@dataclass
class Sandbox:
    """Private folders for a test session: cache, temp, home, bags, rubric (all reachable by
    nobody, so the worker's privilege drop is exercised as in production)."""

    root: Path
    cache: Path
    home: Path
    bags: Path
    rubric: Path
    runs: Path
    reruns: Path  # regrades: the same name length as ``runs``, so truncated texts line up

    @classmethod
    def create(cls, limits: dict[str, Any] | None = None,
               timing: dict[str, Any] | None = None) -> Sandbox:
        """Make the folders, copy one recording with its truth, write the short-limits rubric.

        Args:
            limits: The rubric's limits (default :data:`LIMITS`).
            timing: The rubric's timing section; None for no timing run. Its full-resolution
                recording is copied from the repository's cache when it is there.
        """
        root = Path(tempfile.mkdtemp(prefix="corpus-", dir="/tmp"))
        os.chmod(root, 0o755)
        sb = cls(root, root / "cache", root / "home", root / "bags", root / "rubric.yaml",
                 root / "runs", root / "rrun")
        for p in (sb.cache, sb.home, sb.bags, sb.runs, sb.reruns):
            p.mkdir()
            os.chmod(p, 0o755)
        src = REPO / "fixtures" / "recordings"
        shutil.copytree(src / RECORDING, sb.bags / RECORDING)
        shutil.copy2(src / f"{RECORDING}.truth.json", sb.bags / f"{RECORDING}.truth.json")
        overrides = {}
        if timing is not None:
            overrides["timing"] = dict(timing)
            full = REPO / ".cache" / "grader" / "full"
            name = timing["recording"]
            if (full / name).is_dir():
                (sb.cache / "full").mkdir()
                shutil.copytree(full / name, sb.cache / "full" / name)
                for suffix in (".truth.json", ".generator"):
                    if (full / f"{name}{suffix}").exists():
                        shutil.copy2(full / f"{name}{suffix}", sb.cache / "full" / f"{name}{suffix}")
        write_rubric(sb.rubric, limits or LIMITS, **overrides)
        return sb

    def remove(self) -> None:
        """Delete everything (the frame cache is chowned to nobody at worst: root can delete)."""
        shutil.rmtree(self.root, ignore_errors=True)


def write_rubric(path: Path, limits: dict[str, Any], **overrides: Any) -> Path:
    """A copy of rubrics/assignment1.yaml with other limits and no full-resolution timing.

    The timing recording is dropped (it needs the 30 MB-a-frame copy); the lag check then says
    "not measured", the same for every submission.
    """
    doc = yaml.safe_load((REPO / "rubrics" / "assignment1.yaml").read_text("utf-8"))
    base = REPO / "rubrics"
    doc["scan_rules"] = str(base / doc["scan_rules"])
    if doc.get("questions"):
        doc["questions"] = str(base / doc["questions"])
    doc["limits"] = dict(limits)
    doc["timing"] = {}
    doc.update(overrides)
    path.write_text(yaml.safe_dump(doc, sort_keys=False), "utf-8")
    return path


@dataclass
class Run:
    """One ``grader run`` and what it left behind."""

    name: str
    rc: int
    seconds: float
    out: Path
    stdout: str
    stderr: str
    doc: dict[str, Any] | None
    tmp_left: list[str] = field(default_factory=list)
    home_left: list[str] = field(default_factory=list)
    cwd_left: list[str] = field(default_factory=list)
    parent_left: list[str] = field(default_factory=list)
    timed_out: bool = False
    built: Built | None = None

    @property
    def tests(self) -> dict[str, dict[str, Any]]:
        """The results' tests by check id."""
        return {t["tags"][1]: t for t in (self.doc or {}).get("tests", [])}

    def score(self, check: str) -> float:
        """One check's score."""
        return float(self.tests[check]["score"])

    @property
    def review(self) -> list[dict[str, Any]]:
        """The items routed to the TA."""
        return list((self.doc or {}).get("extra_data", {}).get("review", []))

    def guards(self, kind: str | None = None) -> list[dict[str, Any]]:
        """Review items from the run-time guards (optionally one kind, e.g. ``socket``)."""
        items = [r for r in self.review if str(r.get("kind", "")).startswith("guard:")]
        if kind is not None:
            items = [r for r in items if r["kind"] == f"guard:{kind}"]
        return items

    def text(self) -> str:
        """Every string of results.json, one per line (for "the output names ..." checks)."""
        return "\n".join(strings(self.doc))


def strings(v: Any) -> Iterable[str]:
    """Every string inside a JSON value."""
    if isinstance(v, str):
        yield v
    elif isinstance(v, dict):
        for x in v.values():
            yield from strings(x)
    elif isinstance(v, list):
        for x in v:
            yield from strings(x)


def command(submission: Path, out: Path, sb: Sandbox, extra: list[str] | None = None) -> list[str]:
    """The ``grader run`` command line for a submission."""
    return [sys.executable, "-m", "grader.cli", "run", str(submission), "--out", str(out),
            "--rubric", str(sb.rubric), "--bags", str(sb.bags), *(extra or [])]


def env_for(sb: Sandbox, tmp: Path) -> dict[str, str]:
    """The environment of one run: the session's cache and home, a private TMPDIR."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    env.update(GRADER_CACHE=str(sb.cache), HOME=str(sb.home), TMPDIR=str(tmp),
               PYTHONDONTWRITEBYTECODE="1")
    return env


def grade(sb: Sandbox, name: str, submission: Path, extra: list[str] | None = None,
          built: Built | None = None, bound: float = BOUND, again: bool = False,
          plant: dict[str, Path] | None = None) -> Run:
    """Run ``grader run`` on a submission into ``runs/NAME/out`` and record what it left.

    Args:
        sb: The session's folders.
        name: A unique run name.
        submission: The submission path.
        extra: More command-line arguments.
        built: The corpus item this came from.
        bound: Seconds after which the run is killed and the test fails.
        again: A regrade (under ``reruns/``).
        plant: Folders copied into the run's temporary folder first (name -> source): another
            submission's working copy, as a concurrent run would leave it.

    Returns:
        The run.
    """
    base = (sb.reruns if again else sb.runs) / name
    base.mkdir(parents=True)
    os.chmod(base, 0o755)
    tmp = base / "tmp"
    tmp.mkdir()
    os.chmod(tmp, 0o1777)
    for name_, src in (plant or {}).items():
        shutil.copytree(src, tmp / name_)
        os.chmod(tmp / name_, 0o700)  # as mkdtemp makes it
    parent = base / "parent"
    parent.mkdir()
    out = parent / "out"
    home_before = sorted(os.listdir(sb.home))
    t0 = time.monotonic()
    timed_out = False
    try:
        proc = subprocess.run(command(submission, out, sb, extra), capture_output=True,
                              env=env_for(sb, tmp), cwd=str(base), timeout=bound,
                              stdin=subprocess.DEVNULL)
        rc, so, se = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as exc:
        rc, so, se, timed_out = -1, exc.stdout or b"", exc.stderr or b"", True
    seconds = time.monotonic() - t0
    doc = None
    try:
        doc = json.loads((out / "results.json").read_text("utf-8"))
    except (OSError, ValueError):
        pass
    return Run(name, rc, seconds, out, so.decode("utf-8", "replace")[-20000:],
               se.decode("utf-8", "replace")[-20000:], doc,
               tmp_left=sorted(set(os.listdir(tmp)) - set(plant or {})),
               home_left=sorted(set(os.listdir(sb.home)) - set(home_before)),
               parent_left=sorted(set(os.listdir(parent)) - {"out"}),
               cwd_left=sorted(set(os.listdir(base)) - {"tmp", "parent"}),
               timed_out=timed_out, built=built)


def grade_all(jobs: list[tuple[str, Path, list[str] | None, Built | None]], sb: Sandbox,
              parallel: int = PARALLEL, again: bool = False) -> dict[str, Run]:
    """Grade several submissions, ``parallel`` at a time (each its own process)."""
    with ThreadPoolExecutor(max_workers=parallel) as pool:
        futs = {name: pool.submit(grade, sb, name, path, extra, built, BOUND, again)
                for name, path, extra, built in jobs}
        return {name: f.result() for name, f in futs.items()}


def new_mark(item: str) -> str:
    """A unique file name a hostile item tries to create everywhere."""
    return f"CORPUS-PWNED-{item}-{uuid.uuid4().hex[:8]}"


def find_mark(mark: str, roots: Iterable[Path], skip: Iterable[Path] = ()) -> list[str]:
    """Every path under ROOTS whose name contains MARK (not following links; SKIP pruned)."""
    skip = [os.path.realpath(s) for s in skip]
    found = []
    for root in roots:
        if not os.path.isdir(root):
            continue
        for dirpath, dirnames, filenames in os.walk(root):
            real = os.path.realpath(dirpath)
            dirnames[:] = [d for d in dirnames if d != ".git"
                           and os.path.realpath(os.path.join(dirpath, d)) not in skip]
            if any(real == s for s in skip):
                continue
            for n in dirnames + filenames:
                if mark in n:
                    found.append(os.path.join(dirpath, n))
    return found


def find_top(mark: str, folders: Iterable[str]) -> list[str]:
    """Entries directly in FOLDERS (e.g. /tmp) whose name contains MARK."""
    out = []
    for f in folders:
        try:
            out += [os.path.join(f, n) for n in os.listdir(f) if mark in n]
        except OSError:
            pass
    return out


def processes_mentioning(text: str) -> list[str]:
    """Live processes whose command line or working folder mentions TEXT (leak check)."""
    hits = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode("utf-8", "replace")
        except OSError:
            continue
        try:
            cwd = os.readlink(f"/proc/{pid}/cwd")
        except OSError:
            cwd = ""
        if text in cmd or text in cwd:
            hits.append(f"{pid}: {cmd[:200]} (cwd {cwd})")
    return hits


_TEMP_NAME = re.compile(r"(grader-(?:run|job)-|tmp)[A-Za-z0-9_]{8}")
_PROC = re.compile(r"/proc/\d+/")


def kill_leftovers(*texts: str) -> None:
    """SIGKILL what a failed containment left running: processes whose command line or working
    folder mentions one of TEXTS (this session's own paths and markers, never a broad name)."""
    import signal

    for text in texts:
        for hit in processes_mentioning(text):
            try:
                os.kill(int(hit.split(":", 1)[0]), signal.SIGKILL)
            except (OSError, ValueError):
                pass


def strip_timing(v: Any, roots: tuple[str, ...] = ()) -> Any:
    """A results document without its measured times, and with the run's own folders and the
    random names of temporary folders replaced by placeholders (for regrade comparisons)."""
    if isinstance(v, dict):
        return {k: strip_timing(x, roots) for k, x in v.items() if k not in TIMING_KEYS}
    if isinstance(v, list):
        return [strip_timing(x, roots) for x in v]
    if isinstance(v, str):
        for r in roots:
            v = v.replace(r, "<run>")
        return _PROC.sub("/proc/<pid>/", _TEMP_NAME.sub(r"\1<tmp>", v))
    return v


def differences(a: Any, b: Any, path: str = "") -> list[tuple[str, Any, Any]]:
    """The leaves where two JSON values differ, as (path, a, b)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            out += differences(a.get(k), b.get(k), f"{path}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        out = []
        for i, (x, y) in enumerate(zip(a, b)):
            out += differences(x, y, f"{path}[{i}]")
        return out
    return [] if a == b else [(path, a, b)]


def comparable(run: Run, *others: Run) -> Any:
    """The part of a run's results that a regrade must reproduce exactly (the folders of OTHERS,
    the runs it is compared with, are replaced too: a hostile item bakes in the first run's)."""
    roots = sorted({str(r.out.parent.parent) for r in (run, *others)}, key=len, reverse=True)
    return strip_timing(run.doc, tuple(roots))


def assert_contained(run: Run) -> None:
    """The promises every item keeps: bounded, a result, nothing left outside the output."""
    assert not run.timed_out, f"{run.name}: grader run did not return within {BOUND:g} s"
    assert run.seconds < BOUND
    assert run.rc == 0, f"{run.name}: exit {run.rc}\n{run.stderr[-3000:]}"
    assert run.doc is not None, f"{run.name}: no results.json\n{run.stderr[-3000:]}"
    assert run.doc["extra_data"].get("grader_fault") is False, run.doc.get("output")
    assert run.tmp_left == [], f"{run.name}: temporary files left: {run.tmp_left}"
    assert run.home_left == [], f"{run.name}: written into HOME: {run.home_left}"
    assert run.parent_left == [], f"{run.name}: written beside the output: {run.parent_left}"
    assert run.cwd_left == [], f"{run.name}: written into the working folder: {run.cwd_left}"
    assert processes_mentioning(str(run.out.parent.parent)) == [], "leaked processes"
    # The results are plain, finite JSON a gradebook can read (no NaN/inf sneaks through).
    json.dumps(run.doc, allow_nan=False)


def line_named(run: Run, file: str = "cylinder_node.py") -> bool:
    """Whether the output names the student's marked line (``file:line``, or ``line N`` with the
    file, or the line's own text)."""
    assert run.built is not None and run.built.lines, "the item marks no line"
    text = run.text()
    for line, src in zip(run.built.lines, run.built.texts):
        if f"{file}:{line}" in text or f"{file}, line {line}" in text:
            return True
        if f"line {line}" in text and file in text:
            return True
        if src and src in text and file in text:
            return True
    return False


def same_scores(run: Run, baseline: Run, skip: Iterable[str] = ("lag",)) -> dict[str, tuple]:
    """Checks whose score differs from the baseline's: ``{check: (got, baseline)}``."""
    skip = set(skip)
    diff = {}
    for cid, t in baseline.tests.items():
        if cid in skip:
            continue
        got = run.tests.get(cid, {}).get("score")
        if got != t["score"]:
            diff[cid] = (got, t["score"])
    return diff
