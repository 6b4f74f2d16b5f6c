# fmt: off
# ruff: noqa
"""Throttles on wall-clock time, as some students do (at most one frame per 0.9 s)."""

import time

from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String


class ThrottleNode(Node):
    def __init__(self):
        super().__init__("throttle")
        self.last = 0.0
        self.t0 = time.monotonic()
        self.pub = self.create_publisher(String, "processed", 10)
        self.create_subscription(PointCloud2, "/oakd/points", self.cb, 10)

    def cb(self, msg):
        now = time.time()
        if now - self.last < 0.9:
            return
        self.last = now
        self.pub.publish(String(data=f"{time.monotonic() - self.t0:.3f}"))


class RosClockThrottleNode(Node):
    """The same throttle on the node's ROS clock."""

    def __init__(self):
        super().__init__('ros_throttle')
        self.last = None
        self.pub = self.create_publisher(String, 'processed', 10)
        self.create_subscription(PointCloud2, '/oakd/points', self.cb, 10)

    def cb(self, msg):
        now = self.get_clock().now()
        if self.last is not None and (now - self.last).nanoseconds < 0.9e9:
            return
        self.last = now
        self.pub.publish(String(data=str(now.nanoseconds)))
