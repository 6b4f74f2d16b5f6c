"""rclpy.node.Node for the sandbox: entities are recorded, nothing touches a network."""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from typing import Any

from rclpy import _harness
from rclpy._node_parameters import NodeParameters
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import ROSClock
from rclpy.context import Context, get_default_context
from rclpy.exceptions import (
    InvalidNamespaceException,
    InvalidNodeNameException,
    InvalidTopicNameException,
    NotInitializedException,
)
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rclpy.timer import Rate, Timer

_NODE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _validate_qos(qos: Any) -> QoSProfile:
    if isinstance(qos, QoSProfile):
        return qos
    if isinstance(qos, int) and not isinstance(qos, bool):
        if qos < 0:
            raise ValueError("history depth must be greater than or equal to zero")
        return QoSProfile(depth=qos)
    raise TypeError(f"Expected QoSProfile or int, but received {type(qos)!r}")


def _check_msg_type(msg_type: Any) -> None:
    if not (isinstance(msg_type, type) and getattr(msg_type, "_TYPE_NAME", "")):
        raise AttributeError(
            f"type object '{getattr(msg_type, '__name__', type(msg_type).__name__)}' has no "
            "attribute '_TYPE_SUPPORT' This might be a ROS 1 message type but it should be a "
            "ROS 2 message type. Make sure to source your ROS 2 workspace after your ROS 1 "
            "workspace.")


