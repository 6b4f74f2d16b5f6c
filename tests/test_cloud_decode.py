"""decode_cloud on the OAK-D layout, odd layouts, and malformed messages."""

from __future__ import annotations

import dataclasses
import struct

import numpy as np
import pytest

from grader.recordings import RecordingError
from grader.recordings.cloud import OAKD_FIELDS, decode_cloud, encode_cloud
from grader.recordings.model import FLOAT32, FLOAT64, UINT8, UINT16, UINT32, CloudMessage, Field

RNG = np.random.default_rng(11)


def points(n: int) -> tuple[np.ndarray, np.ndarray]:
    xyz = RNG.normal(size=(n, 3)).astype(np.float32)
    xyz[RNG.random(n) < 0.3] = np.nan
    return xyz, RNG.integers(0, 256, size=(n, 3), dtype=np.uint8)


def hand_packed(xyz: np.ndarray, rgb: np.ndarray) -> bytes:
    """The OAK-D layout packed point by point with struct, independent of encode_cloud."""
    out = bytearray()
    for (x, y, z), (r, g, b) in zip(xyz.tolist(), rgb.tolist(), strict=True):
        out += struct.pack("<fff4xBBBx12x", x, y, z, b, g, r)
    return bytes(out)


def test_oakd_layout_against_hand_packed_bytes():
    xyz, rgb = points(4 * 5)
    raw = hand_packed(xyz, rgb)
    msg = CloudMessage(
        stamp_ns=5,
        frame_id="oakd",
        height=4,
        width=5,
        fields=list(OAKD_FIELDS),
        is_bigendian=False,
        point_step=32,
        row_step=160,
        data=np.frombuffer(raw, np.uint8),
        is_dense=False,
    )
    cloud = decode_cloud(msg)
    assert cloud.xyz.dtype == np.float32 and cloud.xyz.shape == (20, 3)
    assert cloud.xyz.flags.c_contiguous
    assert np.array_equal(cloud.xyz, xyz, equal_nan=True)
    assert cloud.rgb.dtype == np.uint8 and cloud.rgb.shape == (20, 3)
    assert np.array_equal(cloud.rgb, rgb)
    assert (cloud.height, cloud.width, cloud.stamp_ns, cloud.frame_id) == (4, 5, 5, "oakd")
    assert cloud.finite().sum() == np.isfinite(xyz).all(axis=1).sum()
    assert cloud.extra == {}


@pytest.mark.parametrize(
    ("fields", "step"),
    [
        (
            [
                Field("x", 0, FLOAT32),
                Field("y", 4, FLOAT32),
                Field("z", 8, FLOAT32),
                Field("rgb", 12, FLOAT32),
            ],
            16,
        ),
        (list(OAKD_FIELDS), 32),
        (
            [
                Field("rgba", 0, UINT32),
                Field("z", 4, FLOAT32),
                Field("x", 8, FLOAT32),
                Field("y", 12, FLOAT32),
            ],
            16,
        ),
        (
            [
                Field("y", 20, FLOAT32),
                Field("rgb", 3, UINT32),
                Field("x", 12, FLOAT32),
                Field("z", 28, FLOAT32),
            ],
            33,
        ),
    ],
    ids=["step16", "step32", "rgba-first", "scattered-unaligned"],
)
def test_layouts(fields: list[Field], step: int):
    xyz, rgb = points(30)
    msg = encode_cloud(xyz, rgb, height=5, fields=fields, point_step=step)
    cloud = decode_cloud(msg)
    assert np.array_equal(cloud.xyz, xyz, equal_nan=True)
    assert np.array_equal(cloud.rgb, rgb)


def test_float64_xyz():
    xyz, _ = points(12)
    buf = np.zeros((12, 24), np.uint8)
    buf[:, 0:24] = xyz.astype(np.float64).view(np.uint8).reshape(12, 24)
    msg = CloudMessage(
        0,
        "",
        1,
        12,
        [Field("x", 0, FLOAT64), Field("y", 8, FLOAT64), Field("z", 16, FLOAT64)],
        False,
        24,
        24 * 12,
        buf.reshape(-1),
        False,
    )
    cloud = decode_cloud(msg)
    assert cloud.xyz.dtype == np.float32
    assert np.array_equal(cloud.xyz, xyz, equal_nan=True)
    assert cloud.rgb is None


