"""Runtime of the generated ROS 2 message classes: the stand-in for rosidl_generator_py.

Fields behave like Humble's generated Python messages: ``__slots__`` (no new attributes),
type-checked setters with rosidl's assertion texts (an ``int`` or ``numpy.float32`` in a
``float64`` field raises ``AssertionError`` as it does under rclpy), numeric ``T[]`` stored as
``array.array``, numeric ``T[N]`` as ``numpy.ndarray``, other sequences stored as given.

The driver (not students) may hand a uint8[] field a buffer without a copy through
:meth:`Message._adopt_buffer`; see its docstring.

The distro is ``ROS_DISTRO`` (the rubric's ``ros`` key): under ``jazzy`` the setters skip
their checks unless ``ROS_PYTHON_CHECK_FIELDS=1``, as Jazzy's generated code does. Sequence
setters, ``publish`` and the ``point_cloud2`` helpers add their own run time to
:data:`SECONDS`; the elements Humble's setters would check one by one in Python are checked
here at C speed and counted in :data:`CHECKED` instead of re-enacted (the parent charges them
at the rubric's rate). The driver reads and clears both after every callback.
"""

from __future__ import annotations

import array
import functools
import math
import os
import time
from collections import UserList, UserString
from collections.abc import Callable, Sequence, Set
from operator import attrgetter
from typing import Any

# ROS type -> (python check name, array typecode, numpy dtype name, rosidl type name)
_INT_RANGE = {
    "int8": (-128, 127), "uint8": (0, 255), "char": (0, 255),
    "int16": (-32768, 32767), "uint16": (0, 65535),
    "int32": (-2147483648, 2147483647), "uint32": (0, 4294967295),
    "int64": (-9223372036854775808, 9223372036854775807), "uint64": (0, 18446744073709551615),
}
_FLOAT_MAX = {"float32": 3.402823466e38, "float64": 1.7976931348623157e308}
_TYPECODE = {
    "float32": "f", "float64": "d", "int8": "b", "uint8": "B", "char": "B", "int16": "h",
    "uint16": "H", "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q",
}
_IDL_NAME = {"float64": "double", "float32": "float", "bool": "boolean", "byte": "octet",
             "char": "uint8"}

DISTRO = os.environ.get("ROS_DISTRO", "humble")
# Humble asserts in every setter; Jazzy's setters check only when ROS_PYTHON_CHECK_FIELDS is 1.
_CHECK = __debug__ and (DISTRO != "jazzy" or os.environ.get("ROS_PYTHON_CHECK_FIELDS") == "1")

# Seconds spent in message setters ("setters"), Publisher.publish ("publish") and the
# sensor_msgs_py.point_cloud2 helpers ("point_cloud2") since the driver last cleared it.
SECONDS: dict[str, float] = {}
# Elements the setters checked that Humble's generated code checks one Python step at a time
# (``all(isinstance(v, int) for v in value)`` and its range loop: millions for a bytes cloud),
# by SECONDS kind, since the driver last cleared it. They are checked the fast way and counted,
# not re-enacted: the parent charges the count at the rubric's nominal rate, so this cost does
# not ride on the machine's clock (pure-Python time moves 17-28% between grades).
CHECKED: dict[str, int] = {}
_depth = [0]  # nested timed calls (create_cloud setting data) count once, to the outer one


