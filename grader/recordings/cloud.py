"""PointCloud2 field decoding (by declared name, offset and datatype) and encoding."""

from __future__ import annotations

import numpy as np

from grader.recordings import RecordingError
from grader.recordings.model import FLOAT32, Cloud, CloudMessage, Field

OAKD_FIELDS = [
    Field("x", 0, FLOAT32),
    Field("y", 4, FLOAT32),
    Field("z", 8, FLOAT32),
    Field("rgb", 16, FLOAT32),
]


def encode_cloud(
    xyz: np.ndarray,
    rgb: np.ndarray | None,
    *,
    height: int = 1,
    width: int | None = None,
    stamp_ns: int = 0,
    frame_id: str = "",
    fields: list[Field] | None = None,
    point_step: int = 32,
    is_dense: bool | None = None,
    index: int = 0,
) -> CloudMessage:
    """Pack points into a little-endian :class:`CloudMessage`.

    The default layout is the OAK-D's (x@0, y@4, z@8 float32, packed rgb@16, point_step 32);
    ``fields`` and ``point_step`` give any other. A field named ``rgb`` or ``rgba`` gets the
    bytes B, G, R, A at its offset (alpha 0 for ``rgb``, as depth_image_proc leaves it, and 255
    for ``rgba``); other fields are written as zero.

    Args:
        xyz: (N, 3) coordinates; NaN rows are kept as they are.
        rgb: (N, 3) uint8 colours (R, G, B), or None for an xyz-only cloud.
        height: Rows (1 for an unorganized cloud).
        width: Columns; defaults to N // height.
        stamp_ns: ``header.stamp`` in nanoseconds.
        frame_id: ``header.frame_id``.
        fields: The field list; defaults to the OAK-D's.
        point_step: Bytes per point.
        is_dense: Defaults to "no NaN in xyz".
        index: Position of the message on its topic.

    Returns:
        The message.
    """
    xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    n = len(xyz)
    width = n // max(height, 1) if width is None else width
    if width * height != n:
        raise RecordingError(f"encode_cloud: {n} points do not fill {height}x{width}")
    fields = list(OAKD_FIELDS if fields is None else fields)
    buf = np.zeros((n, point_step), dtype=np.uint8)
    for f in fields:
        if f.name in ("x", "y", "z"):
            col = "xyz".index(f.name)
            buf[:, f.offset : f.offset + 4] = xyz[:, col : col + 1].view(np.uint8).reshape(n, 4)
        elif f.name in ("rgb", "rgba") and rgb is not None:
            c = np.asarray(rgb, dtype=np.uint8).reshape(n, 3)
            buf[:, f.offset + 0] = c[:, 2]
            buf[:, f.offset + 1] = c[:, 1]
            buf[:, f.offset + 2] = c[:, 0]
            buf[:, f.offset + 3] = 255 if f.name == "rgba" else 0
    if is_dense is None:
        is_dense = bool(np.isfinite(xyz).all())
    return CloudMessage(
        stamp_ns=int(stamp_ns),
        frame_id=frame_id,
        height=int(height),
        width=int(width),
        fields=fields,
        is_bigendian=False,
        point_step=int(point_step),
        row_step=int(point_step * width),
        data=buf.reshape(-1),
        is_dense=bool(is_dense),
        index=index,
    )


def decode_cloud(msg: CloudMessage) -> Cloud:
    """Decode xyz and colour by the fields the message declares.

    Raises:
        RecordingError: Big-endian, missing x/y/z, fields past ``point_step``, or a data
            length that disagrees with ``row_step * height``; the message names the frame.
    """
    raise NotImplementedError  # owned by the recordings-io work
