"""``grader batch``: every submission in its own child ``grader run``, N at a time, resumable."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, TextIO

from grader.batch import BatchError
from grader.batch.canvas import Submission, collect_submissions, load_roster
from grader.batch.display import BatchDisplay
from grader.batch.gradebook import (
    FAULT,
    GRADED,
    TIMED_OUT,
    Outcome,
    write_grades_csv,
    write_summary_csv,
)
from grader.batch.order import describe as describe_order
from grader.batch.order import expect, longest_first
from grader.batch.plan import JobPlan, plan_jobs
from grader.batch.shards import partition, write_shard
from grader.batch.state import Manifest, job_key, submission_sha256
from grader.results import fault_results, write_results
from grader.rubric import Rubric, RubricError, load_rubric, rubric_fingerprint
from grader.sandbox.hold import HOLD_ENV, waiting

EXIT_OK, EXIT_USAGE, EXIT_FAULT = 0, 2, 3
POLL = 0.2
LOG_TAIL = 4000


def default_timeout(rubric: Rubric) -> float:
    """Seconds one child may take: the rubric's submission limit plus room for the grader's
    own work (decoding, timing the reference, the checks)."""
    limit = float(rubric.limits.get("submission_seconds", 600))
    return limit + max(120.0, 0.5 * limit)


@dataclass
class BatchOptions:
    """What a batch grades and how."""

    input: Path
    out: Path
    rubric: Rubric
    jobs: int | None = None  # None: as many as fit (grader.batch.plan)
    force: bool = False  # run ``jobs`` even when they do not fit
    shard: tuple[int, int] | None = None  # (K, N): grade only the K-th of N parts
    timeout: float | None = None
    bags: Path | None = None
    quick: bool = False  # the bundled 320x180 recordings instead of the 1280x720 default
    roster: Path | None = None
    assignment_id: str = "0"
    assignment_name: str = "Assignment 1"
    similarity: bool = True
    frame_cache: Path | None = None  # default: the user cache's frames/ (shared by batches)
    shared_frames: bool = True  # False: each child decodes into its own cache (for the bench)
    stream: TextIO | None = None  # progress: live on a terminal, a line a grade otherwise
    say: Any = None  # called with the plan's line before grading (default: print to stdout)
    limits: Any = None  # grader.container.ContainerLimits; default: read from the cgroup


@dataclass
class Job:
    """A submission waiting for, or in, its child run."""

    sub: Submission
    sha256: str
    key: str
    out: Path
    proc: subprocess.Popen | None = None
    started: float = 0.0
    log: Any = None
    private_cache: Path | None = None
    held: float = 0.0  # seconds it waited for other grades' timing: not its own time
    ended: float = 0.0


@dataclass
class BatchResult:
    """What a batch did."""

    outcomes: list[Outcome]
    graded: list[str] = field(default_factory=list)  # keys graded in this run
    skipped: list[str] = field(default_factory=list)  # unchanged since the last run
    seconds: float = 0.0
    plan: JobPlan | None = None  # None: nothing was left to grade


# -- the process tree -------------------------------------------------------------------------


def _children_map() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                stat = f.read().decode(errors="replace")
        except OSError:
            continue
        # The command name is in parentheses and may itself hold spaces or parentheses.
        rest = stat[stat.rfind(")") + 2:].split()
        if len(rest) >= 2:
            kids.setdefault(int(rest[1]), []).append(int(entry))
    return kids


def _tree(pid: int) -> list[int]:
    if not os.path.isdir("/proc"):
        return [pid]
    kids = _children_map()
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(kids.get(p, []))
    return out


def kill_tree(pid: int) -> None:
    """Kill a child and everything under it, including workers in their own sessions.

    The tree is stopped first so nothing forks while it is being listed, then killed.
    """
    for sig in (signal.SIGSTOP, signal.SIGKILL):
        for p in reversed(_tree(pid)) if sig == signal.SIGSTOP else _tree(pid):
            for kill in (os.killpg, os.kill):
                try:
                    kill(p, sig)
                except (ProcessLookupError, PermissionError, OSError):
                    pass


# -- results the batch writes itself --------------------------------------------------------


def _log_tail(path: Path) -> str:
    try:
        data = path.read_bytes()[-LOG_TAIL:]
    except OSError:
        return ""
    return data.decode("utf-8", errors="replace")


def timeout_results(rubric: Rubric, job: Job, seconds: float, limit: float) -> dict[str, Any]:
    """The result of a child stopped at the batch's time limit: not scored, the reason said."""
    reason = (
        f"timed out: grading took longer than the batch's limit of {limit:g} s per submission "
        f"(stopped after {seconds:.0f} s). Not scored; a TA should look at this submission."
    )
    doc = fault_results(rubric, reason, _meta(job))
    for t in doc["tests"]:
        t["output"] = "Not graded: grading this submission ran past the time limit."
    doc["output"] = (
        "Grading this submission did not finish within the time limit, so it was stopped and "
        f"not scored.\n\n{reason}"
    )
    doc["execution_time"] = round(seconds, 4)
    doc["extra_data"].update(
        status=TIMED_OUT, reason=reason, grader_fault=False, timed_out=True,
        review=[{"item": "timeout", "why": reason}],
    )
    return doc


