import rclpy
from rclpy.node import Node

from cyl_pkg.helpers import cluster_points
from . import util


class CylinderNode(Node):
    def __init__(self):
        super().__init__("cylinder_node")
        self.scale = util.SCALE


def main():
    rclpy.init()
    rclpy.spin(CylinderNode())
