# fmt: off
# ruff: noqa
"""Uses unseeded randomness, the way students do in RANSAC."""

import random

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String


class RandomNode(Node):
    def __init__(self):
        super().__init__("random_node")
        self.rng = np.random.default_rng()
        self.pub = self.create_publisher(String, "draws", 10)
        self.create_subscription(PointCloud2, "/oakd/points", self.cb, 10)

    def cb(self, msg):
        a = self.rng.integers(0, 10**9)
        b = np.random.randint(0, 10**9)
        c = random.randint(0, 10**9)
        d = np.random.default_rng().integers(0, 10**9)
        e = hash("abc") % 1000
        self.pub.publish(String(data=f"{a} {b} {c} {d} {e}"))
