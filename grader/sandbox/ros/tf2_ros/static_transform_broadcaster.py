"""tf2_ros.static_transform_broadcaster.StaticTransformBroadcaster: TFMessage on /tf_static."""

from __future__ import annotations

from typing import Any


class StaticTransformBroadcaster:
    def __init__(self, node: Any, qos: Any = None) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from tf2_msgs.msg import TFMessage

        self.pub_tf = node.create_publisher(
            TFMessage, "/tf_static",
            qos or QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def sendTransform(self, transform: Any) -> None:  # noqa: N802  (tf2's name)
        from tf2_msgs.msg import TFMessage

        ts = list(transform) if isinstance(transform, (list, tuple)) else [transform]
        self.pub_tf.publish(TFMessage(transforms=ts))