def crash_results(rubric: Rubric, job: Job, rc: int | None, log: Path) -> dict[str, Any]:
    """The result of a child that died without writing one: a grader fault, not charged."""
    how = f"was killed by signal {-rc}" if rc is not None and rc < 0 else f"exited with code {rc}"
    reason = f"the grader process {how} without writing a result"
    doc = fault_results(rubric, reason, _meta(job) | {"grader_log_tail": _log_tail(log)})
    doc["extra_data"].update(status=FAULT, reason=reason)
    return doc


def _meta(job: Job) -> dict[str, Any]:
    return {"submission": job.sub.key, "submission_sha256": job.sha256, "graded_file": None}


def _fallback_report(out: Path, doc: dict[str, Any]) -> None:
    from html import escape

    if (out / "report.html").exists():
        return
    try:
        from grader.report import render_report

        render_report(doc, {"fault": doc.get("output", "")}, out)
        if (out / "report.html").exists():
            return
    except Exception:  # the batch's own page below is enough
        pass
    (out / "report.html").write_text(
        "<!doctype html><meta charset=utf-8><title>Not graded</title>"
        f"<h1>{escape(str(doc['extra_data'].get('submission', '')))}: not graded</h1>"
        f"<pre>{escape(doc.get('output', ''))}</pre>",
        encoding="utf-8",
    )


# -- the batch ------------------------------------------------------------------------------


def _frame_root(opts: BatchOptions) -> Path:
    from grader.resources import cache_dir

    root = opts.frame_cache or (cache_dir() / "frames")
    root.mkdir(parents=True, exist_ok=True)
    return root


def prewarm_frames(opts: BatchOptions, root: Path) -> list[str]:
    """Decode every graded recording (and the timing recording) into the shared cache once,
    before any child starts, so children never race to decode the same recording.

    Returns:
        Problems met (a child then meets them too and says so in its result).
    """
    from grader.grade.recordings import recording_paths
    from grader.recordings.framecache import cached_frames

    notes = []
    ns = SimpleNamespace(bags=opts.bags, rubric=opts.rubric, quick=opts.quick)
    for name, path, _truth in recording_paths(ns):
        try:
            cached_frames(path, root, opts.rubric.topic)
        except Exception as exc:  # noqa: BLE001 - the child reports it properly
            notes.append(f"{name}: {type(exc).__name__}: {exc}")
    name = opts.rubric.timing.get("recording")
    if name:
        try:
            from grader.recordings.generate import ensure_full

            cached_frames(ensure_full(name), root, opts.rubric.topic)
        except Exception as exc:  # noqa: BLE001
            notes.append(f"timing {name}: {type(exc).__name__}: {exc}")
    return notes


def _command(opts: BatchOptions, job: Job, frames: Path, forbid: list[Path],
             plan: JobPlan) -> list[str]:
    cmd = [sys.executable, "-m", "grader.cli", "run", str(job.sub.path), "--out", str(job.out),
           "--rubric", str(opts.rubric.path), "--frame-cache", str(frames),
           "--label", job.sub.key, "--share-memory-mb", str(plan.memory_mb),
           "--share-cpus", f"{plan.cpus:g}"]
    if opts.bags:
        cmd += ["--bags", str(opts.bags)]
    if opts.quick:
        cmd.append("--quick")
    for p in forbid:
        cmd += ["--forbid", str(p)]
    return cmd


