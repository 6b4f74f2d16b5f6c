# fmt: off
# ruff: noqa
"""Stores the latest cloud; a 0.25 s timer processes it (a common student layout)."""

from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String


class TimerNode(Node):
    def __init__(self):
        super().__init__("timer_node")
        self.latest = None
        self.pub = self.create_publisher(String, "done", 10)
        self.create_subscription(PointCloud2, "/oakd/points", self.cb, 10)
        self.create_timer(0.25, self.tick)

    def cb(self, msg):
        self.latest = msg

    def tick(self):
        if self.latest is None:
            return
        self.pub.publish(String(data=str(self.latest.width)))
        self.latest = None
