"""The parameter API of the stand-in's rclpy Node: declare, get, set, describe, callbacks."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    NoParameterOverrideProvidedException,
    ParameterAlreadyDeclaredException,
    ParameterImmutableException,
    ParameterNotDeclaredException,
)
from rclpy.parameter import Parameter


class NodeParameters:
    """Node's parameter methods, as Humble's ``rclpy.node.Node`` has them.

    The node sets the state they share in its constructor: ``_parameters`` and
    ``_descriptors`` (by name), ``_parameter_overrides``, ``_allow_undeclared_parameters`` and
    ``_parameters_callbacks``.
    """

    _parameters: dict[str, Parameter]
    _descriptors: dict[str, Any]
    _parameter_overrides: dict[str, Parameter]
    _allow_undeclared_parameters: bool
    _parameters_callbacks: list[Callable]

    def declare_parameter(self, name: str, value: Any = None, descriptor: Any = None,
                          ignore_override: bool = False) -> Parameter:
        """Declare one parameter (an override from the harness or the node wins).

        Raises:
            ParameterAlreadyDeclaredException: Declared before (``use_sim_time`` always is).
            TypeError: The value's type is not a parameter type (e.g. a numpy array).
            InvalidParameterTypeException: An override of another type, without dynamic typing.
        """
        from rcl_interfaces.msg import ParameterDescriptor

        if name in self._parameters:
            raise ParameterAlreadyDeclaredException([name])
        descriptor = ParameterDescriptor() if descriptor is None else descriptor
        if isinstance(value, Parameter.Type):
            ptype, value = value, None
        else:
            ptype = Parameter.Type.from_parameter_value(value)
            if value is None:
                descriptor.dynamic_typing = True
        override = None if ignore_override else self._parameter_overrides.get(name)
        if override is not None:
            if (not descriptor.dynamic_typing and ptype != Parameter.Type.NOT_SET
                    and override.type_ != ptype):
                raise InvalidParameterTypeException(override, ptype.name)
            value, ptype = override.value, override.type_
        if value is None and ptype != Parameter.Type.NOT_SET and not descriptor.dynamic_typing:
            raise NoParameterOverrideProvidedException(name)
        descriptor.name = name
        descriptor.type = ptype.value
        self._check_range(name, value, descriptor)
        param = Parameter(name, ptype, value)
        self._descriptors[name] = descriptor
        self._parameters[name] = param
        return param

    def declare_parameters(self, namespace: str, parameters: list, ignore_override: bool = False
                           ) -> list[Parameter]:
        out = []
        for item in parameters:
            if isinstance(item, str):
                item = (item,)
            name = f"{namespace}.{item[0]}" if namespace else item[0]
            value = item[1] if len(item) > 1 else None
            desc = item[2] if len(item) > 2 else None
            out.append(self.declare_parameter(name, value, desc, ignore_override))
        return out

    def undeclare_parameter(self, name: str) -> None:
        if name not in self._parameters:
            raise ParameterNotDeclaredException(name)
        if self._descriptors[name].read_only:
            raise ParameterImmutableException(name)
        del self._parameters[name]
        del self._descriptors[name]

    def has_parameter(self, name: str) -> bool:
        return name in self._parameters

    def get_parameter(self, name: str) -> Parameter:
        """Raises: ParameterNotDeclaredException (unless undeclared parameters are allowed)."""
        if name in self._parameters:
            return self._parameters[name]
        if self._allow_undeclared_parameters:
            return Parameter(name, Parameter.Type.NOT_SET, None)
        raise ParameterNotDeclaredException(name)

    def get_parameters(self, names: list[str]) -> list[Parameter]:
        return [self.get_parameter(n) for n in names]

    def get_parameter_or(self, name: str, alternative_value: Parameter | None = None
                         ) -> Parameter:
        if alternative_value is None:
            alternative_value = Parameter(name, Parameter.Type.NOT_SET)
        return self._parameters.get(name, alternative_value)

    def get_parameters_by_prefix(self, prefix: str) -> dict[str, Parameter]:
        pre = prefix + "." if prefix else ""
        return {k[len(pre):]: v for k, v in self._parameters.items()
                if k.startswith(pre)}

    def describe_parameter(self, name: str) -> Any:
        if name not in self._descriptors:
            raise ParameterNotDeclaredException(name)
        return self._descriptors[name]

    def describe_parameters(self, names: list[str]) -> list[Any]:
        return [self.describe_parameter(n) for n in names]

    def add_on_set_parameters_callback(self, callback: Callable) -> None:
        self._parameters_callbacks.insert(0, callback)

    def remove_on_set_parameters_callback(self, callback: Callable) -> None:
        self._parameters_callbacks.remove(callback)

    def set_parameters(self, parameter_list: list[Parameter]) -> list[Any]:
        """Set each parameter; returns one ``SetParametersResult`` per parameter.

        Raises:
            ParameterNotDeclaredException: Undeclared and undeclared parameters not allowed.
        """
        return [self._set_one(p) for p in parameter_list]

    def set_parameters_atomically(self, parameter_list: list[Parameter]) -> Any:
        from rcl_interfaces.msg import SetParametersResult

        for p in parameter_list:
            r = self._set_one(p, dry_run=True)
            if not r.successful:
                return r
        for p in parameter_list:
            self._set_one(p)
        return SetParametersResult(successful=True)

    def _set_one(self, p: Parameter, dry_run: bool = False) -> Any:
        from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult

        if p.name not in self._parameters:
            if not self._allow_undeclared_parameters:
                raise ParameterNotDeclaredException(p.name)
            self._descriptors[p.name] = ParameterDescriptor(name=p.name, dynamic_typing=True)
        desc = self._descriptors[p.name]
        if desc.read_only:
            return SetParametersResult(successful=False, reason="Trying to set a read-only "
                                       f"parameter: {p.name}.")
        if not desc.dynamic_typing and p.type_ != Parameter.Type(desc.type) \
                and desc.type != 0:
            return SetParametersResult(
                successful=False,
                reason=f"Wrong parameter type, expected '{Parameter.Type(desc.type)}' got "
                f"'{p.type_}'")
        try:
            self._check_range(p.name, p.value, desc)
        except InvalidParameterValueException as e:
            return SetParametersResult(successful=False, reason=str(e))
        for cb in self._parameters_callbacks:
            r = cb([p])
            if not getattr(r, "successful", False):
                return r
        if not dry_run:
            self._parameters[p.name] = p
        return SetParametersResult(successful=True)

    @staticmethod
    def _check_range(name: str, value: Any, desc: Any) -> None:
        for rng in list(desc.floating_point_range) + list(desc.integer_range):
            if isinstance(value, (int, float)) and not isinstance(value, bool) and not (
                    rng.from_value <= value <= rng.to_value):
                raise InvalidParameterValueException(
                    name, value, f"Value must be within [{rng.from_value}, {rng.to_value}]")