def _hold_dir(opts: BatchOptions) -> Path:
    return opts.out.resolve() / ".batch" / "hold"


def _start(opts: BatchOptions, job: Job, frames_root: Path, forbid: list[Path],
           plan: JobPlan) -> None:
    if job.out.exists():
        shutil.rmtree(job.out)  # a stale result must never pass for this run's
    job.out.mkdir(parents=True)
    frames = frames_root
    if not opts.shared_frames:
        # Outside DIR: the batch output is forbidden to the student's worker.
        job.private_cache = _frame_root(opts).parent / f"frames-private-{os.getpid()}-{job.sub.key}"
        frames = job.private_cache
    job.log = (opts.out / ".batch" / "logs" / f"{job.sub.key}.log").open("wb")
    env = dict(os.environ)
    if plan.jobs > 1:
        # Side by side, each grade's timing has the batch's workers wait (grader.sandbox.hold).
        env[HOLD_ENV] = str(_hold_dir(opts))
    job.started = time.monotonic()
    job.proc = subprocess.Popen(
        _command(opts, job, frames, forbid, plan), stdin=subprocess.DEVNULL, stdout=job.log,
        stderr=subprocess.STDOUT, start_new_session=True, env=env,
    )


def _finish(opts: BatchOptions, job: Job, timed_out: bool, limit: float) -> dict[str, Any]:
    seconds = time.monotonic() - job.started
    rc = job.proc.poll() if job.proc else None
    if job.log:
        job.log.close()
    log = opts.out / ".batch" / "logs" / f"{job.sub.key}.log"
    if job.private_cache is not None:
        shutil.rmtree(job.private_cache, ignore_errors=True)
    doc = None
    if not timed_out:
        try:
            doc = json.loads((job.out / "results.json").read_text("utf-8"))
        except (OSError, ValueError):
            doc = None
    if doc is None:
        doc = timeout_results(opts.rubric, job, seconds, limit) if timed_out else (
            crash_results(opts.rubric, job, rc, log))
        write_results(doc, job.out)
        _fallback_report(job.out, doc)
    if log.exists():
        shutil.copy2(log, job.out / "grader.log")
    return doc


def run_batch(opts: BatchOptions) -> BatchResult:
    """Grade every submission in ``opts.input`` (or its shard's part) and write the outputs.

    Args:
        opts: The options.

    Returns:
        What was graded, skipped and the outcome of each submission.

    Raises:
        BatchError: INPUT or the roster cannot be read, or ``--jobs`` does not fit.
    """
    t0 = time.monotonic()
    out = opts.out.resolve()
    opts.out = out
    (out / ".batch" / "logs").mkdir(parents=True, exist_ok=True)
    shutil.rmtree(_hold_dir(opts), ignore_errors=True)  # an earlier run's markers
    _hold_dir(opts).mkdir(parents=True)
    roster = load_roster(opts.roster) if opts.roster else {}
    work = out / ".batch" / "inputs"
    subs = collect_submissions(opts.input, work, roster)
    if not subs:
        raise BatchError(f"{opts.input}: no submissions found")
    total = len(subs)
    if opts.shard is not None:
        subs = partition(subs, opts.shard[1])[opts.shard[0] - 1]
    sources = write_shard(out, opts.shard, subs, total)
    fp = rubric_fingerprint(opts.rubric)
    options = {"bags": str(opts.bags.resolve()) if opts.bags else None}
    if opts.quick:  # only when set, so a manifest from before --quick existed still matches
        options["quick"] = True
    manifest = Manifest(out / ".batch" / "manifest.json")
    limit = float(opts.timeout or default_timeout(opts.rubric))
    jobs: list[Job] = []
    result = BatchResult(outcomes=[])
    for sub in subs:
        sha = submission_sha256(sub.path)
        job = Job(sub, sha, job_key(sha, fp, options), out / sub.key)
        if manifest.is_done(sub.key, job.key, job.out):
            result.skipped.append(sub.key)
        else:
            jobs.append(job)
    say = opts.say or (lambda line: print(line, flush=True))
    part = f" (part {opts.shard[0]}/{opts.shard[1]}: {len(subs)} of {total})" if opts.shard else ""
    if jobs:
        from grader.container import read_limits

        try:
            result.plan = plan_jobs(opts.limits or read_limits(), opts.jobs, len(jobs),
                                    opts.force)
        except ValueError as exc:
            raise BatchError(str(exc)) from exc
        expected = expect([j.sub.key for j in jobs], manifest.entries, sources,
                          opts.rubric.limits)
        rank = {k: i for i, k in enumerate(longest_first(list(expected), expected))}
        jobs.sort(key=lambda j: rank[j.sub.key])
        say(f"{result.plan.describe()}; {len(jobs)} to grade{part}, "
            f"{len(result.skipped)} unchanged; started {describe_order(expected)}")
        _grade_jobs(opts, jobs, result, manifest, fp, limit, work)
    else:
        say(f"grader batch: nothing to grade{part}: all {len(subs)} submission(s) unchanged "
            "since the last run (same content, rubric and options)")
    for sub in subs:
        try:
            doc = json.loads((out / sub.key / "results.json").read_text("utf-8"))
        except (OSError, ValueError):
            continue
        result.outcomes.append(Outcome(sub, doc))
    write_outputs(opts, result, sources=sources)
    result.seconds = time.monotonic() - t0
    return result


