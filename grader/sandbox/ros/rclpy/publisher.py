"""rclpy.publisher.Publisher: ``publish`` appends to ``rclpy._harness.published``."""

from __future__ import annotations

from typing import Any

from _ros_msg import timed

from rclpy import _harness


class Publisher:
    """A publisher on a resolved topic (``.topic``; ``.topic_given`` as the student wrote it)."""

    def __init__(self, node: Any, msg_type: type, topic: str, topic_given: str,
                 qos_profile: Any) -> None:
        self.node = node
        self.msg_type = msg_type
        self.type_name = msg_type._TYPE_NAME
        self.topic = topic
        self.topic_given = topic_given
        self.qos_profile = qos_profile
        self.depth = qos_profile.depth
        self.destroyed = False
        self.event_handlers: list[Any] = []

    @property
    def topic_name(self) -> str:
        return self.topic

    @property
    def handle(self) -> Any:
        return self

    @timed("publish")
    def publish(self, msg: Any) -> None:
        """Record ``msg`` (a snapshot) as ``(topic, type_name, msg)``.

        Raises:
            TypeError: ``msg`` is not of the publisher's type (as rclpy) or a sequence in it
                holds elements of the wrong type.
            RuntimeError: The publisher or its node was destroyed.
        """
        if self.destroyed:
            raise RuntimeError("publisher has been destroyed")
        if isinstance(msg, self.msg_type):
            rec = msg._snapshot() if _harness.copy_on_publish else msg
            _harness.published.append((self.topic, self.type_name, rec))
        elif isinstance(msg, bytes):
            _harness.published.append((self.topic, self.type_name, msg))
        else:
            raise TypeError(f"Expected {self.msg_type}, got {type(msg)}")

    def get_subscription_count(self) -> int:
        """Subscriptions in the sandbox on this topic plus ``_harness.external_subscribers``."""
        return self.node.count_subscribers(self.topic)

    def assert_liveliness(self) -> None:
        """Nothing to assert."""

    def wait_for_all_acked(self, timeout: Any = None) -> bool:
        return True

    def destroy(self) -> None:
        self.destroyed = True
