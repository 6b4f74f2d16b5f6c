"""sensor_msgs_py.point_cloud2 as ROS 2 Humble has it (NumPy structured arrays), or Jazzy under ROS_DISTRO=jazzy."""

from __future__ import annotations

import array
import os
import sys
from collections import namedtuple
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np
from numpy.lib.recfunctions import structured_to_unstructured, unstructured_to_structured
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

try:
    from _ros_msg import timed
except ImportError:  # on real rclpy (engine rclpy) the stand-in's messages are not loaded
    def timed(kind: str):  # noqa: ANN201 - the stand-in's decorator, here timing nothing
        """No timing: real rclpy's messages and helpers are not the stand-in's to time."""
        return lambda fn: fn

_DATATYPES = {}
_DATATYPES[PointField.INT8] = np.dtype(np.int8)
_DATATYPES[PointField.UINT8] = np.dtype(np.uint8)
_DATATYPES[PointField.INT16] = np.dtype(np.int16)
_DATATYPES[PointField.UINT16] = np.dtype(np.uint16)
_DATATYPES[PointField.INT32] = np.dtype(np.int32)
_DATATYPES[PointField.UINT32] = np.dtype(np.uint32)
_DATATYPES[PointField.FLOAT32] = np.dtype(np.float32)
_DATATYPES[PointField.FLOAT64] = np.dtype(np.float64)

DUMMY_FIELD_PREFIX = "unnamed_field"


@timed("point_cloud2")
def read_points(
        cloud: PointCloud2,
        field_names: list[str] | None = None,
        skip_nans: bool = False,
        uvs: Iterable | None = None,
        reshape_organized_cloud: bool = False) -> np.ndarray:
    """Read points from a PointCloud2 as a numpy structured array (a view on ``cloud.data``).

    Args:
        cloud: The cloud.
        field_names: Fields to keep (all by default).
        skip_nans: Drop points with a NaN in any kept field (unless ``cloud.is_dense``).
        uvs: Point indices to keep.
        reshape_organized_cloud: Return shape (width, height) for organized clouds, as Humble.

    Returns:
        The structured array.

    Raises:
        AssertionError: Not a PointCloud2, or a requested field is missing.
    """
    assert isinstance(cloud, PointCloud2), "Cloud is not a sensor_msgs.msg.PointCloud2"
    points = np.ndarray(
        shape=(cloud.width * cloud.height, ),
        dtype=dtype_from_fields(cloud.fields, point_step=cloud.point_step),
        buffer=cloud.data)
    if field_names is not None:
        assert all(field_name in points.dtype.names for field_name in field_names), \
            "Requests field is not in the fields of the PointCloud!"
        points = points[list(field_names)]
    if bool(sys.byteorder != "little") != bool(cloud.is_bigendian):
        points = points.byteswap(inplace=True)
    if skip_nans and not cloud.is_dense:
        not_nan_mask = np.ones(len(points), dtype=bool)
        for field_name in points.dtype.names:
            not_nan_mask = np.logical_and(not_nan_mask, ~np.isnan(points[field_name]))
        points = points[not_nan_mask]
    if uvs is not None:
        if not isinstance(uvs, np.ndarray):
            uvs = np.fromiter(uvs, int)
        points = points[uvs]
    if reshape_organized_cloud and cloud.height > 1:
        points = points.reshape(cloud.width, cloud.height)
    return points


@timed("point_cloud2")
def read_points_numpy(
        cloud: PointCloud2,
        field_names: list[str] | None = None,
        skip_nans: bool = False,
        uvs: Iterable | None = None,
        reshape_organized_cloud: bool = False) -> np.ndarray:
    """Like :func:`read_points` but an unstructured (N, fields) array; all fields one dtype.

    Raises:
        AssertionError: The selected fields have different datatypes.
    """
    assert all(cloud.fields[0].datatype == field.datatype for field in cloud.fields[1:]
               if field_names is None or field.name in field_names), \
        "All fields need to have the same datatype. Use `read_points()` otherwise."
    structured_numpy_array = read_points(
        cloud, field_names, skip_nans, uvs, reshape_organized_cloud)
    return structured_to_unstructured(structured_numpy_array)


@timed("point_cloud2")
def read_points_list(
        cloud: PointCloud2,
        field_names: list[str] | None = None,
        skip_nans: bool = False,
        uvs: Iterable | None = None) -> list[NamedTuple]:
    """Read points as a list of namedtuples ``Point`` (slow on big clouds, as in ROS)."""
    assert isinstance(cloud, PointCloud2), "Cloud is not a sensor_msgs.msg.PointCloud2"
    if field_names is None:
        field_names = [f.name for f in cloud.fields]
    Point = namedtuple("Point", field_names)  # noqa: PYI024
    return [Point._make(p) for p in read_points(cloud, field_names, skip_nans, uvs)]


