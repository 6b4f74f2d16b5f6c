"""The student's three runs' evidence made one: the recordings' run with the timing and probe runs'."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from grader.evidence import ProbeSpec, RunEvidence
from grader.sandbox.protocol import frame_files


def never_started(ev: RunEvidence, tasks: list, probes: list[ProbeSpec]) -> RunEvidence:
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


def merge_probes(ev: RunEvidence, probes: RunEvidence) -> RunEvidence:
    """The recordings' evidence with the probe run's results, guards and restarts added."""
    ev.probes = dict(probes.probes)
    _merge_guards(ev, probes)
    if probes.stdout_tail:
        ev.stdout_tail = ("--- the methods on test points ---\n" + probes.stdout_tail
                          + "\n--- the recordings ---\n" + ev.stdout_tail)[-65536:]
    if probes.stopped is not None and ev.stopped is None:
        ev.stopped = probes.stopped
    return ev


def merge_timing(ev: RunEvidence, timing: RunEvidence | None, name: str | None) -> RunEvidence:
    """The recordings' evidence with the timing run's recording, guards and restarts added."""
    if timing is None or not name or name not in timing.recordings:
        return ev
    ev.recordings[name] = timing.recordings[name]
    _merge_guards(ev, timing)
    if timing.stdout_tail:
        sep = "\n" if ev.stdout_tail.startswith("--- ") else "\n--- the recordings ---\n"
        ev.stdout_tail = (timing.stdout_tail + sep + ev.stdout_tail)[-65536:]
    return ev


def budget_cut(ev: RunEvidence, tasks: list) -> dict[str, list[int]]:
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
