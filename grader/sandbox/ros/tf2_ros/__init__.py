"""Minimal ``tf2_ros`` stand-in: a Buffer that knows only what it is told, no threads."""

from __future__ import annotations

from tf2_ros.buffer import Buffer  # noqa: F401
from tf2_ros.errors import (  # noqa: F401
    ConnectivityException,
    ExtrapolationException,
    InvalidArgumentException,
    LookupException,
    TimeoutException,
    TransformException,
)
from tf2_ros.static_transform_broadcaster import StaticTransformBroadcaster  # noqa: F401
from tf2_ros.transform_broadcaster import TransformBroadcaster  # noqa: F401
from tf2_ros.transform_listener import TransformListener  # noqa: F401