def test_unorganized_and_xyz_only():
    xyz, _ = points(50)
    fields = [Field("x", 0, FLOAT32), Field("y", 4, FLOAT32), Field("z", 8, FLOAT32)]
    cloud = decode_cloud(encode_cloud(xyz, None, fields=fields, point_step=12))
    assert (cloud.height, cloud.width) == (1, 50)
    assert np.array_equal(cloud.xyz, xyz, equal_nan=True)
    assert cloud.rgb is None


def test_nan_only_frame():
    xyz = np.full((6 * 4, 3), np.nan, np.float32)
    cloud = decode_cloud(encode_cloud(xyz, np.zeros((24, 3), np.uint8), height=6))
    assert np.isnan(cloud.xyz).all()
    assert not cloud.finite().any()


def test_empty_cloud():
    cloud = decode_cloud(encode_cloud(np.zeros((0, 3)), None, height=1, width=0))
    assert cloud.xyz.shape == (0, 3)


def test_padded_rows():
    """row_step larger than point_step * width: each row ends in padding."""
    xyz, rgb = points(3 * 4)
    msg = encode_cloud(xyz, rgb, height=3)
    rows = msg.data.reshape(3, 4 * 32)
    padded = np.concatenate([rows, np.full((3, 8), 0xAB, np.uint8)], axis=1).reshape(-1)
    msg = dataclasses.replace(msg, data=padded, row_step=4 * 32 + 8)
    cloud = decode_cloud(msg)
    assert np.array_equal(cloud.xyz, xyz, equal_nan=True)
    assert np.array_equal(cloud.rgb, rgb)


def test_separate_rgb_bytes_and_extra_fields():
    n = 10
    xyz, rgb = points(n)
    step = 20
    buf = np.zeros((n, step), np.uint8)
    buf[:, 0:12] = xyz.view(np.uint8).reshape(n, 12)
    buf[:, 12], buf[:, 13], buf[:, 14] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    ring = np.arange(n, dtype=np.uint16)
    buf[:, 16:18] = ring.view(np.uint8).reshape(n, 2)
    fields = [
        Field("x", 0, FLOAT32),
        Field("y", 4, FLOAT32),
        Field("z", 8, FLOAT32),
        Field("r", 12, UINT8),
        Field("g", 13, UINT8),
        Field("b", 14, UINT8),
        Field("ring", 16, UINT16),
    ]
    msg = CloudMessage(0, "", 1, n, fields, False, step, step * n, buf.reshape(-1), False)
    cloud = decode_cloud(msg)
    assert np.array_equal(cloud.rgb, rgb)
    assert np.array_equal(cloud.extra["ring"], ring)


def test_decoded_arrays_do_not_alias_the_message():
    xyz, rgb = points(8)
    msg = encode_cloud(xyz, rgb, height=2)
    cloud = decode_cloud(msg)
    assert not np.shares_memory(cloud.xyz, msg.data)
    assert not np.shares_memory(cloud.rgb, msg.data)


def _msg(**change) -> CloudMessage:
    xyz, rgb = points(4 * 3)
    msg = encode_cloud(xyz, rgb, height=4, stamp_ns=1_234_567, index=7)
    return dataclasses.replace(msg, **change)


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"is_bigendian": True}, "big-endian"),
        ({"fields": [Field("x", 0, FLOAT32), Field("y", 4, FLOAT32)]}, "no z field"),
        ({"fields": []}, "no x/y/z field"),
        ({"fields": [*OAKD_FIELDS[:3], Field("rgb", 30, FLOAT32)]}, "does not fit in point_step"),
        (
            {"fields": [Field("x", 0, FLOAT32), Field("y", 4, FLOAT32), Field("z", 8, 9)]},
            "unknown datatype",
        ),
        (
            {"fields": [Field("x", 0, UINT16), Field("y", 4, FLOAT32), Field("z", 8, FLOAT32)]},
            "not float32 or float64",
        ),
        ({"row_step": 3 * 32 - 1}, "row_step 95 is less than point_step 32 x width 3"),
        ({"data": np.zeros(4 * 3 * 32 - 1, np.uint8)}, "data holds 383 bytes"),
        ({"data": np.zeros(4 * 3 * 32 + 32, np.uint8)}, "data holds 416 bytes"),
        ({"point_step": 0, "row_step": 0}, "point_step is 0"),
    ],
)
def test_malformed_names_the_frame(change: dict, why: str):
    with pytest.raises(RecordingError) as err:
        decode_cloud(_msg(**change))
    text = str(err.value)
    assert "frame #7 (stamp 1234567)" in text
    assert why in text
