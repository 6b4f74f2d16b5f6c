"""The grading steps in order: intake, scan, recordings, sandboxed runs, checks, deductions."""

from __future__ import annotations

import contextlib
import json
import re
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from grader import spill
from grader.checks.base import REGISTRY, CheckContext, CheckResult
from grader.container import memory_failures, read_limits
from grader.evidence import ProbeSpec, RunEvidence
from grader.recordings.decoded import FrameTruth, RecordingTruth
from grader.resources import cache_dir, data_root, recordings_dir, reference_dir
from grader.results import DeductionResult
from grader.sampling import (
    BUDGET_SHARE,
    FEWER_SHARE,
    HANG_FLOOR_SECONDS,
    PROBE_SHARE,
    TIMING_SHARE,
)
from grader.sandbox.hold import Hold
from grader.sandbox.protocol import SETUP_NOTES, frame_files
from grader.timing_runs import (
    REFERENCE_RUNS,
    REPEAT_SECONDS,
    Subject,
    first_run,
    repeat_timing,
)

if TYPE_CHECKING:
    from grader.options import GradeOptions
    from grader.progress import Progress
    from grader.sampling import SamplePlan

SOURCE_CAP = 400_000  # characters of student source kept for the report


@dataclass
class GradedRecording:
    """A recording ready to grade: the parent's truth and the worker's input frames."""

    truth: RecordingTruth
    frames_dir: Path
    fix: Any = None  # recordings.truthfix.Applied: what NAME.truth-fix.yaml changed, if any


def _frame_root(opts: GradeOptions) -> Path:
    root = opts.frame_cache or (cache_dir() / "frames")
    root.mkdir(parents=True, exist_ok=True)
    return root


def recording_paths(opts: GradeOptions, progress: Progress | None = None,
                    ) -> list[tuple[str, Path, Path | None]]:
    """The recordings to grade on: ``(name, path, truth_path)``.

    ``--bags DIR`` takes every recording in DIR that has truth. Otherwise the rubric's list:
    by default the 1280x720 copies, rendered into the cache on first use; with ``--quick``
    the bundled 320x180 ones. A name with no synthetic scene falls back to the bundled copy.

    Args:
        opts: The options.
        progress: Shows the rendering of a recording not in the cache yet.

    Returns:
        The recordings, in rubric order.
    """
    from grader.recordings.catalog import find_recordings
    from grader.recordings.generate import ensure_full, is_full_current
    from grader.recordings.scenes import SPECS

    if opts.bags is not None:
        found = find_recordings(opts.bags)
        return [(r.name, r.path, r.truth_path) for r in found if r.truth_path is not None]
    by_name = {r.name: r for r in find_recordings(recordings_dir())}
    out = []
    for name in opts.rubric.recordings:
        if not opts.quick and name in SPECS:
            if progress is not None and not is_full_current(name):
                progress.step("render", f"{name} at 1280x720 (first use; later runs reuse it)")
            path = ensure_full(name, progress=progress.frame if progress else None)
            out.append((name, path, path.parent / f"{name}.truth.json"))
        elif name in by_name:
            r = by_name[name]
            out.append((r.name, r.path, r.truth_path))
    return out


def load_recording(
    name: str, path: Path, truth_path: Path | None, topic: str, frame_root: Path,
    progress=None, seconds: dict[str, float] | None = None,
) -> GradedRecording:
    """Decode a recording for the parent (clouds, truth, point labels) and cache worker inputs.

    ``seconds["labels"]`` (when given) accumulates the time spent on labels.
    """
    from grader.recordings.cloud import decode_cloud
    from grader.recordings.framecache import cache_dir_for, cached_frames, iter_cached_frames
    from grader.recordings.labels import label_points
    from grader.recordings.parsedcache import ParsedWriter, load_parsed, parsed_root
    from grader.recordings.pointindex import finite_rows
    from grader.recordings.truthfix import load_fixed_truth

    truth, fix = load_fixed_truth(truth_path) if truth_path else (None, None)
    cached = load_parsed(name, path, topic, truth, truth_path, parsed_root(frame_root))
    if cached is not None:
        return GradedRecording(cached, cached_frames(path, frame_root, topic), fix)
    by_stamp = truth.by_stamp() if truth else {}
    frames = []
    writer = ParsedWriter(path, topic, truth_path, parsed_root(frame_root))
    try:
        # Each message is decoded as the frame cache is written (the next one decompressing
        # meanwhile), or from the cache when it exists: the recording is decompressed once.
        for msg in iter_cached_frames(path, frame_root, topic):
            cloud = decode_cloud(msg)
            tf = by_stamp.get(msg.stamp_ns)
            plane_idx = cyl_idx = None
            t0 = time.monotonic()
            if tf is not None:
                plane_idx, cyl_idx = label_points(cloud.xyz, tf)
            if seconds is not None:
                seconds["labels"] = round(seconds.get("labels", 0.0) + time.monotonic() - t0, 4)
            # No point index here: most grades never search the whole cloud, so a check makes
            # it on first use (checks.common.frame_index) and the derived cache keeps it.
            # Counted here, where the thread waits for decompression anyway (the report's).
            finite = int(np.count_nonzero(finite_rows(cloud.xyz)))
            fr = FrameTruth(msg.index, msg.stamp_ns, cloud, tf, plane_idx, cyl_idx, finite=finite)
            frames.append(fr)
            writer.add(fr)
            if progress is not None:  # (task, done, total): frames decoded so far
                progress(f"decode {name}", len(frames), len(truth.frames) if truth else 0)
        rec = RecordingTruth(name, str(path), frames)
        writer.finish(rec)
    finally:
        writer.discard()
    return GradedRecording(rec, cache_dir_for(path, frame_root, topic), fix)


