"""The sandbox jobs of a grade: the frame tasks, the probes, and the student's and reference's jobs."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from grader import spill
from grader.evidence import ProbeSpec
from grader.grade.recordings import GradedRecording, TimingFrames, frame_root
from grader.grade.setting import Setting
from grader.grade.submission import Intake
from grader.resources import cache_dir, data_root


def _rate(setting: Setting) -> float:
    return float(setting.rubric.timing.get("rate", 0.5))


def recording_tasks(setting: Setting, recordings: dict[str, GradedRecording]) -> list:
    """One ``FrameTask`` a graded recording, every frame, in rubric order."""
    from grader.sandbox.runner import FrameTask

    rate = _rate(setting)
    return [FrameTask(name=name, frames_dir=rec.frames_dir, rate=rate)
            for name, rec in recordings.items()]


def timing_tasks(setting: Setting, timing: TimingFrames) -> list:
    """The timing frames' ``FrameTask`` (none without timing frames)."""
    from grader.sandbox.runner import FrameTask

    if timing.frames_dir is None or not timing.name:
        return []
    return [FrameTask(name=timing.name, frames_dir=timing.frames_dir,
                      max_frames=len(timing.stamps), rate=_rate(setting))]


def first_frames(tasks: list, n: int | None) -> list:
    """The tasks, fed their first ``n`` frames only (None: as they are)."""
    return tasks if n is None else [dataclasses.replace(t, max_frames=n) for t in tasks]


def probe_specs(setting: Setting) -> list[ProbeSpec]:
    """The method calls on test points every check category asks for."""
    from grader.checks import cylinders, labeling, planes, preprocessing

    seed = setting.rubric.seed
    specs: list[ProbeSpec] = []
    for mod, fn in ((preprocessing, "preprocessing_probes"), (planes, "plane_probes"),
                    (cylinders, "cylinder_probes"), (labeling, "hsv_probes")):
        build = getattr(mod, fn, None)
        if build is not None:
            specs.extend(build(seed))
    return specs


def forbidden(setting: Setting) -> list[Path]:
    """What the worker must never read: the grader's data, the truth, the grade's outputs."""
    from grader.recordings.parsedcache import parsed_root

    opts = setting.opts
    root = data_root()
    paths = [root / "rubrics", root / "reference", root / "fixtures", root / "tests",
             cache_dir() / "full", cache_dir() / "truth", opts.out.resolve(),
             parsed_root(frame_root(opts))]
    if opts.bags:
        paths.append(opts.bags.resolve())
    kept = spill.active()
    if kept is not None:  # the published clouds and the checks' arrays of this grade
        paths.append(kept.folder)
    paths += list(opts.forbidden_extra)
    return [p.resolve() for p in paths]


def student_job(setting: Setting, intake: Intake, tasks: list, probes: list[ProbeSpec],
                limits: Any) -> Any:
    """The student's node's ``SandboxJob`` on ``tasks`` and ``probes`` within ``limits``."""
    from grader.sandbox.runner import SandboxJob
    from grader.scan.rules import banned_modules

    loc = intake.located
    return SandboxJob(
        workspace=intake.workspace.root,
        module_file=loc.graded_file,
        module_name=loc.module_name,
        import_roots=list(loc.import_roots),
        node_class=loc.node_class,
        pipeline_class=loc.pipeline_class,
        pipeline_module=getattr(loc, "pipeline_module", None),
        helper_modules=[m for m, _, _ in getattr(loc, "helper_modules", [])],
        frame_tasks=tasks,
        probes=probes,
        seed=setting.rubric.seed,
        limits=limits,
        banned_modules=list(banned_modules(setting.rubric.scan_rules)),
        forbidden_paths=forbidden(setting),
        engine=setting.engine,
        ros_distro=setting.ros_distro,
    )


def reference_job(setting: Setting, workspace: Path, tasks: list, limits: Any) -> Any:
    """The reference's ``SandboxJob`` (its copy in ``workspace``) on the timing ``tasks``."""
    from grader.sandbox.runner import SandboxJob

    return SandboxJob(
        workspace=workspace,
        module_file="cylinder_node.py",
        module_name="cylinder_node",
        import_roots=[workspace],
        node_class="CylinderProcessorNode",
        pipeline_class="CylinderPipeline",
        pipeline_module=None,
        frame_tasks=tasks,
        probes=[],
        seed=setting.rubric.seed,
        limits=limits,
        banned_modules=[],
        forbidden_paths=forbidden(setting),
        engine=setting.engine,
        ros_distro=setting.ros_distro,
    )
