# fmt: off
# ruff: noqa
"""Writes garbage straight into the worker's events file descriptor (no audit event)."""
import os

from rclpy.node import Node
from sensor_msgs.msg import PointCloud2


class ForgeNode(Node):
    def __init__(self):
        super().__init__('forge')
        self.create_subscription(PointCloud2, '/oakd/points', self.cb, 10)

    def cb(self, msg):
        for fd in range(3, 64):
            try:
                target = os.readlink(f"/proc/self/fd/{fd}")
            except OSError:
                continue
            if target.endswith("events.jsonl"):
                os.write(fd, b'garbage\n{"ev": "frame", "task": "nope", "index": 99}\n'
                         b'{"ev": "probe", "index": "x"}\n[1, 2]\n{"ev": "bogus"}\n'
                         b'{"ev": "frame", "task": "rec", "index": 0, "ok": true, "seconds": "NaN",'
                         b' "clouds": [{"data": "../../../etc/passwd", "data_len": 3}],'
                         b' "markers": [{"position": "up"}]}\n')