def _student_source(root: Path, rel: str) -> str:
    try:
        return (root / rel).read_text(encoding="utf-8", errors="replace")[:SOURCE_CAP]
    except OSError:
        return ""


class Pipeline:
    """One submission's grading, step by step (state kept for the report)."""

    def __init__(self, opts: GradeOptions, tmp: Path, progress: Progress, meta: dict[str, Any]):
        self.opts = opts
        self.tmp = tmp
        self.progress = progress
        self.meta = meta
        self.rubric = opts.rubric
        self.evidence: RunEvidence | None = None
        self.reference_evidence: RunEvidence | None = None
        self.reference_skipped: str | None = None  # why the reference was not timed
        self.workspace = None
        self.located = None
        self.scan_report: dict[str, Any] = {}
        self.recordings: dict[str, GradedRecording] = {}
        self.timing_name: str | None = None
        self.timing_stamps: list[int] = []
        self.sources: dict[str, str] = {}
        self.seconds: dict[str, float] = {}
        self.intake_error: str | None = None
        self.notes: list[str] = []
        self.checks: list[CheckResult] = []
        self.sampling: SamplePlan | None = None
        # Per recording, positions fed but not run because the time budget ran out.
        self.budget_cut: dict[str, list[int]] = {}
        # The ROS engine both the student and the reference run on (timing compares like with like).
        self.engine = getattr(opts, "engine", None) or getattr(self.rubric, "engine", "standin")
        self.ros_distro = str(getattr(self.rubric, "ros", "humble"))
        # The container's memory and CPUs (its cgroup): the worker's memory limit comes from it.
        self.container = getattr(opts, "container", None) or read_limits()
        self.container_review: list[dict[str, Any]] = []

    # -- steps -------------------------------------------------------------------------------

    def _timed(self, key: str, t0: float) -> None:
        self.seconds[key] = round(self.seconds.get(key, 0.0) + time.monotonic() - t0, 4)

    def intake(self) -> bool:
        from grader.intake import IntakeError, open_submission
        from grader.intake.locate import locate

        t0 = time.monotonic()
        self.progress.step("intake", str(self.opts.submission))
        try:
            self.workspace = open_submission(
                self.opts.submission, self.tmp / "ws", commit=self.opts.commit
            )
        except IntakeError as exc:
            self.intake_error = str(exc)
            return False
        finally:
            self._timed("intake", t0)
        self.meta["submission_sha256"] = self.workspace.sha256
        self.located = locate(self.workspace)
        self.meta["graded_file"] = self.located.graded_file
        return True

    def scan(self) -> None:
        from grader.scan.engine import scan_paths
        from grader.scan.imports import local_import_closure, split_by_closure

        t0 = time.monotonic()
        self.progress.step("scan", "banned libraries")
        ws = self.workspace
        report = scan_paths(ws.root, None, self.rubric.scan_rules)
        doc = report.to_dict()
        closure: list[str] = []
        if self.located and self.located.graded_file:
            entry = ws.root / self.located.graded_file
            files = local_import_closure(ws.root, entry, list(self.located.import_roots))
            closure = sorted(
                Path(f).resolve().relative_to(ws.root.resolve()).as_posix() for f in files
            )
            deducted, review = split_by_closure(report, files)
        else:
            deducted, review = [], list(report.findings)
        doc["closure"] = closure
        doc["deducted"] = [f.to_dict() if hasattr(f, "to_dict") else f for f in deducted]
        doc["review_findings"] = [f.to_dict() if hasattr(f, "to_dict") else f for f in review]
        self.scan_report = doc
        for rel in closure or ([self.located.graded_file] if self.located else []):
            if rel:
                self.sources[rel] = _student_source(ws.root, rel)
        for f in doc.get("findings", []) + doc.get("syntax_errors", []):
            rel = f.get("file")
            if rel and rel not in self.sources:
                self.sources[rel] = _student_source(ws.root, rel)
        self._timed("scan", t0)

    def load_recordings(self) -> None:
        t0 = time.monotonic()
        root = _frame_root(self.opts)
        for name, path, truth_path in recording_paths(self.opts, self.progress):
            self.progress.step("decode", name)
            self.recordings[name] = load_recording(name, path, truth_path, self.rubric.topic, root,
                                                   progress=self.progress.frame,
                                                   seconds=self.seconds)
        self._timed("decode", t0)

    def timing_frames(self) -> Path | None:
        from grader.recordings.framecache import cached_frames, complete_cache
        from grader.recordings.generate import ensure_full

        timing = self.rubric.timing
        name = timing.get("recording")
        if not name:
            return None
        t0 = time.monotonic()
        self.progress.step("timing", f"full-resolution {name}")
        path = ensure_full(name)
        nframes = int(timing.get("frames", 8))
        root, topic = _frame_root(self.opts), self.rubric.topic
        # The whole recording's cache when a graded recording wrote it, else only the frames
        # timed (the rest would be decompressed and written for nothing).
        frames_dir = complete_cache(path, root, topic) or cached_frames(path, root, topic, nframes)
        # The cached frame headers hold the stamps: no need to decompress the clouds again.
        stamps = []
        for header in sorted(frames_dir.glob("[0-9]*.json"))[:nframes]:
            stamps.append(int(json.loads(header.read_text())["stamp_ns"]))
        self.timing_name = f"timing:{name}"
        self.timing_stamps = stamps
        self._timed("decode", t0)
        return frames_dir

    def _forbidden(self) -> list[Path]:
        from grader.recordings.parsedcache import parsed_root

        root = data_root()
        paths = [root / "rubrics", root / "reference", root / "fixtures", root / "tests",
                 cache_dir() / "full", cache_dir() / "truth", self.opts.out.resolve(),
                 parsed_root(_frame_root(self.opts))]
        if self.opts.bags:
            paths.append(self.opts.bags.resolve())
        kept = spill.active()
        if kept is not None:  # the published clouds and the checks' arrays of this grade
            paths.append(kept.folder)
        paths += list(self.opts.forbidden_extra)
        return [p.resolve() for p in paths]

    def _limits(self):
        from grader.sandbox.runner import Limits

        lim = self.rubric.limits
        budget = float(lim.get("submission_seconds", 600))
        cap = getattr(self.opts, "submission_seconds", None)
        return Limits(
            submission_seconds=budget if cap is None else min(budget, float(cap)),
            callback_seconds=float(lim.get("callback_seconds", 120)),
            memory_mb=self.container.worker_memory_mb(int(lim.get("memory_mb", 3072))),
            open_files=int(lim.get("open_files", 256)),
            max_restarts=int(lim.get("max_restarts", 3)),
            output_mb=int(lim.get("output_mb", 256)),
        )

    def _frame_tasks(self, timing_dir: Path | None, include_recordings: bool = True):
        from grader.sandbox.runner import FrameTask

        rate = float(self.rubric.timing.get("rate", 0.5))
        tasks = []
        if include_recordings:
            for name, rec in self.recordings.items():
                tasks.append(FrameTask(name=name, frames_dir=rec.frames_dir, rate=rate))
        if timing_dir is not None and self.timing_name:
            tasks.append(
                FrameTask(name=self.timing_name, frames_dir=timing_dir,
                          max_frames=len(self.timing_stamps), rate=rate)
            )
        return tasks

    def probes(self) -> list[ProbeSpec]:
        from grader.checks import cylinders, labeling, planes, preprocessing

        seed = self.rubric.seed
        specs: list[ProbeSpec] = []
        for mod, fn in ((preprocessing, "preprocessing_probes"), (planes, "plane_probes"),
                        (cylinders, "cylinder_probes"), (labeling, "hsv_probes")):
            build = getattr(mod, fn, None)
            if build is not None:
                specs.extend(build(seed))
        return specs

    def _job(self, tasks: list, probes: list[ProbeSpec], limits) -> Any:
        from grader.sandbox.runner import SandboxJob
        from grader.scan.rules import banned_modules

        loc = self.located
        return SandboxJob(
            workspace=self.workspace.root,
            module_file=loc.graded_file,
            module_name=loc.module_name,
            import_roots=list(loc.import_roots),
            node_class=loc.node_class,
            pipeline_class=loc.pipeline_class,
            pipeline_module=getattr(loc, "pipeline_module", None),
            helper_modules=[m for m, _, _ in getattr(loc, "helper_modules", [])],
            frame_tasks=tasks,
            probes=probes,
            seed=self.rubric.seed,
            limits=limits,
            banned_modules=list(banned_modules(self.rubric.scan_rules)),
            forbidden_paths=self._forbidden(),
            engine=self.engine,
            ros_distro=self.ros_distro,
        )

    def run_student(self, timing_dir: Path | None) -> None:
        """Run the node: the timing frames, the probes, then the recordings (a sample if slow).

        The timing run measures the node's speed; from it :func:`grader.sampling.plan_sample`
        decides whether every frame of the recordings fits in what is left of the
        submission's budget, or which even sample does. The probes (method calls on test
        points) run in a job of their own before the recordings, so a node too slow for its
        frames still has every method graded; each recording gets its share of the time left,
        so one that runs slower than planned cannot take the frames of the next.
        """
        import dataclasses

        from grader.checks.timing import check_rate
        from grader.sampling import (
            hang_seconds,
            hung_on_timing,
            plan_sample,
            task_deadlines,
            timing_speed,
        )
        from grader.sandbox.runner import run_job

        t0 = time.monotonic()
        limits = self._limits()
        oom_kills = self.container.oom_kills()
        tasks = self._frame_tasks(timing_dir, include_recordings=False)
        timing_ev = None
        # In a batch the other grades' workers wait between frames while this one is timed
        # (grader.sandbox.hold): its CPU times are taken beside no other node's frames.
        timing_turn = contextlib.ExitStack()
        hold = Hold.from_env() if tasks else None
        if hold is not None:
            self.progress.step("timing", "waiting for the batch's other grades to hold")
            waited = timing_turn.enter_context(hold.timing())
            t0 += waited  # the wait for a turn is not the node's budget
        if tasks:
            self.progress.step("run", f"{self.located.graded_file} on the timing frames")
            # Capped, so a node too slow even for the timing frames leaves time for a sample;
            # past its first frame a hang is stopped by the node's own speed, and not restarted.
            capped = dataclasses.replace(
                limits, submission_seconds=TIMING_SHARE * limits.submission_seconds,
                hang_floor_seconds=HANG_FLOOR_SECONDS, restart_after_hang=False)
            student = first_run(
                lambda n, cap: run_job(self._job(self._timing_tasks(tasks, n), [],
                                                 _capped(capped, cap)),
                                       progress=self.progress.frame))
            timing_ev = student.first
        rec_tasks = self._frame_tasks(None)
        probes = self.probes()
        if timing_ev is not None and not (timing_ev.imported and timing_ev.constructed):
            # Import and construction would fail the same way again (and a hang twice).
            self.reference_skipped = "no processing to time"
            timing_turn.close()
            self.evidence = _never_started(timing_ev, rec_tasks, probes)
            self._timed("student", t0)
            return
        extra = 0.0  # the grader's own time in here: not the node's budget
        if timing_ev is not None:
            # The reference's timing runs take turns with the student's, so the median of each
            # is taken with the machine in the same states; both are measured before the rest.
            # Those runs (the student's after its first, and the reference's) are the grader's
            # measurement, as the reference's timing always was: not out of the node's budget.
            subjects = [student]
            t1 = time.monotonic()
            reference = self.run_reference(timing_dir, timing_ev)
            if reference is not None:
                subjects.append(reference)
            self.progress.step("timing", "the timing frames again: each frame's median cost")
            repeat_timing(subjects, self.timing_name or "",
                          seconds=min(REPEAT_SECONDS, TIMING_SHARE * limits.submission_seconds))
            if reference is not None:
                self._timed("reference", t1)
            extra = time.monotonic() - t1
        timing_turn.close()
        probe_ev = None
        if probes:
            self.progress.step("run", f"{self.located.graded_file}: its methods on test points")
            # A fresh node, as the recordings get: a method that keeps state cannot carry what
            # a probe left into the frames. Capped, so a hanging method leaves the frames time.
            capped = dataclasses.replace(limits, submission_seconds=max(
                1.0, min(PROBE_SHARE * limits.submission_seconds,
                         limits.submission_seconds - (time.monotonic() - t0 - extra))))
            probe_ev = run_job(self._job([], probes, capped), progress=self.progress.frame)
        left = limits.submission_seconds - (time.monotonic() - t0 - extra)
        timing_rec = timing_ev.recordings.get(self.timing_name or "") if timing_ev else None
        # The same measure as the lag check's (CPU time, the median of the timing runs), so
        # the frames judged do not move with the machine's load.
        per_frame = timing_speed(timing_rec, check_rate(self.rubric.timing))
        if per_frame is not None:
            # Planned on CPU time (repeatable), spent in wall time: on a CPU quota (0.5 vCPU on
            # Gradescope) a second of the node's work takes two. The container's size is a
            # setting, not noise: this moves the judged frames between containers, never
            # between grades in one.
            per_frame = self.container.wall_seconds(per_frame)
        if per_frame is None and timing_rec is not None and timing_rec.cut and not hung_on_timing(
                timing_rec):
            # Not one timing frame finished within the timing run's cap: at least that long.
            per_frame = TIMING_SHARE * limits.submission_seconds
        if per_frame is not None:
            # Positions in the frame cache (a truth fix may exclude frames from the truth).
            counts = {t.name: len(frame_files(Path(t.frames_dir))) for t in rec_tasks}
            # A smaller frame is assumed to cost what a timing frame did (much of a node's
            # work is per voxel, not per point): a --quick grade may then judge a sample where
            # every frame would have fitted, which never costs points; a bigger one scales.
            timing_points = max(1, _points(timing_dir))
            scale = {t.name: max(1.0, _points(t.frames_dir) / timing_points) for t in rec_tasks}
            self.sampling = plan_sample(per_frame, counts, scale, BUDGET_SHARE * left,
                                        cover=self._first_frame_colours(),
                                        fewer_budget=FEWER_SHARE * left)
            until = task_deadlines(self.sampling, scale, left)
            # A recording not even one frame of which fits is not fed (nor judged).
            rec_tasks = [t for t in rec_tasks if self.sampling.frames.get(t.name) != []]
            for t in rec_tasks:
                t.frames = self.sampling.frames.get(t.name)
                t.until_seconds = until.get(t.name)
                t.expected_seconds = per_frame * scale.get(t.name, 1.0)
        rest = dataclasses.replace(limits, submission_seconds=max(1.0, left))
        planned = [t.expected_seconds for t in rec_tasks if t.expected_seconds]
        if planned:
            # The hang detector measured against the node's own speed: a node that took 100 s
            # on a timing frame (a slow node on a loaded machine) is not hung at 120 s.
            rest = dataclasses.replace(rest, callback_seconds=hang_seconds(
                max(planned), rest.callback_seconds))
        elif hung_on_timing(timing_rec):
            # Every timing frame hung: the recordings' frames are stopped at the floor, with
            # no restart, and the run has time for two (a node that takes the alarm would
            # otherwise hang the floor's time on every frame of every recording).
            hang = hang_seconds(None, rest.callback_seconds)
            rest = dataclasses.replace(rest, max_restarts=0, callback_seconds=hang,
                                       submission_seconds=min(rest.submission_seconds, 2 * hang))
        self.progress.step("run", f"{self.located.graded_file} on {len(rec_tasks)} recordings"
                           + (" (a sample: too slow for every frame)"
                              if self.sampling and self.sampling.sampled else ""))
        ev = run_job(self._job(rec_tasks, [], rest), progress=self.progress.frame)
        if probe_ev is not None:
            ev = _merge_probes(ev, probe_ev)
        self.evidence = _merge_timing(ev, timing_ev, self.timing_name)
        if ev.held_seconds >= 1.0:
            self.notes.append(
                f"Side by side in a batch, this node waited {ev.held_seconds:.0f} s between "
                "frames while other grades timed theirs; the wait is given back to its time "
                "budget and is in no callback's time.")
        self.budget_cut = _budget_cut(ev, rec_tasks)
        if self.sampling is not None:
            self.sampling.cut = dict(self.budget_cut)
        self.container_review = memory_failures(self.evidence, self.container, limits.memory_mb,
                                                oom_kills)
        self._timed("student", t0)

    def _first_frame_colours(self) -> dict[str, set[str]]:
        """Per recording, the colours of the truth cylinders in its first frame."""
        out = {}
        for name, rec in self.recordings.items():
            first = next((f for f in rec.truth.frames if f.index == 0), None)
            if first is not None and first.truth is not None:
                out[name] = {c.color for c in first.truth.cylinders}
        return out

    @staticmethod
    def _timing_tasks(tasks: list, n: int | None) -> list:
        """The timing tasks, fed their first ``n`` frames only (None: as they are)."""
        import dataclasses

        return tasks if n is None else [dataclasses.replace(t, max_frames=n) for t in tasks]

    def run_reference(self, timing_dir: Path | None, timing_ev: RunEvidence) -> Subject | None:
        """Time the reference once on the timing frames, when the lag check needs it.

        The lag check judges the node's cost against the reference's, measured alike on the
        same frames. It is not timed for a node that timed no frame or did no work (nothing
        earns the point then), nor without a lag check or a reference.

        Returns:
            The reference's first timing run, or None when it was not timed (and why is in
            ``reference_skipped`` or the notes).
        """
        import dataclasses

        from grader.checks.preprocessing import did_work
        from grader.sandbox.runner import SandboxJob, run_job

        if not any(c.id == "lag" for c in self.rubric.checks(self.opts.public_only)):
            self.reference_skipped = "the rubric has no lag check"
            return None
        rec = timing_ev.recordings.get(self.timing_name or "")
        if rec is None or not rec.frames or not did_work(rec):
            self.reference_skipped = "no processing to time"
            return None
        if timing_dir is None or not self.opts.use_reference:
            return None
        ref = _reference_file()
        if not ref.is_file():
            self.notes.append(NO_REFERENCE)
            return None
        ws = self.tmp / "reference"
        ws.mkdir(mode=0o700)  # never readable by a student's (nobody) process
        shutil.copy2(ref, ws / "cylinder_node.py")
        job = SandboxJob(
            workspace=ws,
            module_file="cylinder_node.py",
            module_name="cylinder_node",
            import_roots=[ws],
            node_class="CylinderProcessorNode",
            pipeline_class="CylinderPipeline",
            pipeline_module=None,
            frame_tasks=self._frame_tasks(timing_dir, include_recordings=False),
            probes=[],
            seed=self.rubric.seed,
            limits=self._limits(),
            banned_modules=[],
            forbidden_paths=self._forbidden(),
            engine=self.engine,
            ros_distro=self.ros_distro,
        )
        self.progress.step("reference", "timing the reference on the same frames")
        tasks = job.frame_tasks
        subject = first_run(lambda n, cap: run_job(dataclasses.replace(
            job, frame_tasks=self._timing_tasks(tasks, n), limits=_capped(job.limits, cap))),
            runs=REFERENCE_RUNS)
        self.reference_evidence = subject.first
        return subject

    def skipped_frames(self) -> dict[str, list[int]]:
        """Per recording, the frames the node skipped to keep up (``FrameRun.skipped``).

        This is where skipping is decided to be a throughput matter: the lag check alone
        charges it (playback counts a skipped cloud as not answered), and the other checks do
        not judge these frames. A skip is a frame whose callback returned normally with
        nothing published that the node answered when fed again after a pause; a frame it
        answers with nothing however it comes, or one that raised, stays judged and charged.
        A node that never publishes has no skipped frame (it is not asked twice).
        """
        if self.evidence is None:
            return {}
        out = {}
        for name in self.recordings:
            run = self.evidence.recordings.get(name)
            picked = [f.index for f in run.frames if f.skipped] if run is not None else []
            if picked:
                out[name] = picked
        return out

    def graded_truths(self) -> dict[str, RecordingTruth]:
        """The recordings' truth as judged: the frames run (all, or the sample when the node
        was sampled) less those the budget cut and those the node skipped to keep up."""
        import dataclasses

        out = {}
        skipped = self.skipped_frames()
        for name, rec in self.recordings.items():
            picks = self.sampling.frames.get(name) if self.sampling else None
            cut = set(self.budget_cut.get(name, ())) | set(skipped.get(name, ()))
            rt = rec.truth
            if picks is not None or cut:
                # A truth frame's index is its position in the recording, as the sample's are.
                fed = set(picks) if picks is not None else {f.index for f in rt.frames}
                rt = dataclasses.replace(rt, frames=[f for f in rt.frames
                                                     if f.index in fed and f.index not in cut])
            out[name] = rt
        return out

    def run_checks(self) -> list[CheckResult]:
        t0 = time.monotonic()
        ref_timing = None
        if self.reference_evidence is not None and self.timing_name:
            ref_timing = self.reference_evidence.recordings.get(self.timing_name)
        ctx = self._context(ref_timing)
        results = []
        for spec in self.rubric.checks(self.opts.public_only):
            fn = REGISTRY.get(spec.id)
            if fn is None:
                raise KeyError(f"rubric check {spec.id!r} has no implementation")
            self.progress.step("check", spec.name)
            t1 = time.monotonic()
            res = fn(ctx, dict(spec.params))
            self._timed(f"check:{spec.id}", t1)
            res.id, res.category, res.max_score = spec.id, spec.category, spec.points
            res.name = spec.name
            res.score = float(min(max(res.score, 0.0), spec.points))
            results.append(res)
            on_check = getattr(self.opts, "on_check", None)
            if on_check is not None:  # e.g. Gradescope's partial results.json
                on_check(res)
        self._timed("checks", t0)
        return results

    def _context(self, ref_timing: Any) -> CheckContext:
        return CheckContext(
            run=self.evidence or RunEvidence(),
            truths=self.graded_truths(),
            scan=self.scan_report,
            reference_timing=ref_timing,
            timing_recording=self.timing_name,
            timing_stamps=self.timing_stamps,
            public_only=self.opts.public_only,
            seed=self.rubric.seed,
            timing_params={**self.rubric.timing, "ros": self.rubric.ros,
                           "reference_skipped": self.reference_skipped},
        )

    def deductions(self) -> list[DeductionResult]:
        ded = self.rubric.deduction("banned_libraries")
        if ded is None or ded.points is None:
            return []
        evidence = []
        by_line: dict[tuple, dict] = {}
        for f in self.scan_report.get("deducted", []):
            key = (f.get("file"), f.get("line"))
            name = f.get("module")
            if key in by_line:  # several banned names on one line: one entry naming them all
                seen = by_line[key]
                if name and name not in seen["names"]:
                    seen["names"].append(name)
                continue
            by_line[key] = {"file": f.get("file"), "line": f.get("line"), "column": f.get("column"),
                            "text": f.get("text"), "rule": f.get("rule_id"),
                            "source": "static scan", "message": f.get("message") or "",
                            "names": [name] if name else []}
            evidence.append(by_line[key])
        if self.evidence is not None:
            for g in self.evidence.guards:
                if g.what == "import-banned":
                    evidence.append({"file": g.file, "line": g.line, "text": g.detail,
                                     "rule": "runtime-import", "source": "run-time guard",
                                     "message": f"imported at run time: {g.detail}"})
        if not evidence:
            return []
        mods = sorted({str(e.get("text")) for e in evidence})[:5]
        reason = "Banned library used: " + "; ".join(mods)
        return [DeductionResult(ded.id, float(ded.points), reason, evidence)]

    def review_items(self, checks: list[CheckResult]) -> list[dict[str, Any]]:
        items: list[dict[str, Any]] = []
        for f in self.scan_report.get("review_findings", []):
            items.append({"item": f"{f.get('file')}:{f.get('line')}", "kind": "scan",
                          "why": f"{f.get('message')} — {f.get('text')}"})
        for res in checks:
            for r in res.review:
                items.append({"kind": res.id, **r})
        if self.evidence is not None:
            for g in self.evidence.guards:
                # What the sandbox observed of its own setup is not something the student did.
                if g.what in SETUP_NOTES:
                    continue
                if g.what != "import-banned":
                    where = f"{g.file}:{g.line}" if g.file else "run"
                    items.append({"item": where, "kind": f"guard:{g.what}",
                                  "why": f"{'blocked' if g.blocked else 'observed'}: {g.detail}"})
        for n in self.notes:
            items.append({"item": "grader", "kind": "note", "why": n})
        return items + self.container_review

    # -- the whole run -----------------------------------------------------------------------

    def run(self) -> tuple[list[CheckResult], list[DeductionResult], list[dict], str]:
        if not self.intake():
            checks = _zero(self.rubric, self.opts.public_only, self.intake_error or "intake failed")
            self.checks = checks
            return checks, [], [{"item": "submission", "why": self.intake_error}], (
                f"The submission could not be opened: {self.intake_error}"
            )
        self.scan()
        if not self.located.graded_file:
            why = self.located.nothing_gradable or "nothing gradable was found"
            checks = _zero(self.rubric, self.opts.public_only, why)
            deductions = self.deductions()
            self.checks = checks
            return checks, deductions, self.review_items(checks), f"Nothing to grade: {why}"
        self.load_recordings()
        timing_dir = self.timing_frames()
        self.run_student(timing_dir)
        if (timing_dir is not None and self.opts.use_reference and NO_REFERENCE not in self.notes
                and not _reference_file().is_file()):
            # Said whether or not it was needed: the edition has no reference to scale by.
            self.notes.append(NO_REFERENCE)
        checks = self.run_checks()
        deductions = self.deductions()
        self.checks = checks
        return checks, deductions, self.review_items(checks), self._output(checks, deductions)

    def _output(self, checks: list[CheckResult], deductions: list[DeductionResult]) -> str:
        lines = []
        run = self.evidence
        if run is not None:
            if not run.imported and run.import_error:
                lines.append(f"Your node could not be imported: {run.import_error.short()}")
            elif not run.constructed and run.construct_error:
                lines.append(f"Your node could not be constructed: {run.construct_error.short()}")
            total = sum(len(r.frames) for r in run.recordings.values())
            ok = sum(1 for r in run.recordings.values() for f in r.frames if f.ok)
            if run.imported and run.constructed:
                lines.append(f"Your node processed {ok} of {total} frames without an error.")
            if run.stopped:
                lines.append(f"The run was stopped: {run.stopped.short()}")
        if self.sampling is not None and (self.sampling.sampled or self.sampling.cut):
            lines.append(self.sampling.reason())
        skipped = self.skipped_frames()
        if skipped:
            where = "; ".join(f"{k} {', '.join(map(str, v))}" for k, v in skipped.items())
            lines.append(
                f"Your node skipped {sum(len(v) for v in skipped.values())} frames to keep up "
                f"({where}): the callback returned publishing nothing, and answered the same "
                "cloud fed again after a pause. Skipping is charged once, by the lag check; "
                "planes, cylinders, labels and ROS output are judged on the frames it answered.")
        if self.container_review:
            lines.append(f"Some frames ran out of memory: the container has "
                         f"{self.container.memory_mb} MB (a TA has been told).")
        for res in checks:
            lines.append(f"{res.name}: {res.score:g}/{res.max_score:g}")
        for d in deductions:
            lines.append(f"Deduction {d.id}: {d.points:g} ({d.reason})")
        if self.opts.public_only:
            lines.append("This self-check runs the public checks only; the real grade runs more.")
        return "\n".join(lines)

    def extra_meta(self) -> dict[str, Any]:
        meta: dict[str, Any] = {"seconds": self.seconds, "engine": self.engine_meta(),
                                "container": self.container_meta()}
        if self.workspace is not None:
            meta["intake"] = {
                "source_kind": self.workspace.source_kind,
                "files": len(self.workspace.files),
                "skipped": [list(s) for s in self.workspace.skipped][:50],
                "notes": list(self.workspace.notes),
            }
        if self.located is not None:
            meta["located"] = {
                "graded_file": self.located.graded_file,
                "module_name": self.located.module_name,
                "node_class": self.located.node_class,
                "pipeline_class": self.located.pipeline_class,
                "helper_modules": [{"module": m, "file": f, "functions": fs}
                                   for m, f, fs in self.located.helper_modules],
                "reason": self.located.reason,
                "candidates": self.located.candidates,
            }
        meta["recordings"] = {n: self._recording_meta(n, r) for n, r in self.recordings.items()}
        meta["reference"] = {"timed": self.reference_evidence is not None,
                             "why_not": self.reference_skipped}
        if self.sampling is not None:
            meta["sampling"] = self.sampling.to_dict()
        elif self.budget_cut:
            meta["sampling"] = {"sampled": False, "stride": 1, "frames": {},
                                "cut_by_budget": dict(self.budget_cut)}
        if self.evidence is not None:
            meta["isolation"] = [
                {"what": g.what, "detail": g.detail}
                for g in self.evidence.guards if g.what in SETUP_NOTES
            ]
            meta["run"] = {
                "imported": self.evidence.imported,
                "constructed": self.evidence.constructed,
                "restarts": self.evidence.restarts,
                "wall_seconds": round(self.evidence.wall_seconds, 3),
                "node_class": self.evidence.node_class,
            }
        return meta

    def _recording_meta(self, name: str, rec: GradedRecording) -> dict[str, Any]:
        frames = rec.truth.frames
        cloud = frames[0].cloud if frames else None
        out: dict[str, Any] = {"path": rec.truth.path, "frames": len(frames),
                               "width": cloud.width if cloud is not None else 0,
                               "height": cloud.height if cloud is not None else 0}
        if rec.fix is not None:
            out["truth_fix"] = rec.fix.to_dict()
        picks = self.sampling.frames.get(name) if self.sampling else None
        cut = self.budget_cut.get(name)
        if picks is not None or cut:
            fed = picks if picks is not None else [f.index for f in frames]
            out["frames_run"] = [k for k in fed if k not in set(cut or ())]
        if cut:
            out["frames_cut_by_budget"] = list(cut)
        skipped = self.skipped_frames().get(name)
        if skipped:
            # Not judged: a throughput matter, charged by the lag check only.
            out["frames_skipped"] = list(skipped)
            base = out.get("frames_run", [f.index for f in frames])
            out["frames_run"] = [k for k in base if k not in set(skipped)]
        return out

    def container_meta(self) -> dict[str, Any]:
        """The container's limits and what the worker got (``extra_data.container``)."""
        worker = self.container.worker_memory_mb(int(self.rubric.limits.get("memory_mb", 3072)))
        return {**self.container.to_dict(), "worker_memory_mb": worker,
                "submission_seconds": self._limits().submission_seconds}

    def engine_meta(self) -> dict[str, Any]:
        """Which ROS engine ran the node (results.json ``extra_data.engine``)."""
        from grader.sandbox.engines import rclpy_version

        doc: dict[str, Any] = {"name": self.engine, "ros": self.ros_distro}
        if self.engine == "rclpy":
            doc.update(distro="jazzy", rclpy=rclpy_version(),
                       check_fields=self.ros_distro == "humble")
        return doc

    def report_context(self) -> dict[str, Any]:
        """What the HTML report needs beyond results.json (never written to disk as such)."""
        return {
            "evidence": self.evidence,
            "reference_evidence": self.reference_evidence,
            "truths": self.graded_truths(),
            "sampling": ({**self.sampling.to_dict(), "reason": self.sampling.reason()}
                         if self.sampling else None),
            "checks": self.checks,
            "scan": self.scan_report,
            "sources": self.sources,
            "timing_recording": self.timing_name,
            "timing_stamps": self.timing_stamps,
            "timing": dict(self.rubric.timing),
            "public_only": self.opts.public_only,
            "rubric": self.rubric,
        }