def dtype_from_fields(fields: Iterable[PointField],
                      point_step: int | None = None) -> np.dtype:
    """Convert PointFields to a numpy dtype (``count > 1`` gives ``name_0 .. name_{n-1}``).

    Raises:
        AssertionError: A field has count 0, or names repeat.
    """
    field_names = []
    field_offsets = []
    field_datatypes = []
    for i, field in enumerate(fields):
        datatype = _DATATYPES[field.datatype]
        name = f"{DUMMY_FIELD_PREFIX}_{i}" if field.name == "" else field.name
        assert field.count > 0, "Can't process fields with count = 0."
        for a in range(field.count):
            subfield_name = f"{name}_{a}" if field.count > 1 else name
            assert subfield_name not in field_names, "Duplicate field names are not allowed!"
            field_names.append(subfield_name)
            field_offsets.append(field.offset + a * datatype.itemsize)
            field_datatypes.append(datatype.str)
    dtype_dict = {"names": field_names, "formats": field_datatypes, "offsets": field_offsets}
    if point_step is not None:
        dtype_dict["itemsize"] = point_step
    return np.dtype(dtype_dict)


def _create_cloud(header: Header, fields: Iterable[PointField], points: Iterable,
                  point_step: int | None = None) -> PointCloud2:
    """Create a PointCloud2 from a structured or unstructured array or a list of tuples.

    ``point_step`` (Jazzy's argument; Humble's create_cloud has none) pads each point to that
    many bytes.

    Raises:
        AssertionError: The array's dtype disagrees with ``fields``, or it has more than 2 dims.
    """
    dtype = dtype_from_fields(fields, point_step)
    if isinstance(points, np.ndarray):
        if points.dtype.names is None:
            assert all(fields[0].datatype == field.datatype for field in fields[1:]), \
                "All fields need to have the same datatype. Pass a structured NumPy array " \
                "with multiple dtypes otherwise."
            points = unstructured_to_structured(points, dtype=dtype)
        else:
            assert points.dtype == dtype, \
                "PointFields and structured NumPy array dtype do not match for all fields! " \
                "Check their field order, names and types."
    else:
        points = np.array(list(map(tuple, points)), dtype=dtype)
    assert len(points.shape) <= 2, \
        "Too many dimensions for organized cloud! " \
        "Points can only be organized in max. two dimensional space"
    height = 1
    width = points.shape[0]
    if len(points.shape) == 2:
        height = points.shape[1]  # Humble's own (width, height) order
    memory_view = memoryview(np.ascontiguousarray(points))
    casted = memory_view.cast("B")
    array_array = array.array("B")
    array_array.frombytes(casted)
    cloud = PointCloud2(
        header=header,
        height=height,
        width=width,
        is_dense=False,
        is_bigendian=sys.byteorder != "little",
        fields=fields,
        point_step=points.dtype.itemsize,
        row_step=(points.dtype.itemsize * width))
    cloud.data = array_array
    return cloud


if os.environ.get("ROS_DISTRO", "humble") == "jazzy":
    @timed("point_cloud2")
    def create_cloud(header: Header, fields: Iterable[PointField], points: Iterable,
                     point_step: int | None = None) -> PointCloud2:
        """Create a PointCloud2 (Jazzy's signature: ``point_step`` pads each point).

        Raises:
            AssertionError: The array's dtype disagrees with ``fields``, or it has more than
                2 dims.
        """
        return _create_cloud(header, fields, points, point_step)
else:
    @timed("point_cloud2")
    def create_cloud(header: Header, fields: Iterable[PointField], points: Iterable) -> PointCloud2:
        """Create a PointCloud2 (Humble's signature: no ``point_step``; passing one raises
        ``TypeError`` as Humble does).

        Raises:
            AssertionError: The array's dtype disagrees with ``fields``, or it has more than
                2 dims.
        """
        return _create_cloud(header, fields, points)


@timed("point_cloud2")
def create_cloud_xyz32(header: Header, points: Iterable) -> PointCloud2:
    """Create an x, y, z float32 cloud."""
    fields = [PointField(name="x", offset=0, datatype=PointField.FLOAT32, count=1),
              PointField(name="y", offset=4, datatype=PointField.FLOAT32, count=1),
              PointField(name="z", offset=8, datatype=PointField.FLOAT32, count=1)]
    return create_cloud(header, fields, points)
