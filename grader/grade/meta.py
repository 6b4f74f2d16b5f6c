"""The grade told: results.json's ``output`` and ``extra_data``, and what the HTML report needs."""

from __future__ import annotations

from typing import Any

from grader.grade.judged import graded_truths, skipped_frames
from grader.grade.limits import node_limits
from grader.grade.outcome import Outcome
from grader.grade.recordings import GradedRecording
from grader.grade.setting import Setting
from grader.sandbox.protocol import SETUP_NOTES


def output_text(outcome: Outcome) -> str:
    """results.json's ``output``: how the node ran, what was sampled or skipped, each score.

    Args:
        outcome: The grade, its checks and deductions scored.

    Returns:
        The text, a line a matter.
    """
    lines = []
    run = outcome.run.evidence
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
    sampling = outcome.run.sampling
    if sampling is not None and (sampling.sampled or sampling.cut):
        lines.append(sampling.reason())
    skipped = skipped_frames(outcome.run, outcome.recordings)
    if skipped:
        where = "; ".join(f"{k} {', '.join(map(str, v))}" for k, v in skipped.items())
        lines.append(
            f"Your node skipped {sum(len(v) for v in skipped.values())} frames to keep up "
            f"({where}): the callback returned publishing nothing, and answered the same "
            "cloud fed again after a pause. Skipping is charged once, by the lag check; "
            "planes, cylinders, labels and ROS output are judged on the frames it answered.")
    if outcome.run.container_review:
        lines.append(f"Some frames ran out of memory: the container has "
                     f"{outcome.setting.container.memory_mb} MB (a TA has been told).")
    for res in outcome.checks:
        lines.append(f"{res.name}: {res.score:g}/{res.max_score:g}")
    for d in outcome.deductions:
        lines.append(f"Deduction {d.id}: {d.points:g} ({d.reason})")
    if outcome.setting.opts.public_only:
        lines.append("This self-check runs the public checks only; the real grade runs more.")
    return "\n".join(lines)


def extra_meta(outcome: Outcome) -> dict[str, Any]:
    """results.json's ``extra_data`` from the grade: seconds, engine, container, intake, the
    node located, the recordings as run, the reference, the budget, the sample and the run.

    Args:
        outcome: The grade.

    Returns:
        The metadata.
    """
    setting, run = outcome.setting, outcome.run
    meta: dict[str, Any] = {"seconds": setting.seconds, "engine": engine_meta(setting),
                            "container": container_meta(setting)}
    meta.update(_submission_meta(outcome))
    meta["recordings"] = {n: _recording_meta(outcome, n, r)
                          for n, r in outcome.recordings.items()}
    meta["reference"] = {"timed": run.reference.evidence is not None,
                         "why_not": run.reference.skipped}
    if run.budget is not None:
        meta["budget"] = run.budget.to_dict()
    if run.sampling is not None:
        meta["sampling"] = run.sampling.to_dict()
    elif run.budget_cut:
        meta["sampling"] = {"sampled": False, "stride": 1, "frames": {},
                            "cut_by_budget": dict(run.budget_cut)}
    ev = run.evidence
    if ev is not None:
        meta["isolation"] = [{"what": g.what, "detail": g.detail}
                             for g in ev.guards if g.what in SETUP_NOTES]
        meta["run"] = {
            "imported": ev.imported,
            "constructed": ev.constructed,
            "restarts": ev.restarts,
            "wall_seconds": round(ev.wall_seconds, 3),
            "node_class": ev.node_class,
        }
    return meta


def _submission_meta(outcome: Outcome) -> dict[str, Any]:
    """What intake took in and which node it found to grade."""
    meta: dict[str, Any] = {}
    ws, located = outcome.intake.workspace, outcome.intake.located
    if ws is not None:
        meta["intake"] = {
            "source_kind": ws.source_kind,
            "files": len(ws.files),
            "skipped": [list(s) for s in ws.skipped][:50],
            "notes": list(ws.notes),
        }
    if located is not None:
        meta["located"] = {
            "graded_file": located.graded_file,
            "module_name": located.module_name,
            "node_class": located.node_class,
            "pipeline_class": located.pipeline_class,
            "helper_modules": [{"module": m, "file": f, "functions": fs}
                               for m, f, fs in located.helper_modules],
            "reason": located.reason,
            "candidates": located.candidates,
        }
    return meta


def _recording_meta(outcome: Outcome, name: str, rec: GradedRecording) -> dict[str, Any]:
    """A recording's size, truth fix, and the frames run, cut by the budget and skipped."""
    run = outcome.run
    frames = rec.truth.frames
    cloud = frames[0].cloud if frames else None
    out: dict[str, Any] = {"path": rec.truth.path, "frames": len(frames),
                           "width": cloud.width if cloud is not None else 0,
                           "height": cloud.height if cloud is not None else 0}
    if rec.fix is not None:
        out["truth_fix"] = rec.fix.to_dict()
    picks = run.sampling.frames.get(name) if run.sampling else None
    cut = run.budget_cut.get(name)
    if picks is not None or cut:
        fed = picks if picks is not None else [f.index for f in frames]
        out["frames_run"] = [k for k in fed if k not in set(cut or ())]
    if cut:
        out["frames_cut_by_budget"] = list(cut)
    skipped = skipped_frames(run, outcome.recordings).get(name)
    if skipped:
        # Not judged: a throughput matter, charged by the lag check only.
        out["frames_skipped"] = list(skipped)
        base = out.get("frames_run", [f.index for f in frames])
        out["frames_run"] = [k for k in base if k not in set(skipped)]
    return out


def container_meta(setting: Setting) -> dict[str, Any]:
    """The container's limits and what the worker got (``extra_data.container``)."""
    container = setting.container
    worker = container.worker_memory_mb(int(setting.rubric.limits.get("memory_mb", 3072)))
    return {**container.to_dict(), "worker_memory_mb": worker,
            "submission_seconds": node_limits(setting).submission_seconds}


def engine_meta(setting: Setting) -> dict[str, Any]:
    """Which ROS engine ran the node (results.json ``extra_data.engine``)."""
    from grader.sandbox.engines import rclpy_version

    doc: dict[str, Any] = {"name": setting.engine, "ros": setting.ros_distro}
    if setting.engine == "rclpy":
        doc.update(distro="jazzy", rclpy=rclpy_version(),
                   check_fields=setting.ros_distro == "humble")
    return doc


def report_context(outcome: Outcome) -> dict[str, Any]:
    """What the HTML report needs beyond results.json (never written to disk as such).

    Args:
        outcome: The grade.

    Returns:
        The context: the evidence, the truths judged, the sample, the checks, the scan, the
        sources, the timing frames and the rubric.
    """
    setting, run = outcome.setting, outcome.run
    sampling = run.sampling
    return {
        "evidence": run.evidence,
        "reference_evidence": run.reference.evidence,
        "truths": graded_truths(run, outcome.recordings),
        "sampling": ({**sampling.to_dict(), "reason": sampling.reason()}
                     if sampling else None),
        "checks": outcome.checks,
        "scan": outcome.scan.report,
        "sources": outcome.scan.sources,
        "timing_recording": outcome.timing.name,
        "timing_stamps": outcome.timing.stamps,
        "timing": dict(setting.rubric.timing),
        "public_only": setting.opts.public_only,
        "rubric": setting.rubric,
    }
