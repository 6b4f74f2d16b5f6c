"""Plain data types shared by the readers, the writer, the generator and the checks."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# sensor_msgs/PointField datatype constants.
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)

DEFAULT_TOPIC = "/oakd/points"
OAKD_FRAME = "oakd_rgb_camera_optical_frame"


@dataclass(frozen=True)
class Field:
    """One ``sensor_msgs/PointField``."""

    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass
class CloudMessage:
    """A ``sensor_msgs/PointCloud2`` as stored in a bag, independent of any ROS type system.

    ``data`` is a 1-D ``uint8`` array (a view into the decompressed chunk where possible).
    """

    stamp_ns: int
    frame_id: str
    height: int
    width: int
    fields: list[Field]
    is_bigendian: bool
    point_step: int
    row_step: int
    data: np.ndarray
    is_dense: bool
    index: int = 0  # position of this message on its topic, from 0

    @property
    def nbytes(self) -> int:
        return int(self.data.nbytes)


@dataclass
class Cloud:
    """A decoded cloud: one row per point of the message, NaNs kept (organized order).

    ``xyz`` is float32 (N, 3); ``rgb`` is uint8 (N, 3) in R, G, B order, or None when the
    message has no colour field. N == height * width.
    """

    xyz: np.ndarray
    rgb: np.ndarray | None
    height: int
    width: int
    stamp_ns: int = 0
    frame_id: str = ""
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def finite(self) -> np.ndarray:
        """Boolean mask of points whose x, y and z are all finite."""
        from grader.recordings.pointindex import finite_rows

        return finite_rows(self.xyz)