def timed(kind: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorate a function so its run time is added to ``SECONDS[kind]`` (outermost call only).

    Args:
        kind: The :data:`SECONDS` key.

    Returns:
        The decorator.
    """
    def deco(fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if _depth[0]:
                return fn(*args, **kwargs)
            _depth[0] = 1
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                SECONDS[kind] = SECONDS.get(kind, 0.0) + time.perf_counter() - t0
                _depth[0] = 0
        return wrapper
    return deco


def _is_seq(value: Any) -> bool:
    return (isinstance(value, (Sequence, Set, UserList))
            and not isinstance(value, (str, UserString)))


def _scalar_check(name: str, typ: str, bound: int = 0) -> tuple[Callable[[Any], bool], str]:
    """Return a predicate for one element of type ``typ`` and rosidl's failure text.

    For numbers the text is that of a sequence element ("of type 'int' and each unsigned
    integer in [0, 255]"); a scalar field checks type and range apart (``_scalar_checks``).
    """
    if typ == "bool":
        return (lambda v: isinstance(v, bool)), f"The '{name}' field must be of type 'bool'"
    if typ == "byte":
        return ((lambda v: isinstance(v, bytes) and len(v) == 1),
                f"The '{name}' field must be of type 'bytes' or 'ByteString' with length 1")
    if typ == "string":
        if bound:
            return ((lambda v: isinstance(v, str) and len(v) <= bound),
                    f"The '{name}' field must be string with length not greater than {bound}")
        return (lambda v: isinstance(v, str)), f"The '{name}' field must be of type 'str'"
    (is_type, type_text), (in_range, range_text) = _scalar_checks(name, typ)
    each = range_text.split(" must be ", 1)[1].split(" ", 1)[1]  # without the article
    return ((lambda v: is_type(v) and in_range(v)),
            f"{type_text} and each {each}")


def _scalar_checks(name: str, typ: str) -> list[tuple[Callable[[Any], bool], str]]:
    """A numeric field's two assertions, in rosidl's order: its type, then its range."""
    if typ in _FLOAT_MAX:
        mx = _FLOAT_MAX[typ]
        kind = "a double" if typ == "float64" else "a float"
        return [(lambda v: isinstance(v, float), f"The '{name}' field must be of type 'float'"),
                (lambda v: not (v < -mx or v > mx) or math.isinf(v),
                 f"The '{name}' field must be {kind} in [{-mx}, {mx}]")]
    lo, hi = _INT_RANGE[typ]
    kind = "an unsigned integer" if lo == 0 else "an integer"
    return [(lambda v: isinstance(v, int), f"The '{name}' field must be of type 'int'"),
            (lambda v: lo <= v <= hi, f"The '{name}' field must be {kind} in [{lo}, {hi}]")]


def _fast_check(elem: Any) -> Callable[[Any], bool]:
    """Return a test that says, at C speed, when every element of a sequence passes rosidl's
    check for ``elem`` (a base type name or a message class).

    False means "not shown here", never "fails": the caller then runs the element check itself,
    so every failure (and every odd type: int or str subclasses, mixed types) keeps Humble's
    exact semantics and text.

    Args:
        elem: The element type (a sequence's strings are unbounded in the stand-in's types).

    Returns:
        The test, taking the sequence.
    """
    if not isinstance(elem, str):
        return lambda value: all(issubclass(t, elem) for t in set(map(type, value)))
    if elem in _INT_RANGE:
        lo, hi = _INT_RANGE[elem]

        def ints(value: Any) -> bool:
            if isinstance(value, memoryview) and (value.format != "B" or value.ndim != 1):
                return False
            if not isinstance(value, (bytes, bytearray, memoryview)):
                if not set(map(type, value)) <= {int, bool}:
                    return False
            elif lo <= 0 and hi >= 255:
                return True  # every byte is an int in [0, 255]
            return not value or (lo <= min(value) and max(value) <= hi)

        return ints
    if elem in _FLOAT_MAX:
        mx = _FLOAT_MAX[elem]

        def floats(value: Any) -> bool:
            if not set(map(type, value)) <= {float}:
                return False
            import numpy

            a = numpy.fromiter(value, dtype=numpy.float64, count=len(value))
            # rosidl's range test lets NaN and the infinities through
            return not bool(((numpy.abs(a) > mx) & ~numpy.isinf(a)).any())

        return floats
    one = {"bool": bool, "string": str, "byte": bytes}[elem]

    def others(value: Any) -> bool:
        if not set(map(type, value)) <= {one}:
            return False
        return elem != "byte" or set(map(len, value)) <= {1}

    return others


def _checked(value: Any, fast: Callable[[Any], bool], ok: Callable[[Any], bool]) -> bool:
    """Whether every element of ``value`` passes ``ok``, shown by ``fast`` when it can (the
    elements are then counted in :data:`CHECKED`, to be charged at the rubric's rate) and
    otherwise by ``ok`` on each, as Humble does (and timed, as it runs)."""
    if fast(value):
        CHECKED["setters"] = CHECKED.get("setters", 0) + len(value)
        return True
    return all(ok(v) for v in value)


class _Field(property):
    """A message field: a property over the slot ``_name`` that carries its ROS type."""

    kind: str  # "base", "msg", "seq", "array"
    ros_type: str
    elem: Any  # base type name, or the nested message class
    size: int  # array length or sequence bound (0 = unbounded)
    default: Callable[[], Any]

    def idl(self) -> str:
        if isinstance(self.elem, str):
            e = _IDL_NAME.get(self.elem, self.elem)
            if self.elem == "string" and self.size and self.kind == "base":
                return f"string<{self.size}>"
        else:
            pkg, _, name = self.elem._TYPE_NAME.split("/")
            e = f"{pkg}/{name}"
        if self.kind in ("base", "msg"):
            return e
        if self.kind == "array":
            return f"{e}[{self.size}]"
        return f"sequence<{e}, {self.size}>" if self.size else f"sequence<{e}>"


def _make(name: str, kind: str, elem: Any, size: int, fset: Callable, default: Callable) -> _Field:
    f = _Field(attrgetter("_" + name), fset, None, f"Message field '{name}'.")
    f.name, f.kind, f.elem, f.size, f.default = name, kind, elem, size, default
    return f


def base(name: str, typ: str, bound: int = 0, default: Any = None) -> _Field:
    """A scalar field (bool, byte, char, intN, uintN, floatN, string)."""
    checks = (_scalar_checks(name, typ) if typ in _FLOAT_MAX or typ in _INT_RANGE
              else [_scalar_check(name, typ, bound)])
    priv = "_" + name

    def fset(self: Any, value: Any) -> None:
        if _CHECK:
            for ok, text in checks:
                if not ok(value):
                    raise AssertionError(text)
        setattr(self, priv, value)

    if default is None:
        default = {"bool": False, "byte": b"\x00", "string": ""}.get(
            typ, 0.0 if typ in _FLOAT_MAX else 0)
    dv = default
    return _make(name, "base", typ, bound, fset, lambda: dv)


def msg(name: str, cls: type) -> _Field:
    """A nested message field."""
    priv = "_" + name
    text = f"The '{name}' field must be a sub message of type '{cls.__name__}'"

    def fset(self: Any, value: Any) -> None:
        if _CHECK and not isinstance(value, cls):
            raise AssertionError(text)
        setattr(self, priv, value)

    return _make(name, "msg", cls, 0, fset, cls)


def seq(name: str, elem: Any, bound: int = 0) -> _Field:
    """A ``T[]`` or ``T[<=N]`` field; numeric ones are stored as ``array.array``."""
    priv = "_" + name
    if isinstance(elem, str):
        ok, text = _scalar_check(name, elem)
        what = text.split(" must be ", 1)[1]
    else:
        cls = elem
        ok = lambda v: isinstance(v, cls)  # noqa: E731
        what = f"of type '{cls.__name__}'"
    lim = f" with length <= {bound}" if bound else ""
    text = f"The '{name}' field must be a set or sequence{lim} and each value {what}"
    tc = _TYPECODE.get(elem) if isinstance(elem, str) else None
    fast = _fast_check(elem)

    @timed("setters")
    def fset(self: Any, value: Any) -> None:
        if tc is not None and isinstance(value, array.array):
            if value.typecode != tc:
                raise AssertionError(f"The '{name}' array.array() must have the type code of '{tc}'")
            if bound and len(value) > bound:
                raise AssertionError(text)
            setattr(self, priv, value)
            return
        # Humble checks every element in Python even for bytes (seconds for a full-size
        # cloud): that cost is the student's under ROS, so it is counted and charged at the
        # rubric's rate (CHECKED), not re-enacted on this machine's clock.
        if _CHECK and not (_is_seq(value) and (not bound or len(value) <= bound)
                              and _checked(value, fast, ok)):
            raise AssertionError(text)
        if tc is None:
            setattr(self, priv, value)
        elif tc == "B" and isinstance(value, (bytes, bytearray, memoryview)):
            a = array.array("B")
            a.frombytes(value)
            setattr(self, priv, a)
        else:
            setattr(self, priv, array.array(tc, value))

    default = (lambda: array.array(tc)) if tc else list
    return _make(name, "seq", elem, bound, fset, default)


def fixed(name: str, elem: Any, size: int) -> _Field:
    """A ``T[N]`` field; numeric ones are stored as ``numpy.ndarray`` like rclpy does."""
    priv = "_" + name
    if isinstance(elem, str):
        ok, text = _scalar_check(name, elem)
        what = text.split(" must be ", 1)[1]
    else:
        cls = elem
        ok = lambda v: isinstance(v, cls)  # noqa: E731
        what = f"of type '{cls.__name__}'"
    text = f"The '{name}' field must be a set or sequence with length {size} and each value {what}"
    dtype = _np_dtype(elem) if isinstance(elem, str) and elem in _TYPECODE else None
    fast = _fast_check(elem)

    @timed("setters")
    def fset(self: Any, value: Any) -> None:
        if dtype is not None:
            import numpy

            if isinstance(value, numpy.ndarray):
                if value.dtype != dtype:
                    raise AssertionError(
                        f"The '{name}' numpy.ndarray() must have the dtype of 'numpy.{dtype}'")
                if value.size != size:
                    raise AssertionError(f"The '{name}' numpy.ndarray() must have a size of {size}")
                setattr(self, priv, value)
                return
        if _CHECK and not (_is_seq(value) and len(value) == size
                           and _checked(value, fast, ok)):
            raise AssertionError(text)
        if dtype is not None:
            import numpy

            value = numpy.array(value, dtype=dtype)
        setattr(self, priv, value)

    if dtype is not None:
        def default() -> Any:
            import numpy

            return numpy.zeros(size, dtype=dtype)
    elif isinstance(elem, str):
        dv = base(name, elem).default()

        def default() -> Any:
            return [dv] * size
    else:
        def default() -> Any:
            return [elem() for _ in range(size)]
    return _make(name, "array", elem, size, fset, default)


def _np_dtype(elem: str) -> str:
    return {"float32": "float32", "float64": "float64", "char": "uint8"}.get(elem, elem)


class Message:
    """Base of every generated message class.

    Class attributes set by :meth:`__init_subclass__`: ``_FIELDS`` (the fields in order) and
    ``_fields_and_field_types`` (rosidl's type strings). ``_TYPE_NAME`` is the ROS type name,
    e.g. ``"sensor_msgs/msg/PointCloud2"`` (not ``_type``: that is Marker.type's slot).
    """

    __slots__ = ()
    _TYPE_NAME = ""
    _FIELDS: tuple[_Field, ...] = ()
    _fields_and_field_types: dict[str, str] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        fields = tuple(v for v in cls.__dict__.values() if isinstance(v, _Field))
        cls._FIELDS = fields
        cls._FIELD_NAMES = frozenset(f.name for f in fields)
        cls._fields_and_field_types = {f.name: f.idl() for f in fields}

    def __init__(self, **kwargs: Any) -> None:
        if kwargs:
            bad = [k for k in kwargs if k not in self._FIELD_NAMES]
            if bad:
                raise AssertionError(
                    "Invalid arguments passed to constructor: " + ", ".join(sorted(bad)))
            for f in self._FIELDS:
                if f.name in kwargs:
                    setattr(self, f.name, kwargs[f.name])
                else:
                    setattr(self, "_" + f.name, f.default())
        else:
            for f in self._FIELDS:
                setattr(self, "_" + f.name, f.default())

    @classmethod
    def get_fields_and_field_types(cls) -> dict[str, str]:
        """Return ``{field name: rosidl type string}`` like rclpy messages do."""
        return dict(cls._fields_and_field_types)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, self.__class__):
            return False
        for f in self._FIELDS:
            a, b = getattr(self, "_" + f.name), getattr(other, "_" + f.name)
            if f.kind == "array" and hasattr(a, "dtype"):
                import numpy

                if not numpy.array_equal(a, b):
                    return False
            elif f.kind == "seq" and not (isinstance(a, array.array) and isinstance(b, array.array)) \
                    and f.elem == "uint8":
                # an adopted buffer (bytes, ndarray) compares by content, as array.array does
                if memoryview(a).cast("B") != memoryview(b).cast("B"):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]  # rclpy messages are unhashable too

    def __repr__(self) -> str:
        mod = self.__class__.__module__.split(".")
        if mod[-1].startswith("_"):
            mod.pop()
        args = []
        for f in self._FIELDS:
            v = getattr(self, "_" + f.name)
            s = repr(v)
            if f.kind == "seq" and isinstance(v, array.array):
                s = "[]" if len(v) == 0 else s[len("array('X', "):-1]
            args.append(f"{f.name}={s}")
        return "{}.{}({})".format(".".join(mod), self.__class__.__name__, ", ".join(args))

    def _adopt_buffer(self, name: str, buf: Any) -> None:
        """Store ``buf`` in the uint8[] field ``name`` as it is, without a copy (driver only).

        ``buf`` may be ``bytes``, ``bytearray``, ``memoryview``, a 1-D contiguous uint8
        ``numpy.ndarray`` or an ``array.array('B')``. For rclpy's exact behaviour pass an
        ``array.array('B')`` (``rclpy._harness.load_uint8`` reads a ``.npy`` into one without an
        extra copy): ``np.frombuffer(msg.data)`` is then writable and ``msg.data[i]`` is an int,
        as under rclpy. A ``bytes`` object makes ``np.frombuffer`` read-only (students who
        write into it would crash here but not under ROS); a numpy array makes
        ``msg.data[i]`` a ``numpy.uint8``.

        Raises:
            AttributeError: ``name`` is not a uint8[] field of this message.
            TypeError: ``buf`` is not a 1-D contiguous byte buffer.
        """
        f = type(self).__dict__.get(name) or next(
            (x for x in self._FIELDS if x.name == name), None)
        if not isinstance(f, _Field) or f.kind != "seq" or f.elem != "uint8":
            raise AttributeError(f"{type(self).__name__}.{name} is not a uint8[] field")
        mv = memoryview(buf)
        if mv.itemsize != 1 or mv.ndim != 1 or not mv.c_contiguous:
            raise TypeError("_adopt_buffer needs a 1-D contiguous byte buffer")
        setattr(self, "_" + name, buf)

    def _snapshot(self) -> Message:
        """Copy the message as a subscriber would receive it (what ``publish`` records).

        Raises:
            TypeError: A sequence holds an element of the wrong type (rclpy fails to
                convert such a message when publishing it).
        """
        new = self.__class__.__new__(self.__class__)
        for f in self._FIELDS:
            v = getattr(self, "_" + f.name)
            if f.kind == "msg":
                v = v._snapshot()
            elif f.kind in ("seq", "array"):
                if not isinstance(f.elem, str):
                    bad = next((x for x in v if not isinstance(x, f.elem)), None)
                    if bad is not None or (f.kind == "array" and len(v) != f.size):
                        raise TypeError(
                            f"cannot publish {type(self).__name__}.{f.name}: expected "
                            f"{f.elem.__name__} elements, found {type(bad).__name__}")
                    v = [x._snapshot() for x in v]
                elif isinstance(v, array.array):
                    v = v[:]
                elif f.kind == "seq" and f.elem == "uint8" and not isinstance(v, bytes):
                    a = array.array("B")
                    a.frombytes(memoryview(v).cast("B"))
                    v = a
                elif hasattr(v, "copy") and hasattr(v, "dtype"):
                    v = v.copy()
                elif not isinstance(v, bytes):
                    v = list(v)
            setattr(new, "_" + f.name, v)
        return new
