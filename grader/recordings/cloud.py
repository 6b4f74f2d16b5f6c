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


_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def _where(msg: CloudMessage) -> str:
    return f"frame #{msg.index} (stamp {msg.stamp_ns})"


def _column(
    buf: np.ndarray, msg: CloudMessage, offset: int, dtype: str, last: tuple[int, ...] = ()
) -> np.ndarray:
    """A strided (height, width, *last) view of one field, no copy."""
    shape = (msg.height, msg.width, *last)
    if msg.height * msg.width == 0:
        return np.zeros(shape, dtype=dtype)
    strides = (msg.row_step, msg.point_step, *([np.dtype(dtype).itemsize] * len(last)))
    dt = np.dtype(dtype)
    if dt.kind != "V":
        dt = dt.newbyteorder("<")
    return np.ndarray(shape, dtype=dt, buffer=buf, offset=offset, strides=strides)


def _checked_data(msg: CloudMessage, where: str) -> np.ndarray:
    """The message's bytes as one contiguous uint8 array, once its layout adds up."""
    if msg.is_bigendian:
        raise RecordingError(f"{where}: big-endian clouds are not supported")
    h, w, step, row = msg.height, msg.width, msg.point_step, msg.row_step
    if h < 0 or w < 0 or step < 0 or row < 0:
        raise RecordingError(f"{where}: negative height, width, point_step or row_step")
    data = np.asarray(msg.data)
    if data.dtype != np.uint8 or data.ndim != 1:
        data = np.ascontiguousarray(data).reshape(-1).view(np.uint8)
    if not data.flags.c_contiguous:
        data = np.ascontiguousarray(data)
    if h * w > 0:
        if step == 0:
            raise RecordingError(f"{where}: point_step is 0")
        if row < step * w:
            raise RecordingError(
                f"{where}: row_step {row} is less than point_step {step} x width {w}"
            )
    if data.nbytes != row * h:
        raise RecordingError(
            f"{where}: data holds {data.nbytes} bytes, not row_step {row} x height {h}"
        )
    return data


def _fields_by_name(msg: CloudMessage, where: str) -> dict[str, Field]:
    """The declared fields by name (the first of a repeated name), each checked to fit."""
    step = msg.point_step
    by_name: dict[str, Field] = {}
    for f in msg.fields:
        dtype = _DTYPES.get(f.datatype)
        if dtype is None:
            raise RecordingError(f"{where}: field {f.name!r} has unknown datatype {f.datatype}")
        if f.offset + np.dtype(dtype).itemsize * max(f.count, 1) > step:
            raise RecordingError(
                f"{where}: field {f.name!r} (offset {f.offset}, {dtype} x {f.count}) "
                f"does not fit in point_step {step}"
            )
        by_name.setdefault(f.name, f)
    return by_name


def _xyz_fields(by_name: dict[str, Field], where: str) -> tuple[Field, Field, Field]:
    """The x, y and z fields, each float32 or float64."""
    missing = [c for c in "xyz" if c not in by_name]
    if missing:
        have = ", ".join(by_name) or "none"
        raise RecordingError(f"{where}: no {'/'.join(missing)} field (fields: {have})")
    fx, fy, fz = (by_name[c] for c in "xyz")
    for f in (fx, fy, fz):
        if f.datatype not in (7, 8):
            raise RecordingError(
                f"{where}: field {f.name!r} is {_DTYPES[f.datatype]}, not float32 or float64"
            )
    return fx, fy, fz


def _read_xyz(data: np.ndarray, msg: CloudMessage, xyz_fields: tuple[Field, Field, Field]
              ) -> np.ndarray:
    """The points as float32 (N, 3), in the message's order."""
    fx, fy, fz = xyz_fields
    h, w = msg.height, msg.width
    n = h * w
    if (
        fx.datatype == fy.datatype == fz.datatype == FLOAT32
        and fy.offset == fx.offset + 4
        and fz.offset == fx.offset + 8
    ):
        # The common case (OAK-D): one strided copy of 12 contiguous bytes per point, done as
        # one 12-byte item per point because numpy is slow on an inner axis of length 3.
        xyz = np.empty((n, 3), dtype=np.float32)
        np.copyto(xyz.view("V12").reshape(h, w), _column(data, msg, fx.offset, "V12"))
        return xyz
    xyz = np.empty((h, w, 3), dtype=np.float32)
    for k, f in enumerate((fx, fy, fz)):
        xyz[:, :, k] = _column(data, msg, f.offset, _DTYPES[f.datatype])
    return xyz.reshape(n, 3)


def _read_rgb(data: np.ndarray, msg: CloudMessage, by_name: dict[str, Field],
              packed: Field | None) -> np.ndarray | None:
    """The colours as uint8 (N, 3): from the packed field, else r, g, b uint8 fields, else None."""
    h, w = msg.height, msg.width
    n = h * w
    if packed is not None and packed.datatype in (5, 6, 7):
        # Gather the 4 packed bytes per point first (one strided pass), then split them.
        bgra = np.ascontiguousarray(_column(data, msg, packed.offset, "V4"))
        bgra = bgra.view(np.uint8).reshape(n, 4)
        rgb = np.empty((n, 3), dtype=np.uint8)
        rgb[:, 0], rgb[:, 1], rgb[:, 2] = bgra[:, 2], bgra[:, 1], bgra[:, 0]
        return rgb
    if all(c in by_name and by_name[c].datatype == 2 for c in "rgb"):
        rgb = np.empty((h, w, 3), dtype=np.uint8)
        for k, c in enumerate("rgb"):
            rgb[:, :, k] = _column(data, msg, by_name[c].offset, "u1")
        return rgb.reshape(n, 3)
    return None


def decode_cloud(msg: CloudMessage) -> Cloud:
    """Decode xyz and colour by the fields the message declares.

    Any layout is read through strided views of ``data`` (no per-point Python): x, y, z as
    float32 or float64 at any offsets; colour from a packed ``rgb``/``rgba`` field (float32 or
    uint32 holding B, G, R at offset +0, +1, +2) or from ``r``, ``g``, ``b`` uint8 fields; other
    single-valued numeric fields go to ``Cloud.extra``. Organized order and NaNs are kept.

    Args:
        msg: The message.

    Returns:
        The cloud (``xyz`` float32 (N, 3), ``rgb`` uint8 (N, 3) or None, N = height * width).

    Raises:
        RecordingError: Big-endian, missing x/y/z, fields past ``point_step``, or a data
            length that disagrees with ``row_step * height``; the message names the frame.
    """
    where = _where(msg)
    data = _checked_data(msg, where)
    h, w = msg.height, msg.width
    by_name = _fields_by_name(msg, where)
    n = h * w
    xyz = _read_xyz(data, msg, _xyz_fields(by_name, where))
    packed = by_name.get("rgb") or by_name.get("rgba")
    rgb = _read_rgb(data, msg, by_name, packed)
    used = {"x", "y", "z", "rgb", "rgba"} | ({"r", "g", "b"} if packed is None else set())
    extra = {
        name: _column(data, msg, f.offset, _DTYPES[f.datatype]).reshape(n).copy()
        for name, f in by_name.items()
        if name not in used and f.count == 1
    }
    return Cloud(
        xyz=xyz,
        rgb=rgb,
        height=h,
        width=w,
        stamp_ns=msg.stamp_ns,
        frame_id=msg.frame_id,
        extra=extra,
    )
