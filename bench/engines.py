"""Per-frame callback time of the reference and two variants on each ROS engine (full resolution).

Usage: ``.venv/bin/python bench/engines.py [--frames N] [--ros humble|jazzy] [NAME ...]``

Each node runs in the real sandboxed worker (``run_job``: namespaces, allowlist root, guards)
on the first ``--frames`` full-resolution frames of the rubric's timing recording, once on the
stand-in and once on real rclpy (needs ``pip install -e ".[ros]"``), engines alternating per
node so load changes hit both alike. Printed: median and max wall time per frame and median
CPU time (on a shared machine the wall time includes waiting for a core). Names are variants
of ``fixtures/submissions/variants/make_variants.py`` or ``reference``; the default is the
reference, ``bug_struct_decode`` (per-point ``struct`` decoding: the interpreter's cost) and
``bug_no_voxel`` (no voxel grid: large stage clouds, so Humble's per-byte check of
``PointCloud2.data`` weighs most). A node that fails a frame is reported, not timed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "fixtures" / "submissions" / "variants"))

DEFAULT = ["reference", "bug_struct_decode", "bug_no_voxel"]


def _submission(name: str, tmp: Path) -> Path:
    if name == "reference":
        return REPO / "reference" / "cylinder_node.py"
    import make_variants

    return make_variants.build(name, tmp / "subs")


def time_node(name: str, engine: str, ros: str, frames: int, tmp: Path) -> list[tuple[float, float]]:
    """Run one node on ``frames`` timing frames; return ``(wall, cpu)`` seconds per frame.

    Raises:
        RuntimeError: The node did not import, construct or process a frame.
    """
    from grader import run as grader_run
    from grader.grade.jobs import forbidden
    from grader.grade.limits import node_limits
    from grader.grade.recordings import timing_frames
    from grader.grade.setting import Setting
    from grader.grade.submission import take_in
    from grader.progress import Progress
    from grader.rubric import load_rubric
    from grader.sandbox.runner import FrameTask, SandboxJob, run_job

    rubric = load_rubric(REPO / "rubrics" / "assignment1.yaml")
    rubric.timing["frames"] = frames
    opts = grader_run.GradeOptions(submission=_submission(name, tmp), out=tmp / "out",
                                   rubric=rubric, progress=Progress.quiet(), engine=engine)
    work = tmp / f"{name}-{engine}"
    work.mkdir(parents=True)
    work.chmod(0o711)
    setting = Setting.of(opts, work, Progress.quiet())
    setting.ros_distro = ros
    intake = take_in(setting, {})
    if not intake.opened:
        raise RuntimeError(f"{name}: {intake.error}")
    frames_dir = timing_frames(setting).frames_dir
    loc = intake.located
    job = SandboxJob(workspace=intake.workspace.root, module_file=loc.graded_file,
                     module_name=loc.module_name, import_roots=list(loc.import_roots),
                     node_class=loc.node_class, pipeline_class=loc.pipeline_class,
                     pipeline_module=getattr(loc, "pipeline_module", None),
                     frame_tasks=[FrameTask(name="timing", frames_dir=frames_dir,
                                            max_frames=frames, rate=0.5)],
                     seed=rubric.seed, limits=node_limits(setting),
                     forbidden_paths=forbidden(setting), engine=engine, ros_distro=ros)
    ev = run_job(job)
    run = ev.recordings.get("timing")
    if not ev.constructed or run is None or not run.frames:
        raise RuntimeError(f"{name} on {engine}: {ev.import_error or ev.construct_error}")
    bad = [f for f in run.frames if not f.ok]
    if bad:
        raise RuntimeError(f"{name} on {engine}: frame {bad[0].index}: {bad[0].error}")
    return [(f.seconds, f.cpu_seconds) for f in run.frames]


def main(argv: list[str] | None = None) -> int:
    """Print one line per node and engine; 0 when every run processed every frame."""
    from grader.sandbox import engines

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", default=DEFAULT)
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--ros", default="humble", choices=("humble", "jazzy"))
    args = ap.parse_args(argv)
    why = engines.rclpy_missing()
    if why:
        print(f"real rclpy is not installed ({why}): {engines.INSTALL_HINT}", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory(prefix="bench-engines-") as d:
        tmp = Path(d)
        tmp.chmod(0o755)
        print(f"{'node':24s} {'engine':8s} {'median ms':>10s} {'max ms':>8s} {'cpu ms':>8s}"
              f"  ({args.frames} full-resolution frames, ros: {args.ros})")
        for name in args.names:
            for engine in engines.ENGINES:
                try:
                    per = time_node(name, engine, args.ros, args.frames, tmp)
                except RuntimeError as exc:
                    print(f"{name:24s} {engine:8s} failed: {str(exc)[:150]}", flush=True)
                    continue
                wall = [w * 1000 for w, _ in per]
                cpu = [c * 1000 for _, c in per]
                print(f"{name:24s} {engine:8s} {statistics.median(wall):10.0f} "
                      f"{max(wall):8.0f} {statistics.median(cpu):8.0f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
