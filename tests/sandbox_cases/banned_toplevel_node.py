# fmt: off
# ruff: noqa
# A node whose module imports a banned library unguarded, and uses it only on odd frames.
import json
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String


class BannedTopNode(Node):
    def __init__(self):
        super().__init__("banned_top")
        self.pub = self.create_publisher(String, "out", 10)
        self.sub = self.create_subscription(PointCloud2, "/oakd/points", self.cb, 10)
        self.n = 0

    def cb(self, msg):
        self.n += 1
        if self.n % 2 == 0:
            text = json.dumps({"n": self.n})
        else:
            text = str(self.n)
        self.pub.publish(String(data=text))
