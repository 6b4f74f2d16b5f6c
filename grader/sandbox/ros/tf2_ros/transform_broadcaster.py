"""tf2_ros.transform_broadcaster.TransformBroadcaster: publishes TFMessage on /tf."""

from __future__ import annotations

from typing import Any


class TransformBroadcaster:
    def __init__(self, node: Any, qos: Any = 100) -> None:
        from tf2_msgs.msg import TFMessage

        self.pub_tf = node.create_publisher(TFMessage, "/tf", qos)

    def sendTransform(self, transform: Any) -> None:  # noqa: N802  (tf2's name)
        from tf2_msgs.msg import TFMessage

        ts = list(transform) if isinstance(transform, (list, tuple)) else [transform]
        self.pub_tf.publish(TFMessage(transforms=ts))
