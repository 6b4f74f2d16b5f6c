# fmt: off
# ruff: noqa
"""Nodes whose callbacks the timing measures: skipping, silent, sleeping, counting."""

import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String


class _Base(Node):
    def __init__(self):
        super().__init__("timing")
        self.pub = self.create_publisher(String, "processed", 10)
        self.create_subscription(PointCloud2, "/oakd/points", self.cb, 10)
        self.calls = 0

    def answer(self, msg):
        self.pub.publish(String(data=str(msg.header.stamp.nanosec)))


class SkipEveryOtherNode(_Base):
    """Answers a cloud only 1.5 s after the last one answered: every other one at 0.5x."""

    last = -1e9

    def cb(self, msg):
        now = time.time()
        if now - self.last < 1.5:
            return
        self.last = now
        self.answer(msg)


class QuietOnOddNode(_Base):
    """Has nothing to say for every other cloud (by its stamp), however late it comes."""

    def cb(self, msg):
        if msg.header.stamp.nanosec >= 500_000_000:
            return
        self.answer(msg)


class SleepyNode(_Base):
    """Sleeps 0.3 s in every callback: off the CPU, not waiting for one."""

    def cb(self, msg):
        time.sleep(0.3)
        self.answer(msg)


class CountingNode(_Base):
    """Works (about 50 ms of CPU) and answers on every other callback it is called, by count."""

    def cb(self, msg):
        self.calls += 1
        self.get_logger().info(f"call {self.calls}")
        x = np.arange(200_000, dtype=np.float64)
        for _ in range(20):
            x = np.sqrt(x * x + 1.0)
        if self.calls % 2 == 1:
            self.answer(msg)


class NeverNode(_Base):
    """Works on every cloud and never publishes (it forgot to)."""

    def cb(self, msg):
        self.calls += 1
        self.get_logger().info(f"call {self.calls}")
