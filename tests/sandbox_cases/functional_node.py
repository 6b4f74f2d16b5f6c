# fmt: off
# ruff: noqa
"""No Node subclass: main() builds a plain Node and spins (seen in student repositories)."""
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

def main():
    rclpy.init()
    node = Node('functional')
    pub = node.create_publisher(String, 'widths', 10)

    def cb(msg):
        pub.publish(String(data=str(msg.width)))

    node.create_subscription(PointCloud2, '/oakd/points', cb, 10)
    try:
        rclpy.spin(node)
    finally:
        node.destroy_node()
        rclpy.shutdown()
