# fmt: off
# ruff: noqa
"""Publishes a stage cloud built with ``msg.data = array.tobytes()`` (a common student form)."""

import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2, PointField

N_POINTS = 40_000  # 640 kB of data a message


class BytesNode(Node):
    def __init__(self):
        super().__init__("bytes_node")
        self.pub = self.create_publisher(PointCloud2, "pipeline/stage0_box", 10)
        self.create_subscription(PointCloud2, "/oakd/points", self.cb, 10)

    def cb(self, msg):
        pts = np.zeros((N_POINTS, 4), dtype=np.float32)
        out = PointCloud2()
        out.header = msg.header
        out.height, out.width = 1, N_POINTS
        out.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                      for i, n in enumerate("xyz")]
        out.point_step, out.row_step = 16, 16 * N_POINTS
        out.data = pts.tobytes()
        self.pub.publish(out)
        try:
            out.height = 1.5  # a float in a uint32 field: Humble raises, Jazzy does not check
            self.get_logger().info("unchecked")
        except AssertionError:
            self.get_logger().info("checked")
