"""What a sandboxed run has done and what is left: its frames, cuts and probes, in order."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from grader.evidence import FrameRun, ProbeResult, RecordingRun, RunEvidence, StudentError
from grader.sandbox.outputs import int_of
from grader.sandbox.protocol import MAX_STR, SandboxJob, frame_files

# An item the worker runs: ("frame", task, position in the task) or ("probe", -, probe index).
Item = tuple[str, int, int]
# Where a worker starts: {"task": t, "frame": i, "probe": p}, as resume.json says it.
Resume = dict[str, int]


class Ledger:
    """The run's items (every frame of every task, then the probes) and what became of each."""

    def __init__(self, job: SandboxJob, ev: RunEvidence,
                 progress: Callable[[str, int, int], None] | None) -> None:
        """Args:
            job: The job.
            ev: The evidence being built: its recordings are made here, one per frame task.
            progress: Called as ``progress(task, done, total)`` (see ``run_job``).
        """
        self.job = job
        self.ev = ev
        self._progress = progress
        self.counts: list[int] = []
        # Per task, the original position of each frame fed (a sample feeds some of them).
        self.picks: list[list[int]] = []
        for t in job.frame_tasks:
            n = len(frame_files(Path(t.frames_dir)))
            n = n if t.max_frames is None else min(n, int(t.max_frames))
            pick = list(range(n)) if t.frames is None else [k for k in t.frames if 0 <= k < n]
            self.picks.append(pick)
            self.counts.append(len(pick))
        for t, n in zip(job.frame_tasks, self.counts):
            ev.recordings[t.name] = RecordingRun(name=t.name, frames_total=n)
        self.frames: dict[tuple[int, int], FrameRun] = {}
        self.cut: set[tuple[int, int]] = set()  # (task, i) not run: the time budget ran out

    def items(self) -> list[Item]:
        """Every item in the order the worker runs them."""
        items = [("frame", t, i) for t, n in enumerate(self.counts) for i in range(n)]
        return items + [("probe", len(self.counts), p) for p in range(len(self.job.probes))]

    def is_done(self, item: Item) -> bool:
        """Whether ``item`` has a result (or was cut)."""
        kind, t, i = item
        if kind == "frame":
            return (t, i) in self.frames or (t, i) in self.cut
        return self.job.probes[i].name in self.ev.probes

    def first_open(self) -> Resume | None:
        """Where a worker would resume: the first item without a result; None when all have."""
        for kind, t, i in self.items():
            if not self.is_done((kind, t, i)):
                return {"task": t, "frame": i if kind == "frame" else 0,
                        "probe": i if kind == "probe" else 0}
        return None

    def probes_left(self) -> Resume | None:
        """Where to resume to run the probes not done yet, when none of them needs the node
        (that just kept dying); None otherwise."""
        left = [i for kind, t, i in self.items()
                if kind == "probe" and not self.is_done((kind, t, i))]
        if not left or any(self.job.probes[i].target == "node" for i in left):
            return None
        return {"task": len(self.counts), "frame": 0, "probe": left[0]}

    def slowest(self) -> float | None:
        """The wall seconds of the job's slowest frame that finished, or None."""
        done = [f.seconds for f in self.frames.values() if f.ok]
        return max(done) if done else None

    def fastest(self) -> float | None:
        """The wall seconds of the job's fastest frame that finished, or None."""
        done = [f.seconds for f in self.frames.values() if f.ok]
        return min(done) if done else None

    def stamp(self, t: int, i: int) -> int:
        """The recorded stamp of a frame, from the frame cache (the worker died on it)."""
        try:
            files = frame_files(Path(self.job.frame_tasks[t].frames_dir))
            doc = json.loads(files[self.picks[t][i]].read_text("utf-8"))
            return int_of(doc.get("stamp_ns"))
        except (OSError, ValueError, IndexError, AttributeError):
            return 0

    def frame_failed(self, t: int, i: int, seconds: float, err: StudentError) -> None:
        """Charge frame ``i`` of task ``t`` with ``err`` (the worker died or was stopped on it)."""
        self.frames[(t, i)] = FrameRun(index=self.picks[t][i], stamp_ns=self.stamp(t, i),
                                       ok=False, seconds=seconds, error=err)

    def cut_tasks(self, t0: int, whole: bool) -> None:
        """Mark the frames of task ``t0`` (of every task from it on, when ``whole``) that have
        no result as cut: the time budget, not the node, ended them."""
        for t in range(t0, len(self.counts) if whole else t0 + 1):
            rec = self.ev.recordings[self.job.frame_tasks[t].name]
            for i in range(self.counts[t]):
                if (t, i) not in self.frames and (t, i) not in self.cut:
                    self.cut.add((t, i))
                    rec.cut.append(self.picks[t][i])
            self.progress(t)

    def not_run(self, nxt: Resume | None, why: str, frames_only: bool = False) -> None:
        """Say why the items from ``nxt`` on were not run (frames by their recording)."""
        if nxt is None:
            return
        err = StudentError("not-run", why[:MAX_STR])
        for kind, t, i in self.items():
            if self.is_done((kind, t, i)) or (frames_only and kind != "frame"):
                continue
            if kind == "frame":
                rec = self.ev.recordings[self.job.frame_tasks[t].name]
                if rec.stopped is None:
                    rec.stopped = err
            else:
                name = self.job.probes[i].name
                self.ev.probes[name] = ProbeResult(name=name, method="", ok=False, error=err,
                                                   note="not run")

    def finish(self) -> None:
        """Put the frames into their recordings, in order; give what has no result a reason."""
        for t, task in enumerate(self.job.frame_tasks):
            rec = self.ev.recordings[task.name]
            rec.frames = [self.frames[(t, i)] for i in range(self.counts[t])
                          if (t, i) in self.frames]
            if len(rec.frames) + len(rec.cut) < rec.frames_total and rec.stopped is None:
                rec.stopped = StudentError("not-run", "not run: the node could not be fed")
        for spec in self.job.probes:
            if spec.name not in self.ev.probes:
                self.ev.probes[spec.name] = ProbeResult(
                    name=spec.name, method="", ok=False,
                    error=StudentError("not-run", "not run"), note="not run")

    def progress(self, task: int | None) -> None:
        """Tell the progress callback about task ``task`` (None: the probes)."""
        if self._progress is None:
            return
        if task is None:
            self._progress("probes", len(self.ev.probes), len(self.job.probes))
        else:
            done = sum(1 for (t, _) in self.frames if t == task)
            self._progress(self.job.frame_tasks[task].name, done, self.counts[task])