def _room(plan: JobPlan, running: list[Job], hold_dir: Path) -> bool:
    """Whether another grade may start: fewer than ``plan.jobs`` at work, and fewer than
    ``plan.most`` side by side in all.

    A grade waiting on another's timing (its worker held between frames, or its own timing
    waiting for the turn) uses no CPU: the bench saw a grade whose import failed wait 199 s
    for its turn, its slot idle. Another grade may use that CPU meanwhile; its worker is held
    too whenever a grade times its node.
    """
    at_work = sum(1 for j in running if not waiting(hold_dir, j.proc.pid))
    return at_work < plan.jobs and len(running) < max(plan.jobs, plan.most)


def _grade_jobs(opts: BatchOptions, jobs: list[Job], result: BatchResult, manifest: Manifest,
                fp: str, limit: float, work: Path) -> None:
    """Run the children, ``result.plan.jobs`` at a time; record each in the manifest and
    the batch's timeline (``.batch/timeline.json``: when each slot was taken and let go)."""
    out, plan = opts.out, result.plan
    frames_root = _frame_root(opts)
    if opts.shared_frames:
        for note in prewarm_frames(opts, frames_root):
            print(f"grader batch: frame cache: {note}", file=sys.stderr)
    # The student's worker may read none of the other submissions nor the batch's outputs.
    forbid = [opts.input.resolve(), work, out]
    display = BatchDisplay(opts.stream, len(jobs))
    pending, running = list(jobs), []
    hold_dir = _hold_dir(opts)
    t_start = time.monotonic()
    timeline: list[dict[str, Any]] = []
    try:
        while pending or running:
            while pending and _room(plan, running, hold_dir):
                job = pending.pop(0)
                _start(opts, job, frames_root, forbid, plan)
                running.append(job)
            display.show([j.sub.key for j in running])
            tick = time.monotonic()
            time.sleep(POLL)
            for job in list(running):
                if waiting(hold_dir, job.proc.pid):
                    job.held += time.monotonic() - tick
                over = time.monotonic() - job.started - job.held > limit
                if job.proc.poll() is None and not over:
                    continue
                if job.proc.poll() is None:
                    kill_tree(job.proc.pid)
                    job.proc.wait()
                doc = _finish(opts, job, over and job.proc.returncode not in (0, 3), limit)
                job.ended = time.monotonic()
                running.remove(job)
                status = Outcome(job.sub, doc).status
                manifest.record(job.sub.key, {"job_key": job.key, "sha256": job.sha256,
                                              "rubric": fp, "status": status,
                                              "score": doc.get("score"),
                                              "seconds": round(job.ended - job.started, 2),
                                              "held": round(job.held, 2)})
                timeline.append({"key": job.sub.key, "status": status,
                                 "start": round(job.started - t_start, 2),
                                 "end": round(job.ended - t_start, 2),
                                 "held": round(job.held, 2)})
                result.graded.append(job.sub.key)
                display.finished(job.sub.key, status, job.ended - job.started)
    finally:
        for job in running:  # interrupted: stop the children, keep what finished
            if job.proc is not None and job.proc.poll() is None:
                kill_tree(job.proc.pid)
        display.close()
        doc = {"jobs": plan.jobs, "plan": plan.describe(),
               "wall": round(time.monotonic() - t_start, 2), "grades": timeline}
        (out / ".batch" / "timeline.json").write_text(json.dumps(doc, indent=1), "utf-8")


