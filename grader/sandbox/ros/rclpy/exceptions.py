"""rclpy's exception classes (names as in ROS 2 Humble)."""

from __future__ import annotations


class RCLError(RuntimeError):
    """An rcl call failed (e.g. ``shutdown`` twice)."""


class NotInitializedException(Exception):
    """rclpy was used before ``rclpy.init()``."""

    def __init__(self, msg: str = "") -> None:
        super().__init__(f"rclpy.init() has not been called {msg}".strip())


class NoTypeSupportImportedException(Exception):
    """The message type has no type support."""


class NameValidationException(Exception):
    """A node, namespace or topic name is invalid."""

    def __init__(self, name_type: str, name: str, error_msg: str, invalid_index: int = 0) -> None:
        super().__init__(
            f"Invalid {name_type}: {error_msg}:\n  '{name}'\n   {' ' * invalid_index}^")


class InvalidNamespaceException(NameValidationException):
    def __init__(self, name: str, error_msg: str, invalid_index: int = 0) -> None:
        super().__init__("namespace", name, error_msg, invalid_index)


class InvalidNodeNameException(NameValidationException):
    def __init__(self, name: str, error_msg: str, invalid_index: int = 0) -> None:
        super().__init__("node name", name, error_msg, invalid_index)


class InvalidTopicNameException(NameValidationException):
    def __init__(self, name: str, error_msg: str, invalid_index: int = 0) -> None:
        super().__init__("topic name", name, error_msg, invalid_index)


class InvalidServiceNameException(NameValidationException):
    def __init__(self, name: str, error_msg: str, invalid_index: int = 0) -> None:
        super().__init__("service name", name, error_msg, invalid_index)


class ParameterException(Exception):
    """Base of the parameter errors."""

    def __init__(self, error_msg: str, parameters: object = None, *args: object) -> None:
        super().__init__(f"{error_msg}: {parameters}", *args)


class ParameterNotDeclaredException(ParameterException):
    def __init__(self, parameters: object, *args: object) -> None:
        super().__init__("Invalid access to undeclared parameter(s)", parameters, *args)


class ParameterAlreadyDeclaredException(ParameterException):
    def __init__(self, parameters: object, *args: object) -> None:
        super().__init__("Parameter(s) already declared", parameters, *args)


class InvalidParameterException(ParameterException):
    def __init__(self, parameter: object, *args: object) -> None:
        super().__init__("Invalid parameter name", parameter, *args)


class InvalidParameterTypeException(ParameterException):
    def __init__(self, desired_parameter: object, expected_type: object, *args: object) -> None:
        Exception.__init__(
            self, f"Trying to set parameter '{getattr(desired_parameter, 'name', '')}' to "
            f"'{getattr(desired_parameter, 'value', '')}' of type "
            f"'{getattr(getattr(desired_parameter, 'type_', None), 'name', '')}', "
            f"expecting type '{expected_type}'", *args)


class InvalidParameterValueException(ParameterException):
    def __init__(self, parameter: object, value: object, reason: str, *args: object) -> None:
        Exception.__init__(self, f"Invalid parameter value ({value}) for parameter. Reason: "
                           f"({reason}). Parameter: {parameter}", *args)


class ParameterImmutableException(ParameterException):
    def __init__(self, parameter: object, *args: object) -> None:
        super().__init__("Attempted to modify read-only parameter", parameter, *args)


class ParameterUninitializedException(ParameterException):
    def __init__(self, parameter_name: object, *args: object) -> None:
        Exception.__init__(self, f"The parameter '{parameter_name}' is not initialized", *args)


class NoParameterOverrideProvidedException(ParameterException):
    def __init__(self, parameter_name: object, *args: object) -> None:
        Exception.__init__(
            self, f"parameter '{parameter_name}' cannot be undeclared / statically typed "
            "without an override", *args)


class InvalidQoSProfileException(Exception):
    """A QoS profile is incomplete or contradictory."""

    def __init__(self, *args: object) -> None:
        super().__init__("Invalid QoSProfile", *args)


class ROSInterruptException(Exception):
    """rclpy was shut down while waiting."""
