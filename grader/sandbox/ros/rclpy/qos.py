"""rclpy.qos: QoS profiles and policies (ROS 2 Humble's names and values)."""

from __future__ import annotations

from enum import Enum, IntEnum
from typing import Any

from rclpy.duration import Duration
from rclpy.exceptions import InvalidQoSProfileException


class QoSPolicyKind(IntEnum):
    INVALID = 1 << 0
    DURABILITY = 1 << 1
    DEADLINE = 1 << 2
    LIVELINESS = 1 << 3
    RELIABILITY = 1 << 4
    HISTORY = 1 << 5
    LIFESPAN = 1 << 6
    DEPTH = 1 << 7
    LIVELINESS_LEASE_DURATION = 1 << 8
    AVOID_ROS_NAMESPACE_CONVENTIONS = 1 << 9


class _Policy(IntEnum):
    @property
    def short_key(self) -> str:
        return self.name.lower()

    @classmethod
    def get_from_short_key(cls, name: str) -> int:
        return cls[name.upper()].value


class HistoryPolicy(_Policy):
    SYSTEM_DEFAULT = 0
    KEEP_LAST = 1
    KEEP_ALL = 2
    UNKNOWN = 3


class ReliabilityPolicy(_Policy):
    SYSTEM_DEFAULT = 0
    RELIABLE = 1
    BEST_EFFORT = 2
    UNKNOWN = 3


class DurabilityPolicy(_Policy):
    SYSTEM_DEFAULT = 0
    TRANSIENT_LOCAL = 1
    VOLATILE = 2
    UNKNOWN = 3


class LivelinessPolicy(_Policy):
    SYSTEM_DEFAULT = 0
    AUTOMATIC = 1
    MANUAL_BY_TOPIC = 3
    UNKNOWN = 4


QoSHistoryPolicy = HistoryPolicy
QoSReliabilityPolicy = ReliabilityPolicy
QoSDurabilityPolicy = DurabilityPolicy
QoSLivelinessPolicy = LivelinessPolicy

_SLOTS = ("history", "depth", "reliability", "durability", "lifespan", "deadline",
          "liveliness", "liveliness_lease_duration", "avoid_ros_namespace_conventions")


class QoSProfile:
    """A quality-of-service profile; needs ``history`` or ``depth`` like Humble's."""

    __slots__ = tuple("_" + s for s in _SLOTS)

    def __init__(self, **kwargs: Any) -> None:
        assert all(k in _SLOTS for k in kwargs), \
            f"Invalid arguments passed to constructor: {kwargs.keys()!r}"
        if "history" not in kwargs:
            if "depth" not in kwargs:
                raise InvalidQoSProfileException("History and/or depth settings are required.")
            kwargs["history"] = HistoryPolicy.KEEP_LAST
        self.history = kwargs["history"]
        if self.history == HistoryPolicy.KEEP_LAST and "depth" not in kwargs:
            raise InvalidQoSProfileException("History set to KEEP_LAST without a depth setting.")
        self.depth = kwargs.get("depth", 0)
        self.reliability = kwargs.get("reliability", ReliabilityPolicy.RELIABLE)
        self.durability = kwargs.get("durability", DurabilityPolicy.VOLATILE)
        self.lifespan = kwargs.get("lifespan", Duration())
        self.deadline = kwargs.get("deadline", Duration())
        self.liveliness = kwargs.get("liveliness", LivelinessPolicy.SYSTEM_DEFAULT)
        self.liveliness_lease_duration = kwargs.get("liveliness_lease_duration", Duration())
        self.avoid_ros_namespace_conventions = kwargs.get("avoid_ros_namespace_conventions", False)

    def _set(self, name: str, value: Any, enum: type | None = None) -> None:
        if enum is not None:
            value = enum(value)
        object.__setattr__(self, "_" + name, value)

    history = property(lambda s: s._history, lambda s, v: s._set("history", v, HistoryPolicy))
    reliability = property(lambda s: s._reliability,
                           lambda s, v: s._set("reliability", v, ReliabilityPolicy))
    durability = property(lambda s: s._durability,
                          lambda s, v: s._set("durability", v, DurabilityPolicy))
    liveliness = property(lambda s: s._liveliness,
                          lambda s, v: s._set("liveliness", v, LivelinessPolicy))
    lifespan = property(lambda s: s._lifespan, lambda s, v: s._set("lifespan", v))
    deadline = property(lambda s: s._deadline, lambda s, v: s._set("deadline", v))
    liveliness_lease_duration = property(lambda s: s._liveliness_lease_duration,
                                         lambda s, v: s._set("liveliness_lease_duration", v))
    avoid_ros_namespace_conventions = property(
        lambda s: s._avoid_ros_namespace_conventions,
        lambda s, v: s._set("avoid_ros_namespace_conventions", bool(v)))

    @property
    def depth(self) -> int:
        return self._depth

    @depth.setter
    def depth(self, value: int) -> None:
        assert isinstance(value, int), "depth must be an int"
        self._set("depth", value)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, QoSProfile):
            return False
        return all(getattr(self, s) == getattr(other, s) for s in _SLOTS)

    def __hash__(self) -> int:
        return hash(tuple(getattr(self, s) for s in _SLOTS[:4]))

    def __repr__(self) -> str:
        return "QoSProfile(" + ", ".join(f"{s}={getattr(self, s)!r}" for s in _SLOTS) + ")"


qos_profile_default = QoSProfile(depth=10)
qos_profile_system_default = QoSProfile(
    history=HistoryPolicy.SYSTEM_DEFAULT, reliability=ReliabilityPolicy.SYSTEM_DEFAULT,
    durability=DurabilityPolicy.SYSTEM_DEFAULT)
qos_profile_sensor_data = QoSProfile(
    depth=5, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
qos_profile_services_default = QoSProfile(depth=10)
qos_profile_parameters = QoSProfile(depth=1000)
qos_profile_parameter_events = QoSProfile(depth=1000)
qos_profile_action_status_default = QoSProfile(
    depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
qos_profile_unknown = QoSProfile(
    history=HistoryPolicy.UNKNOWN, reliability=ReliabilityPolicy.UNKNOWN,
    durability=DurabilityPolicy.UNKNOWN, liveliness=LivelinessPolicy.UNKNOWN)


class QoSPresetProfiles(Enum):
    UNKNOWN = qos_profile_unknown
    DEFAULT = qos_profile_default
    SYSTEM_DEFAULT = qos_profile_system_default
    SENSOR_DATA = qos_profile_sensor_data
    SERVICES_DEFAULT = qos_profile_services_default
    PARAMETERS = qos_profile_parameters
    PARAMETER_EVENTS = qos_profile_parameter_events
    ACTION_STATUS_DEFAULT = qos_profile_action_status_default

    @classmethod
    def short_keys(cls) -> list[str]:
        return [m.name.lower() for m in cls]

    @classmethod
    def get_from_short_key(cls, name: str) -> QoSProfile:
        return cls[name.upper()].value


class QoSOverridingOptions:
    def __init__(self, policy_kinds: Any, *, callback: Any = None, entity_id: Any = None) -> None:
        self.policy_kinds, self.callback, self.entity_id = policy_kinds, callback, entity_id

    @classmethod
    def with_default_policies(cls, *, callback: Any = None, entity_id: Any = None) -> Any:
        return cls([QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH, QoSPolicyKind.RELIABILITY],
                   callback=callback, entity_id=entity_id)


def qos_depth(qos: Any) -> int:
    """Return the depth of an ``int`` or ``QoSProfile`` argument (the stand-in's helper)."""
    return qos if isinstance(qos, int) else qos.depth
