"""Per-frame overhead of the sandbox (driver + serialization + parent decode) at 1280x720.

Run: .venv/bin/python bench/sandbox_overhead.py [frames]
"""

from __future__ import annotations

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
REPUBLISH = '''
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
class N(Node):
    def __init__(self):
        super().__init__("n")
        self.pub = self.create_publisher(PointCloud2, "echo", 10)
        self.create_subscription(PointCloud2, "/oakd/points", self.pub.publish, 10)
'''


def bench(name: str, source: str | None, case: str, n: int) -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        job = make_job(tmp, case, frames=0)
        if source is not None:
            (job.workspace / "node.py").write_text(source)
        from sandbox_helpers import write_frames

        from grader.sandbox.protocol import FrameTask

        job.frame_tasks = [FrameTask("rec", write_frames(tmp / "frames", n, 720, 1280))]
        walls, cbs, startups = [], [], []
        for _ in range(3):  # best of three: the machine is shared
            job.frame_tasks[0].max_frames = None
            t0 = time.perf_counter()
            ev = run_job(job)
            walls.append(time.perf_counter() - t0)
            frames = ev.recordings["rec"].frames
            assert len(frames) == n and all(f.ok for f in frames), frames[:1]
            cbs.append(sum(f.seconds for f in frames))
            # A zero-frame run measures start-up (interpreter, imports, construction).
            job.frame_tasks[0].max_frames = 0
            t1 = time.perf_counter()
            run_job(job)
            startups.append(time.perf_counter() - t1)
        wall, cb, startup = min(walls), min(cbs), min(startups)
        per = (wall - startup - cb) / n
        print(f"{name:28s} frames={n} total={wall:.2f}s startup={startup:.2f}s "
              f"callbacks={cb / n * 1e3:.1f} ms/frame overhead={per * 1e3:.1f} ms/frame")


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    bench("no-op node", NOOP, "skeleton_node", n)
    bench("skeleton node", None, "skeleton_node", n)
    bench("republishes the full cloud", REPUBLISH, "skeleton_node", n)
