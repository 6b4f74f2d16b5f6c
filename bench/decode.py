"""Measure read_clouds + decode_cloud throughput on OAK-D-sized clouds in a zstd MCAP bag."""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from grader.recordings.cloud import decode_cloud, encode_cloud
from grader.recordings.model import OAKD_FRAME
from grader.recordings.reader import read_clouds
from grader.recordings.writer import write_rosbag2

if TYPE_CHECKING:
    from collections.abc import Iterator

    from grader.recordings.model import CloudMessage

W, H = 1280, 720
FX = FY = 1030.0  # about the OAK-D's 1280x720 colour intrinsics


def oakd_frames(n: int, seed: int = 0) -> Iterator[CloudMessage]:
    """Yield ``n`` organized clouds: a floor 0.3 m below the camera, a wall 4 m ahead.

    Args:
        n: Number of frames.
        seed: Random seed.

    Yields:
        Messages in the OAK-D layout, 0.5 s apart.
    """
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    dx, dy = (u - W / 2) / FX, (v - H / 2) / FY
    for i in range(n):
        cam_h = 0.3 + 0.01 * i
        with np.errstate(divide="ignore"):
            z_floor = np.where(dy > 0, cam_h / dy, np.inf)
        z = np.minimum(z_floor, 4.0).astype(np.float32)
        z = z + rng.normal(0.0, 1.0, z.shape).astype(np.float32) * 0.002 * z * z
        z = np.round(z * 1000.0) / 1000.0  # stereo depth comes in millimetres
        invalid = rng.random(z.shape) < 0.3
        z[invalid] = np.nan
        xyz = np.stack([dx * z, dy * z, z], axis=-1).reshape(-1, 3)
        floor = (z_floor < 4.0).reshape(-1)
        base = np.where(floor[:, None], [120, 110, 95], [200, 200, 190]).astype(np.int16)
        rgb = np.clip(base + rng.integers(-12, 13, base.shape), 0, 255).astype(np.uint8)
        yield encode_cloud(
            xyz,
            rgb,
            height=H,
            width=W,
            stamp_ns=1_700_000_000_000_000_000 + i * 500_000_000,
            frame_id=OAKD_FRAME,
            is_dense=False,
            index=i,
        )


def measure(path: Path, runs: int) -> dict:
    """Time reading alone and reading + decoding, best of ``runs``.

    Args:
        path: The recording.
        runs: Repetitions.

    Returns:
        The numbers, MB = 1e6 bytes of message ``data``.
    """
    best_read = best_all = float("inf")
    nbytes = frames = 0
    for _ in range(runs):
        t0 = time.perf_counter()
        nbytes = frames = 0
        for msg in read_clouds(path):
            nbytes += msg.nbytes
            frames += 1
            del msg  # as a streaming consumer would: only the reader's message stays alive
        best_read = min(best_read, time.perf_counter() - t0)
        t0 = time.perf_counter()
        for msg in read_clouds(path):
            cloud = decode_cloud(msg)
            assert cloud.xyz.shape == (msg.height * msg.width, 3)
            del msg, cloud
        best_all = min(best_all, time.perf_counter() - t0)
    return {
        "frames": frames,
        "data_MB": nbytes / 1e6,
        "read_MB_s": nbytes / 1e6 / best_read,
        "read_decode_MB_s": nbytes / 1e6 / best_all,
        "read_decode_ms_per_frame": 1000 * best_all / max(frames, 1),
        "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def measure_rosbags(path: Path) -> dict:
    """The straightforward path for comparison: rosbags' AnyReader and its deserializer."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    t0 = time.perf_counter()
    nbytes = 0
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            nbytes += msg.data.nbytes
    return {"rosbags_MB_s": nbytes / 1e6 / (time.perf_counter() - t0)}


def main() -> int:
    """Write the bag, then measure in a fresh process so peak RSS is the reader's alone."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("-n", "--frames", type=int, default=10)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--rosbags", action="store_true", help="also time rosbags' AnyReader")
    ap.add_argument("--measure", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure:
        out = measure(args.measure, args.runs)
        if args.rosbags:
            out.update(measure_rosbags(args.measure))
        print(json.dumps(out))
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        bag = write_rosbag2(Path(tmp) / "bench_bag", oakd_frames(args.frames))
        wrote = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in bag.iterdir())
        cmd = [sys.executable, __file__, "--measure", str(bag), "--runs", str(args.runs)]
        if args.rosbags:
            cmd.append("--rosbags")
        out = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
    print(f"wrote {args.frames} frames of {W}x{H} in {wrote:.1f} s, bag {size / 1e6:.1f} MB")
    for key, value in out.items():
        print(f"{key:>26}: {value:.1f}" if isinstance(value, float) else f"{key:>26}: {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