def _checkoff_sheets(opts: BatchOptions, outcomes: list[Outcome]) -> str | None:
    try:
        from grader.checkoff import sheet
    except ImportError:
        return "the checkoff sheet writer is not installed"
    fn = getattr(sheet, "cli_checkoff", None)
    if fn is None:
        return "grader.checkoff.sheet has no cli_checkoff"
    failed = 0
    for o in outcomes:
        if o.status != GRADED:
            continue
        try:
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                rc = fn(argparse.Namespace(submission=str(o.sub.path),
                                           results=str(opts.out / o.sub.key)))
            failed += bool(rc)
        except Exception:  # noqa: BLE001 - one sheet must not stop the rest
            failed += 1
    return f"{failed} checkoff sheet(s) failed" if failed else None


def write_outputs(opts: BatchOptions, result: BatchResult, sources: dict[str, str] | None = None,
                  sheets: bool = True) -> None:
    """Write ``grades.csv``, ``summary.csv``, ``index.html``, ``similarity.html`` and sheets.

    Args:
        opts: The batch's options (its output folder, rubric, Canvas assignment).
        result: The outcomes.
        sources: The submissions' source text by key (as the batch or its shards kept it;
            default: read from each submission).
        sheets: Write each graded submission's checkoff sheet (a merge keeps its parts').
    """
    from grader.batch.index import write_index

    out = opts.out
    notes = []
    write_grades_csv(out / "grades.csv", result.outcomes, opts.rubric, opts.assignment_name,
                     opts.assignment_id)
    write_summary_csv(out / "summary.csv", result.outcomes, opts.rubric)
    why = _checkoff_sheets(opts, result.outcomes) if sheets else None
    if why:
        notes.append(f"Checkoff sheets: {why}.")
    sim_path = None
    if opts.similarity:
        try:
            from grader.batch.similarity import write_similarity

            sim_path = write_similarity(out, [o.sub for o in result.outcomes], sources)
        except Exception as exc:  # noqa: BLE001 - grades matter more than the similarity page
            notes.append(f"Similarity not computed: {type(exc).__name__}: {exc}")
    write_index(out / "index.html", result.outcomes, opts.rubric,
                similarity=sim_path.name if sim_path else None, notes=notes)


def parse_jobs(text: str) -> int | None:
    """``--jobs``: ``auto`` (None) or a positive number.

    Raises:
        ValueError: Neither.
    """
    if str(text).strip().lower() == "auto":
        return None
    n = int(text)
    if n < 1:
        raise ValueError(text)
    return n


def _print_counts(res: BatchResult, out: Path) -> None:
    counts = {GRADED: 0, FAULT: 0, TIMED_OUT: 0}
    for o in res.outcomes:
        counts[o.status] += 1
    print(
        f"{len(res.outcomes)} submissions: {counts[GRADED]} graded, {counts[FAULT]} grader "
        f"faults, {counts[TIMED_OUT]} timed out; {len(res.graded)} graded now, "
        f"{len(res.skipped)} unchanged; {res.seconds:.1f} s\nindex: {out / 'index.html'}"
    )


