# fmt: off
# ruff: noqa
"""A small correct-ish node: box filter, one stage cloud, one CYLINDER marker."""

import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2, PointField
from visualization_msgs.msg import Marker, MarkerArray


class PipelineConfig:
    def __init__(self):
        self.topic = "/oakd/points"
        self.box_min = np.array([-1.0, -0.6, 0.2])
        self.box_max = np.array([1.0, 0.6, 2.5])
        self.cyl_radius = 0.055


class CylinderPipeline:
    def __init__(self, cfg):
        self.cfg = cfg

    def box_filter(self, pts, colors):
        m = np.all((pts >= self.cfg.box_min) & (pts <= self.cfg.box_max), axis=1)
        return pts[m], colors[m]


class StageNode(Node):
    def __init__(self):
        super().__init__("stage_node")
        self.cfg = PipelineConfig()
        self.pipeline = CylinderPipeline(self.cfg)
        self.pub = self.create_publisher(PointCloud2, "pipeline/stage0_box", 10)
        self.pub_m = self.create_publisher(MarkerArray, "viz/detections", 10)
        self.create_subscription(PointCloud2, self.cfg.topic, self.cb, 10)

    def cb(self, msg):
        raw = np.frombuffer(msg.data, dtype=np.float32).reshape(-1, msg.point_step // 4)
        pts = raw[:, :3]
        ok = np.all(np.isfinite(pts), axis=1)
        pts = pts[ok]
        rgb = raw[ok, 4].view(np.uint32)
        cols = np.vstack([(rgb >> 16) & 255, (rgb >> 8) & 255, rgb & 255]).T / 255.0
        pts, cols = self.pipeline.box_filter(pts, cols)
        out = PointCloud2()
        out.header.frame_id = msg.header.frame_id
        out.header.stamp = msg.header.stamp
        out.height, out.width = 1, len(pts)
        out.fields = [
            PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
            for i, n in enumerate("xyz")
        ]
        out.is_bigendian, out.point_step, out.row_step, out.is_dense = (
            False,
            12,
            12 * len(pts),
            True,
        )
        out.data = pts.astype(np.float32).tobytes()
        self.pub.publish(out)
        ma = MarkerArray()
        m = Marker()
        m.header.frame_id = msg.header.frame_id
        m.ns = "cyl"
        m.id = 7
        m.type = Marker.CYLINDER
        m.action = Marker.ADD
        c = pts.mean(axis=0)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (
            float(c[0]),
            float(c[1]),
            float(c[2]),
        )
        m.pose.orientation.x, m.pose.orientation.w = 0.7071, 0.7071
        m.scale.x = m.scale.y = 0.11
        m.scale.z = 0.4
        m.color.g, m.color.a = 1.0, 0.8
        ma.markers.append(m)
        self.pub_m.publish(ma)
