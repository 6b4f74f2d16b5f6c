"""Worker start-up with the allowlist root against the blocklist view (issue 12).

Each run is a whole ``run_job`` of a node that subscribes and does nothing, on zero frames:
interpreter start, the worker's imports, the namespaces, the view, the privilege drop, the
student's import and construction. The two views alternate, so load changes hit both alike.

Run (as root, where the allowlist root is built): .venv/bin/python bench/worker_startup.py [n]
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from sandbox_helpers import make_job  # noqa: E402

from grader.sandbox.runner import run_job  # noqa: E402

NOOP = '''
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
class N(Node):
    def __init__(self):
        super().__init__("n")
        self.create_subscription(PointCloud2, "/oakd/points", lambda m: None, 10)
'''


def main(n: int = 10) -> None:
    """Print the median start-up of each view over ``n`` runs, and their ratio."""
    times: dict[str, list[float]] = {"blocklist": [], "allowlist": []}
    notes: dict[str, str] = {}
    with tempfile.TemporaryDirectory() as d:
        for i in range(n):
            for view in times:
                tmp = Path(d) / f"{view}{i}"
                job = make_job(tmp, "skeleton_node", frames=1, view=view, node_class="N")
                (job.workspace / "node.py").write_text(NOOP)
                job.frame_tasks[0].max_frames = 0
                t0 = time.perf_counter()
                ev = run_job(job)
                times[view].append(time.perf_counter() - t0)
                assert ev.constructed, ev.construct_error
                notes[view] = next((g.detail for g in ev.guards if g.what == "view"), "?")
    for view, ts in times.items():
        print(f"{view:9s}: median {statistics.median(ts) * 1000:7.1f} ms over {n} "
              f"(min {min(ts) * 1000:.1f}, max {max(ts) * 1000:.1f}) - {notes[view][:60]}")
    ratio = statistics.median(times["allowlist"]) / statistics.median(times["blocklist"])
    print(f"allowlist / blocklist: {ratio:.2f}")
    from grader.sandbox.blocklist import widen

    t0 = time.perf_counter()
    widened = widen([], [])
    print(f"widening the blocklist (parent side, once per job): "
          f"{(time.perf_counter() - t0) * 1000:.1f} ms, {len(widened)} paths")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)
