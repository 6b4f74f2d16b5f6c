"""rclpy.parameter.Parameter (ROS 2 Humble's typing rules)."""

from __future__ import annotations

import array
from enum import Enum
from typing import Any


class Parameter:
    """A named, typed parameter value."""

    class Type(Enum):
        NOT_SET = 0
        BOOL = 1
        INTEGER = 2
        DOUBLE = 3
        STRING = 4
        BYTE_ARRAY = 5
        BOOL_ARRAY = 6
        INTEGER_ARRAY = 7
        DOUBLE_ARRAY = 8
        STRING_ARRAY = 9

        @classmethod
        def from_parameter_value(cls, parameter_value: Any) -> Parameter.Type:
            """Infer the type of a Python value like rclpy does.

            Raises:
                TypeError: Not a bool, int, float, str or list/tuple/array of one of them
                    (numpy arrays and numpy integers are refused, as in rclpy).
            """
            v = parameter_value
            if v is None:
                return cls.NOT_SET
            if isinstance(v, bool):
                return cls.BOOL
            if isinstance(v, int):
                return cls.INTEGER
            if isinstance(v, float):
                return cls.DOUBLE
            if isinstance(v, str):
                return cls.STRING
            if isinstance(v, (list, tuple, array.array)):
                if all(isinstance(x, bytes) for x in v):
                    return cls.BYTE_ARRAY
                if all(isinstance(x, bool) for x in v):
                    return cls.BOOL_ARRAY
                if all(isinstance(x, int) for x in v):
                    return cls.INTEGER_ARRAY
                if all(isinstance(x, float) for x in v):
                    return cls.DOUBLE_ARRAY
                if all(isinstance(x, str) for x in v):
                    return cls.STRING_ARRAY
                raise TypeError(
                    f"The given value is not a list of one of the allowed types '{v}'.")
            raise TypeError(f"The given value is not one of the allowed types '{v}'.")

        def check(self, parameter_value: Any) -> bool:
            T = Parameter.Type
            v = parameter_value
            if self == T.NOT_SET:
                return v is None
            if self == T.BOOL:
                return isinstance(v, bool)
            if self == T.INTEGER:
                return isinstance(v, int) and not isinstance(v, bool)
            if self == T.DOUBLE:
                return isinstance(v, float)
            if self == T.STRING:
                return isinstance(v, str)
            elem = {T.BYTE_ARRAY: bytes, T.BOOL_ARRAY: bool, T.INTEGER_ARRAY: int,
                    T.DOUBLE_ARRAY: float, T.STRING_ARRAY: str}[self]
            return isinstance(v, (list, tuple, array.array)) and all(
                isinstance(x, elem) for x in v)

    def __init__(self, name: str, type_: Parameter.Type | None = None, value: Any = None) -> None:
        if type_ is None:
            type_ = Parameter.Type.from_parameter_value(value)
        if not isinstance(type_, Parameter.Type):
            raise TypeError(f"type must be an instance of '{repr(Parameter.Type)}'")
        if not type_.check(value):
            raise ValueError(f"Type '{type_}' and value '{value}' do not agree")
        self._type_, self._name, self._value = type_, name, value

    @classmethod
    def from_parameter_msg(cls, param_msg: Any) -> Parameter:
        return cls(param_msg.name, cls.Type(param_msg.value.type),
                   parameter_value_to_python(param_msg.value))

    @property
    def name(self) -> str:
        return self._name

    @property
    def type_(self) -> Parameter.Type:
        return self._type_

    @property
    def value(self) -> Any:
        return self._value

    def get_parameter_value(self) -> Any:
        """Return an ``rcl_interfaces.msg.ParameterValue`` holding the value."""
        from rcl_interfaces.msg import ParameterValue

        T = Parameter.Type
        pv = ParameterValue(type=self._type_.value)
        v = self._value
        if self._type_ == T.BOOL:
            pv.bool_value = v
        elif self._type_ == T.INTEGER:
            pv.integer_value = v
        elif self._type_ == T.DOUBLE:
            pv.double_value = v
        elif self._type_ == T.STRING:
            pv.string_value = v
        elif self._type_ == T.BYTE_ARRAY:
            pv.byte_array_value = list(v)
        elif self._type_ == T.BOOL_ARRAY:
            pv.bool_array_value = list(v)
        elif self._type_ == T.INTEGER_ARRAY:
            pv.integer_array_value = list(v)
        elif self._type_ == T.DOUBLE_ARRAY:
            pv.double_array_value = list(v)
        elif self._type_ == T.STRING_ARRAY:
            pv.string_array_value = list(v)
        return pv

    def to_parameter_msg(self) -> Any:
        from rcl_interfaces.msg import Parameter as ParameterMsg

        return ParameterMsg(name=self._name, value=self.get_parameter_value())

    def __repr__(self) -> str:
        return f"<Parameter(name={self._name!r}, type={self._type_.name}, value={self._value!r})>"


def parameter_value_to_python(parameter_value: Any) -> Any:
    """Return the Python value held by an ``rcl_interfaces.msg.ParameterValue``.

    Raises:
        RuntimeError: Unknown type code.
    """
    names = {0: None, 1: "bool_value", 2: "integer_value", 3: "double_value",
             4: "string_value", 5: "byte_array_value", 6: "bool_array_value",
             7: "integer_array_value", 8: "double_array_value", 9: "string_array_value"}
    if parameter_value.type not in names:
        raise RuntimeError(f"unexpected parameter type {parameter_value.type}")
    n = names[parameter_value.type]
    return None if n is None else getattr(parameter_value, n)
