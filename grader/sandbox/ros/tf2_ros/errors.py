"""tf2 exception classes."""

from __future__ import annotations


class TransformException(Exception):
    """Base of tf2's lookup errors."""


class LookupException(TransformException):
    pass


class ConnectivityException(TransformException):
    pass


class ExtrapolationException(TransformException):
    pass


class InvalidArgumentException(TransformException):
    pass


class TimeoutException(TransformException):
    pass