def cli_batch(args: argparse.Namespace) -> int:
    """``grader batch INPUT --out DIR [--jobs auto|N] [--force] [--shard K/N] ...``."""
    from grader.batch.shards import parse_shard

    src = Path(args.input)
    if not src.exists():
        print(f"grader batch: {src}: no such file or folder", file=sys.stderr)
        return EXIT_USAGE
    if args.bags and not Path(args.bags).is_dir():
        print(f"grader batch: --bags {args.bags}: not a folder", file=sys.stderr)
        return EXIT_USAGE
    try:
        jobs = parse_jobs(args.jobs)
    except ValueError:
        print(f"grader batch: --jobs {args.jobs}: expected auto or a positive number",
              file=sys.stderr)
        return EXIT_USAGE
    if args.timeout is not None and args.timeout <= 0:
        print("grader batch: --jobs and --timeout must be positive", file=sys.stderr)
        return EXIT_USAGE
    try:
        shard = parse_shard(args.shard) if args.shard else None
    except ValueError as exc:
        print(f"grader batch: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        rubric = load_rubric(args.rubric)
    except RubricError as exc:
        print(f"grader batch: {exc}", file=sys.stderr)
        return EXIT_USAGE
    opts = BatchOptions(
        input=src, out=Path(args.out), rubric=rubric, jobs=jobs, force=bool(args.force),
        shard=shard, timeout=args.timeout,
        bags=Path(args.bags) if args.bags else None,
        quick=bool(getattr(args, "quick", False)),
        roster=Path(args.roster) if args.roster else None,
        assignment_id=str(args.assignment_id), assignment_name=str(args.assignment_name),
        similarity=not args.no_similarity,
        shared_frames=os.environ.get("GRADER_BATCH_PRIVATE_FRAMES") != "1",
    )
    def stop(signum: int, _frame: Any) -> None:
        # Unwind through run_batch's cleanup: running children are killed, finished ones kept.
        raise SystemExit(128 + signum)

    old = signal.signal(signal.SIGTERM, stop)
    try:
        res = run_batch(opts)
    except BatchError as exc:
        print(f"grader batch: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (KeyboardInterrupt, SystemExit) as exc:
        print("grader batch: interrupted; finished submissions are kept, run the same command "
              "again to grade the rest", file=sys.stderr)
        return int(getattr(exc, "code", 130) or 130)
    finally:
        signal.signal(signal.SIGTERM, old)
    _print_counts(res, opts.out)
    return EXIT_OK


def merge_parts(dirs: list[Path], opts: BatchOptions) -> BatchResult:
    """Combine shards' outputs into one batch's: every student's folder, and the class's
    ``grades.csv``, ``summary.csv``, ``index.html`` and ``similarity.html`` (across all parts).

    Args:
        dirs: The parts' output folders (``grader batch ... --shard K/N``), all N of them.
        opts: The merged batch's options (``input`` unused).

    Returns:
        The merged outcomes (nothing graded).

    Raises:
        BatchError: The folders are not the N parts of one split, or graded with another
            rubric than ``opts.rubric``.
    """
    from grader.batch.shards import copy_part_results, read_parts

    t0 = time.monotonic()
    opts.out = opts.out.resolve()
    parts, sources = read_parts(dirs)
    fp = rubric_fingerprint(opts.rubric)
    result = BatchResult(outcomes=[])
    for part, sub in parts:
        entry = Manifest(part / ".batch" / "manifest.json").entries.get(sub.key) or {}
        if entry.get("rubric") not in (None, fp):
            raise BatchError(f"{part}: {sub.key} was graded with another rubric than "
                             f"{opts.rubric.path}")
        if part != opts.out:
            copy_part_results(part, sub.key, opts.out)
        try:
            doc = json.loads((opts.out / sub.key / "results.json").read_text("utf-8"))
        except (OSError, ValueError) as exc:
            raise BatchError(f"{part}: {sub.key} has no readable results.json ({exc}); grade "
                             "that part again") from exc
        result.outcomes.append(Outcome(sub, doc))
        result.skipped.append(sub.key)
    write_outputs(opts, result, sources=sources, sheets=False)
    result.seconds = time.monotonic() - t0
    return result


def cli_merge(args: argparse.Namespace) -> int:
    """``grader batch merge DIR1 DIR2 ... --out DIR``."""
    try:
        rubric = load_rubric(args.rubric)
    except RubricError as exc:
        print(f"grader batch merge: {exc}", file=sys.stderr)
        return EXIT_USAGE
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    opts = BatchOptions(input=out, out=out, rubric=rubric,
                        assignment_id=str(args.assignment_id),
                        assignment_name=str(args.assignment_name),
                        similarity=not args.no_similarity)
    try:
        res = merge_parts([Path(d) for d in args.parts], opts)
    except BatchError as exc:
        print(f"grader batch merge: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(f"grader batch merge: {len(args.parts)} part(s) merged into {opts.out}")
    _print_counts(res, opts.out)
    return EXIT_OK
