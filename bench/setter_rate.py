"""The nominal rate of Humble's per-element setter check: its loop's time over the reference's.

Usage::

    python bench/setter_rate.py [--repeats 3] [--rounds 3] [--frames 8] [--mb 2]
        [--conditions idle busy quota] [--json out.json]

The lag check charges the elements that Humble's generated sequence setters check one Python
step at a time (``msg.data = arr.tobytes()``: a step a byte) at a fixed rate on the nominal
machine, the one on which the reference takes ``reference_nominal_seconds`` a frame
(``rubrics/assignment1.yaml``, ``humble_check_ns_per_element``). This measures that rate the way
the lag check's scaling would: in each of ``--repeats`` fresh processes a condition, ``--rounds``
times in turn, the CPU time of the reference's callback on the first ``--frames`` frames of the
full-resolution timing recording (its median a frame) and of the setter loop as the stand-in ran
it before it counted instead (``all(ok(v) for v in value)`` with rosidl's element check, over
``--mb`` MB of a frame's bytes). Each round's ratio, seconds an element over the reference's
seconds a frame, times the reference's nominal seconds, is the rate that round says; the median
over every round and condition is the rubric's figure.

Conditions are ``bench/timing_stability.py``'s: ``idle``; ``busy`` (two spinning processes
beside); ``quota`` (a cgroup v1 ``cpu`` child at 0.5 vCPU; needs root).
"""

from __future__ import annotations

import argparse
import array
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))


# One BLAS thread, as the sandbox's workers run (grader.sandbox.runner): otherwise the
# reference's CPU time counts idle threads' spinning and the rate comes out lower.
THREADS = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "PYTHONHASHSEED": "0"}


def _child(frames: int, rounds: int, mb: float) -> dict[str, Any]:
    """Measure in this process (the stand-in on its path): per round, the reference's CPU
    seconds a frame and the old setter loop's CPU seconds an element."""
    from grader.recordings.generate import ensure_full
    from grader.recordings.reader import read_clouds
    from grader.recordings.truthmake import reference_file, stand_in_dir

    sys.path.insert(0, str(stand_in_dir()))
    import importlib.util

    import _ros_msg
    import rclpy
    from rclpy import _harness
    from sensor_msgs.msg import PointCloud2, PointField

    spec = importlib.util.spec_from_file_location("cylinder_node", reference_file())
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rubric = __import__("yaml").safe_load((REPO / "rubrics" / "assignment1.yaml").read_text())
    msgs = []
    for cloud in read_clouds(ensure_full(rubric["timing"]["recording"])):
        if len(msgs) >= frames:
            break
        m = PointCloud2()
        m.header.frame_id = cloud.frame_id
        m.height, m.width, m.point_step, m.row_step = (cloud.height, cloud.width,
                                                       cloud.point_step, cloud.row_step)
        m.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype,
                               count=f.count) for f in cloud.fields]
        m._adopt_buffer("data", array.array("B", bytes(cloud.data)))  # as the driver hands it
        msgs.append(m)
    value = bytes(msgs[0].data[: int(mb * 1e6)])  # a student's stage cloud as bytes
    ok, _ = _ros_msg._scalar_check("data", "uint8")  # the element check the setter looped
    rclpy.init()
    node = mod.CylinderProcessorNode()
    node.listener_callback(msgs[0])  # warm: imports, caches
    _harness.drain()
    out: dict[str, list[float]] = {"reference": [], "element": []}
    for _ in range(rounds):
        per = []
        for m in msgs:
            c0 = time.process_time()
            node.listener_callback(m)
            per.append(time.process_time() - c0)
            _harness.drain()
        out["reference"].append(float(np.median(per)))
        c0 = time.process_time()
        passed = all(ok(v) for v in value)
        out["element"].append((time.process_time() - c0) / len(value))
        assert passed
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="fresh processes per condition")
    ap.add_argument("--rounds", type=int, default=3, help="reference/loop turns per process")
    ap.add_argument("--frames", type=int, default=8, help="timing frames of the reference")
    ap.add_argument("--mb", type=float, default=2.0, help="MB through the setter loop a round")
    ap.add_argument("--conditions", nargs="+", default=["idle", "busy", "quota"],
                    choices=["idle", "busy", "quota"])
    ap.add_argument("--json", type=Path, help="also write every round here")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(_child(args.frames, args.rounds, args.mb)))
        return 0
    from timing_stability import CGROUP_CPU, Condition

    if "quota" in args.conditions and not os.access(CGROUP_CPU, os.W_OK):
        raise SystemExit(f"the quota condition needs root and {CGROUP_CPU} (cgroup v1 cpu)")
    import yaml

    nominal = float(yaml.safe_load((REPO / "rubrics" / "assignment1.yaml").read_text())
                    ["timing"]["reference_nominal_seconds"])
    rows = []
    print(f"{'cond':<6} {'#':>2} {'ref ms':>7} {'loop ns':>8} {'ratio ns/s':>10} "
          f"{'nominal ns':>10} {'load':>5}", flush=True)
    with tempfile.TemporaryDirectory(prefix="setter-rate-") as tmp:
        for rep in range(args.repeats):
            for cond_name in args.conditions:  # interleaved: each condition sees each spell
                with Condition(cond_name, Path(tmp)) as cond:
                    load = os.getloadavg()[0]
                    p = subprocess.run(
                        [sys.executable, __file__, "--child", "--frames", str(args.frames),
                         "--rounds", str(args.rounds), "--mb", str(args.mb)],
                        capture_output=True, text=True, preexec_fn=cond.preexec(), cwd=REPO,
                        env=os.environ | THREADS)
                if p.returncode != 0:
                    raise SystemExit(f"the measuring process failed:\n{p.stderr[-3000:]}")
                got = json.loads(p.stdout.strip().splitlines()[-1])
                for ref, el in zip(got["reference"], got["element"]):
                    row = {"cond": cond_name, "rep": rep, "reference": ref, "element": el,
                           "nominal_ns": el / ref * nominal * 1e9, "load": round(load, 2)}
                    rows.append(row)
                    print(f"{cond_name:<6} {rep:>2} {ref * 1000:>7.0f} {el * 1e9:>8.1f} "
                          f"{el / ref * 1e9:>10.1f} {row['nominal_ns']:>10.1f} {load:>5.2f}",
                          flush=True)
    print("\ncondition  rounds  nominal ns an element: median (range)")
    for c in args.conditions:
        v = [r["nominal_ns"] for r in rows if r["cond"] == c]
        print(f"{c:<10} {len(v):>6}  {np.median(v):.1f} ({min(v):.1f}-{max(v):.1f})")
    v = [r["nominal_ns"] for r in rows]
    print(f"{'all':<10} {len(v):>6}  {np.median(v):.1f} ({min(v):.1f}-{max(v):.1f}): the rubric's "
          f"humble_check_ns_per_element, at the reference's {nominal * 1000:.0f} ms a frame")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
