"""tf2_ros.transform_listener.TransformListener: subscribes /tf and /tf_static into a Buffer."""

from __future__ import annotations

from typing import Any


class TransformListener:
    """Creates the two subscriptions a real listener has; messages fed to them fill the buffer."""

    def __init__(self, buffer: Any, node: Any, *, spin_thread: bool = False, qos: Any = None,
                 static_qos: Any = None, tf_topic: str = "/tf",
                 tf_static_topic: str = "/tf_static") -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from tf2_msgs.msg import TFMessage

        self.buffer = buffer
        self.node = node
        self.tf_sub = node.create_subscription(
            TFMessage, tf_topic, self.callback, qos or QoSProfile(depth=100))
        self.tf_static_sub = node.create_subscription(
            TFMessage, tf_static_topic, self.static_callback,
            static_qos or QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def callback(self, data: Any) -> None:
        for t in data.transforms:
            self.buffer.set_transform(t, "default_authority")

    def static_callback(self, data: Any) -> None:
        for t in data.transforms:
            self.buffer.set_transform_static(t, "default_authority")

    def unregister(self) -> None:
        self.node.destroy_subscription(self.tf_sub)
        self.node.destroy_subscription(self.tf_static_sub)