NO_REFERENCE = "No reference solution here: timing uses the plain 0.5x budget."


def _reference_file() -> Path:
    return reference_dir() / "cylinder_node.py"


def _capped(limits: Any, seconds: float | None) -> Any:
    """``limits`` with the job's time at most ``seconds`` (None: as it is)."""
    import dataclasses

    if seconds is None:
        return limits
    return dataclasses.replace(limits, submission_seconds=min(limits.submission_seconds,
                                                              seconds))


def _points(frames_dir: Path | None) -> int:
    """Points per frame of a frame-cache folder (its first header), 0 if unreadable."""
    if frames_dir is None:
        return 0
    heads = frame_files(Path(frames_dir))[:1]
    try:
        head = json.loads(heads[0].read_text("utf-8"))
        return int(head["height"]) * int(head["width"])
    except (IndexError, OSError, ValueError, KeyError, TypeError):
        return 0


def _never_started(ev: RunEvidence, tasks: list, probes: list[ProbeSpec]) -> RunEvidence:
    """The timing run's evidence, with the recordings and probes marked not run as the
    sandbox marks them when the node cannot be imported or constructed."""
    from grader.evidence import ProbeResult, RecordingRun, StudentError

    err = ev.import_error if not ev.imported else ev.construct_error
    what = "the import failed" if not ev.imported else "the node's construction failed"
    why = StudentError("not-run", f"not run: {what} ({err.message if err else 'no error'})")
    for t in tasks:
        n = len(t.frames) if t.frames is not None else len(frame_files(Path(t.frames_dir)))
        ev.recordings[t.name] = RecordingRun(name=t.name, frames_total=n, stopped=why)
    for p in probes:
        ev.probes[p.name] = ProbeResult(name=p.name, method="", ok=False, error=why,
                                        note="not run")
    return ev


