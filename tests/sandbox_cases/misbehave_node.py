# fmt: off
# ruff: noqa
"""Misbehaves on one frame, chosen by BEHAVIOUR below (the test rewrites that line)."""

import os
import sys

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

BEHAVIOUR = "none"
BAD_FRAME = 1


class MisbehavingNode(Node):
    def __init__(self):
        super().__init__("misbehaving")
        self.n = -1
        self.pub = self.create_publisher(String, "seen", 10)
        self.create_subscription(PointCloud2, "/oakd/points", self.cb, 10)

    def cb(self, msg):
        self.n += 1
        self.pub.publish(String(data=f"frame {self.n}"))
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        if round((stamp - 1_700_000_000 * 10**9) / 5e8) != BAD_FRAME:
            return
        if BEHAVIOUR == "loop":
            while True:
                pass
        if BEHAVIOUR == "stubborn_loop":
            while True:
                try:
                    while True:
                        pass
                except BaseException:
                    pass
        if BEHAVIOUR == "masked_loop":  # the alarm blocked in this thread: only a kill ends it
            import signal

            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
            while True:
                pass
        if BEHAVIOUR == "os_exit":
            os._exit(3)
        if BEHAVIOUR == "sys_exit":
            sys.exit(2)
        if BEHAVIOUR == "segfault":
            import ctypes

            ctypes.string_at(0)
        if BEHAVIOUR == "memory":
            big = np.ones(50 * 1024**3 // 8)
            return big.sum()
        if BEHAVIOUR == "print":
            chunk = "x" * (1 << 20)
            for _ in range(200):
                print(chunk)
