# fmt: off
# ruff: noqa
"""Raises on odd frames only."""

from rclpy.node import Node
from sensor_msgs.msg import PointCloud2


class FlakyNode(Node):
    def __init__(self):
        super().__init__("flaky")
        self.n = 0
        self.create_subscription(PointCloud2, "/oakd/points", self.cb, 10)

    def cb(self, msg):
        self.n += 1
        if self.n % 2 == 0:
            self.helper()

    def helper(self):
        return 1 / 0