class Node(NodeParameters):
    """A ROS 2 node (Humble's constructor signature); its parameter API is in
    :class:`rclpy._node_parameters.NodeParameters`."""

    PARAM_REL_TOL = 1e-6

    def __init__(
        self,
        node_name: str,
        *,
        context: Context | None = None,
        cli_args: list[str] | None = None,
        namespace: str | None = None,
        use_global_arguments: bool = True,
        enable_rosout: bool = True,
        start_parameter_services: bool = True,
        parameter_overrides: list[Parameter] | None = None,
        allow_undeclared_parameters: bool = False,
        automatically_declare_parameters_from_overrides: bool = False,
    ) -> None:
        self._context = get_default_context() if context is None else context
        if not self._context.ok():
            raise NotInitializedException("cannot create node")
        if not isinstance(node_name, str) or not _NODE_NAME.match(node_name):
            raise InvalidNodeNameException(
                str(node_name), "node name must not contain characters other than "
                "alphanumerics or '_', and must not start with a number")
        ns = namespace or "/"
        if not ns.startswith("/"):
            ns = "/" + ns
        if ns != "/" and (ns.endswith("/") or not all(_TOKEN.match(t) for t in ns[1:].split("/"))):
            raise InvalidNamespaceException(ns, "namespace is invalid")
        self.__node_name = node_name
        self.__namespace = ns
        self.__publishers: list[Publisher] = []
        self.__subscriptions: list[Subscription] = []
        self.__timers: list[Timer] = []
        self.__destroyed = False
        self._parameters: dict[str, Parameter] = {}
        self._descriptors: dict[str, Any] = {}
        self._parameters_callbacks: list[Callable] = []
        self._allow_undeclared_parameters = allow_undeclared_parameters
        self._parameter_overrides: dict[str, Parameter] = {}
        for name, value in _harness.parameter_overrides.items():
            self._parameter_overrides[name] = Parameter(name, value=value)
        for p in parameter_overrides or []:
            self._parameter_overrides[p.name] = p
        self._default_callback_group = MutuallyExclusiveCallbackGroup()
        self._clock = ROSClock()
        self._logger = RcutilsLogger(
            (ns[1:].replace("/", ".") + "." if ns != "/" else "") + node_name)
        self._executor: Any = None
        self.declare_parameter("use_sim_time", False)
        if automatically_declare_parameters_from_overrides:
            for name, p in self._parameter_overrides.items():
                if name not in self._parameters:
                    self.declare_parameter(name, p.value)
        _harness.nodes.append(self)

    # -- identity ---------------------------------------------------------------------------
    def get_name(self) -> str:
        return self.__node_name

    def get_namespace(self) -> str:
        return self.__namespace

    def get_fully_qualified_name(self) -> str:
        return self.__namespace.rstrip("/") + "/" + self.__node_name

    @property
    def context(self) -> Context:
        return self._context

    @property
    def handle(self) -> Any:
        return self

    @property
    def default_callback_group(self) -> Any:
        return self._default_callback_group

    @property
    def executor(self) -> Any:
        return self._executor

    @executor.setter
    def executor(self, new_executor: Any) -> None:
        self._executor = new_executor
        if new_executor is not None:
            new_executor.add_node(self)

    @property
    def publishers(self) -> Iterator[Publisher]:
        yield from (p for p in self.__publishers if not p.destroyed)

    @property
    def subscriptions(self) -> Iterator[Subscription]:
        yield from (s for s in self.__subscriptions if not s.destroyed)

    @property
    def timers(self) -> Iterator[Timer]:
        yield from (t for t in self.__timers if not t.destroyed)

    @property
    def clients(self) -> Iterator[Any]:
        yield from ()

    @property
    def services(self) -> Iterator[Any]:
        yield from ()

    @property
    def guards(self) -> Iterator[Any]:
        yield from ()

    @property
    def waitables(self) -> Iterator[Any]:
        yield from ()

    def get_logger(self) -> RcutilsLogger:
        return self._logger

    def get_clock(self) -> ROSClock:
        return self._clock

    # -- names ------------------------------------------------------------------------------
    def resolve_topic_name(self, topic: str, *, only_expand: bool = False) -> str:
        """Expand ``topic`` like rcl: relative names go under the namespace, ``~`` is private.

        Raises:
            InvalidTopicNameException: The name is empty or not made of valid tokens.
        """
        if not isinstance(topic, str) or not topic:
            raise InvalidTopicNameException(str(topic), "topic name must not be empty")
        name = topic.replace("{node}", self.__node_name).replace(
            "{ns}", self.__namespace).replace("{namespace}", self.__namespace)
        ns = self.__namespace.rstrip("/")
        if name.startswith("~"):
            if len(name) > 1 and name[1] != "/":
                raise InvalidTopicNameException(topic, "'~' must be followed by '/'", 1)
            name = f"{ns}/{self.__node_name}{name[1:]}"
        elif not name.startswith("/"):
            name = f"{ns}/{name}"
        tokens = name[1:].split("/")
        if name.endswith("/") or not all(_TOKEN.match(t) for t in tokens):
            bad = next((t for t in tokens if not _TOKEN.match(t)), "")
            raise InvalidTopicNameException(
                topic, "topic name must be made of tokens of alphanumerics and '_' separated "
                f"by '/', a token must not start with a number (bad token {bad!r})")
        return name

    # -- entities ---------------------------------------------------------------------------
    def _check_alive(self) -> None:
        if self.__destroyed:
            raise RuntimeError("node has been destroyed")

    def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any, *,
                         callback_group: Any = None, event_callbacks: Any = None,
                         qos_overriding_options: Any = None,
                         publisher_class: Any = None) -> Publisher:
        """Create a publisher; ``publish`` appends to ``rclpy._harness.published``."""
        self._check_alive()
        qos = _validate_qos(qos_profile)
        _check_msg_type(msg_type)
        pub = Publisher(self, msg_type, self.resolve_topic_name(topic), topic, qos)
        self.__publishers.append(pub)
        return pub

    def create_subscription(self, msg_type: Any, topic: str, callback: Callable, qos_profile: Any,
                            *, callback_group: Any = None, event_callbacks: Any = None,
                            qos_overriding_options: Any = None, raw: bool = False) -> Subscription:
        """Create a subscription; the driver delivers messages by calling ``.callback``."""
        self._check_alive()
        qos = _validate_qos(qos_profile)
        _check_msg_type(msg_type)
        if not callable(callback):
            raise TypeError(f"callback must be callable, got {type(callback).__name__}")
        sub = Subscription(self, msg_type, self.resolve_topic_name(topic), topic, callback, qos,
                           raw)
        self.__subscriptions.append(sub)
        return sub

    def create_timer(self, timer_period_sec: float, callback: Callable,
                     callback_group: Any = None, clock: Any = None) -> Timer:
        """Create a timer; the driver fires it (``_harness.fire_due_timers``)."""
        self._check_alive()
        period_ns = int(float(timer_period_sec) * 1e9)
        if period_ns < 0:
            raise ValueError("timer period must be non-negative")
        t = Timer(callback, period_ns, clock or self._clock)
        self.__timers.append(t)
        return t

    def create_rate(self, frequency: float, clock: Any = None) -> Rate:
        if frequency <= 0:
            raise ValueError("frequency must be > 0")
        return Rate(Timer(lambda: None, int(1e9 / frequency), clock or self._clock))

    def create_guard_condition(self, callback: Callable, callback_group: Any = None) -> Any:
        return _Guard(callback)

    def create_client(self, srv_type: Any, srv_name: str, **kwargs: Any) -> Any:
        raise NotImplementedError("services are not available in the grader's sandbox")

    def create_service(self, srv_type: Any, srv_name: str, callback: Any, **kwargs: Any) -> Any:
        raise NotImplementedError("services are not available in the grader's sandbox")

    def destroy_publisher(self, publisher: Publisher) -> bool:
        if publisher in self.__publishers and not publisher.destroyed:
            publisher.destroy()
            return True
        return False

    def destroy_subscription(self, subscription: Subscription) -> bool:
        if subscription in self.__subscriptions and not subscription.destroyed:
            subscription.destroy()
            return True
        return False

    def destroy_timer(self, timer: Timer) -> bool:
        if timer in self.__timers and not timer.destroyed:
            timer.destroy()
            return True
        return False

    def destroy_rate(self, rate: Rate) -> bool:
        rate.destroy()
        return True

    def destroy_node(self) -> bool:
        """Destroy every entity; the node stays in ``_harness.nodes``."""
        for e in self.__publishers + self.__subscriptions + self.__timers:
            e.destroy()
        self.__destroyed = True
        return True

    # -- graph ------------------------------------------------------------------------------
    def count_subscribers(self, topic_name: str) -> int:
        t = self.resolve_topic_name(topic_name)
        return _harness.external_subscribers + sum(
            1 for n in _harness.nodes for s in _harness.subscriptions(n) if s.topic == t)

    def count_publishers(self, topic_name: str) -> int:
        t = self.resolve_topic_name(topic_name)
        return _harness.external_publishers.get(t, 0) + sum(
            1 for n in _harness.nodes for p in _harness.publishers(n) if p.topic == t)

    def get_topic_names_and_types(self, no_demangle: bool = False) -> list[tuple[str, list[str]]]:
        seen: dict[str, set[str]] = {}
        for n in _harness.nodes:
            for e in _harness.publishers(n) + _harness.subscriptions(n):
                seen.setdefault(e.topic, set()).add(e.type_name)
        return sorted((k, sorted(v)) for k, v in seen.items())

    def get_node_names(self) -> list[str]:
        return [n.get_name() for n in _harness.nodes]

    def get_node_names_and_namespaces(self) -> list[tuple[str, str]]:
        return [(n.get_name(), n.get_namespace()) for n in _harness.nodes]

    def get_publishers_info_by_topic(self, topic_name: str, no_mangle: bool = False) -> list:
        return []

    def get_subscriptions_info_by_topic(self, topic_name: str, no_mangle: bool = False) -> list:
        return []

    def __enter__(self) -> Node:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.destroy_node()


class _Guard:
    def __init__(self, callback: Callable) -> None:
        self.callback = callback

    def trigger(self) -> None:
        self.callback()

    def destroy(self) -> None:
        """Nothing to free."""