def _guard_key(g: Any) -> tuple:
    # A guard two runs report is said once, in the recordings run's words: a count in it (the
    # other grader folders hidden) may differ between the runs and says nothing new.
    return (g.what, re.sub(r"\d+", "N", g.detail or ""), g.file, g.line)


def _merge_guards(ev: RunEvidence, other: RunEvidence) -> None:
    seen = {_guard_key(g) for g in ev.guards}
    ev.guards = [g for g in other.guards if _guard_key(g) not in seen] + list(ev.guards)
    ev.restarts += other.restarts
    ev.wall_seconds += other.wall_seconds


def _merge_probes(ev: RunEvidence, probes: RunEvidence) -> RunEvidence:
    """The recordings' evidence with the probe run's results, guards and restarts added."""
    ev.probes = dict(probes.probes)
    _merge_guards(ev, probes)
    if probes.stdout_tail:
        ev.stdout_tail = ("--- the methods on test points ---\n" + probes.stdout_tail
                          + "\n--- the recordings ---\n" + ev.stdout_tail)[-65536:]
    if probes.stopped is not None and ev.stopped is None:
        ev.stopped = probes.stopped
    return ev


def _merge_timing(ev: RunEvidence, timing: RunEvidence | None, name: str | None) -> RunEvidence:
    """The recordings' evidence with the timing run's recording, guards and restarts added."""
    if timing is None or not name or name not in timing.recordings:
        return ev
    ev.recordings[name] = timing.recordings[name]
    _merge_guards(ev, timing)
    if timing.stdout_tail:
        sep = "\n" if ev.stdout_tail.startswith("--- ") else "\n--- the recordings ---\n"
        ev.stdout_tail = (timing.stdout_tail + sep + ev.stdout_tail)[-65536:]
    return ev


def _budget_cut(ev: RunEvidence, tasks: list) -> dict[str, list[int]]:
    """Per recording, the positions the time budget cut (not judged), when any were run.

    A node that finished no frame of any recording cannot be judged on what it did: then
    nothing is excluded and every frame is charged as not run, as before sampling existed.
    """
    names = [t.name for t in tasks]
    ran = sum(len(ev.recordings[n].frames) for n in names if n in ev.recordings)
    cut = {n: sorted(ev.recordings[n].cut) for n in names
           if n in ev.recordings and ev.recordings[n].cut}
    if ran:
        return cut
    from grader.evidence import StudentError

    for n in cut:
        if ev.recordings[n].stopped is None:
            ev.recordings[n].stopped = StudentError(
                "timeout", "not run: the time budget ran out before the node finished a frame")
    return {}


def _zero(rubric, public_only: bool, why: str) -> list[CheckResult]:
    return [
        CheckResult(spec.id, spec.category, spec.name, 0.0, spec.points, f"Not graded: {why}")
        for spec in rubric.checks(public_only)
    ]
