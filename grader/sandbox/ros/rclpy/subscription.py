"""rclpy.subscription.Subscription: the driver calls ``.callback(msg)`` itself."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


class Subscription:
    """A subscription on a resolved topic (``.topic``; ``.topic_given`` as written)."""

    def __init__(self, node: Any, msg_type: type, topic: str, topic_given: str,
                 callback: Callable, qos_profile: Any, raw: bool) -> None:
        self.node = node
        self.msg_type = msg_type
        self.type_name = msg_type._TYPE_NAME
        self.topic = topic
        self.topic_given = topic_given
        self.callback = callback
        self.qos_profile = qos_profile
        self.depth = qos_profile.depth
        self.raw = raw
        self.destroyed = False
        self.event_handlers: list[Any] = []

    @property
    def topic_name(self) -> str:
        return self.topic

    @property
    def handle(self) -> Any:
        return self

    def destroy(self) -> None:
        self.destroyed = True
