"""Fuzzing intake and the recording reader (issue 6): random and mutated zips and MCAP files
never crash the grader (only its own error classes come out) and never hang it."""

from __future__ import annotations

import io
import os
import shutil
import struct
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from grader.intake import IntakeError, IntakeLimits, open_submission
from grader.recordings import RecordingError
from grader.recordings.cloud import decode_cloud, encode_cloud
from grader.recordings.reader import count_clouds, list_topics, read_clouds
from grader.recordings.writer import write_mcap

# Duplicate names and huge reprs are what fuzzing makes; their warnings are noise here.
pytestmark = pytest.mark.filterwarnings("ignore:Duplicate name", "ignore:Generating overly large")

# Small caps so a lucky bomb costs milliseconds; every example has a deadline (a hang fails).
LIMITS = IntakeLimits(max_total_bytes=2_000_000, max_files=50, per_file_bytes=500_000,
                      data_file_bytes=100_000, max_ratio=50.0, ratio_min_bytes=50_000,
                      max_entries=200)
FUZZ = settings(max_examples=50, deadline=3000, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

NAME_PARTS = st.sampled_from(["..", ".", "", "a", "src", "pkg", "node.py", "cylinder_node.py",
                              "é", "\u202e", "CON", "x" * 200, "__MACOSX", ".git", "build",
                              "a\\..\\b", "C:", "/", "//", "\x00", "setup.py", "x.zip"])
NAMES = st.one_of(st.lists(NAME_PARTS, min_size=1, max_size=4).map("/".join),
                  st.text(min_size=1, max_size=40))
CONTENT = st.one_of(st.binary(max_size=2000), st.just(b"import rclpy\nclass N: pass\n"),
                    st.integers(0, 300_000).map(bytes))
MODES = st.sampled_from([0, 0o100644, 0o120777, 0o040755, 0o010644, 0o020644, 0o140644])


def _zip(entries: list[tuple[str, bytes, int, int]]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data, mode, method in entries:
            info = zipfile.ZipInfo("x")
            info.filename = info.orig_filename = name  # unsanitised, as a hostile tool writes
            info.create_system = 3
            info.external_attr = mode << 16
            info.compress_type = method
            try:
                zf.writestr(info, data)
            except (ValueError, UnicodeEncodeError, zipfile.BadZipFile):
                pass
    return buf.getvalue()


ZIPS = st.lists(st.tuples(NAMES, CONTENT, MODES,
                          st.sampled_from([zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED])),
                max_size=8).map(_zip)


def _mutate(data: bytes, edits: list[tuple[int, int]], cut: int | None) -> bytes:
    b = bytearray(data)
    for pos, val in edits:
        if b:
            b[pos % len(b)] = val
    if cut is not None and b:
        del b[cut % len(b):]
    return bytes(b)


EDITS = st.lists(st.tuples(st.integers(0, 2**31), st.integers(0, 255)), max_size=12)
CUTS = st.one_of(st.none(), st.integers(0, 2**31))


def _intake(data: bytes, suffix: str = ".zip") -> None:
    """Open bytes as a submission: a workspace or an IntakeError, nothing written outside."""
    root = Path(tempfile.mkdtemp(prefix="fuzz-intake-"))
    try:
        src = root / f"sub{suffix}"
        src.write_bytes(data)
        dest = root / "dest"
        before = sorted(os.listdir(root))
        try:
            ws = open_submission(src, dest, limits=LIMITS)
        except IntakeError:
            ws = None
        if ws is not None:
            real = os.path.realpath(ws.root)
            for rel in ws.files:
                p = os.path.realpath(ws.root / rel)
                assert p.startswith(real + os.sep), rel
                assert not os.path.islink(ws.root / rel)
            assert len(ws.files) <= LIMITS.max_files
        # Nothing beside the submission and the workspace folder.
        assert sorted(set(os.listdir(root)) - {"dest"}) == before
        if dest.exists():
            assert sorted(os.listdir(dest)) in ([], ["submission"])
    finally:
        shutil.rmtree(root, ignore_errors=True)


@FUZZ
@given(ZIPS)
def test_random_zips(data):
    _intake(data)


@FUZZ
@given(ZIPS, EDITS, CUTS)
# Found by CI: a zip holding only a zip whose local header is damaged escaped as BadZipFile.
@example(data=_zip([("x.zip", b"import rclpy\nclass N: pass\n", 0, zipfile.ZIP_STORED)]),
         edits=[(0, 0)], cut=None)
def test_mutated_zips(data, edits, cut):
    _intake(_mutate(data, edits, cut))


@FUZZ
@given(st.binary(max_size=4000))
def test_random_bytes_as_a_zip(data):
    _intake(data)


@FUZZ
@given(ZIPS)
def test_zip_inside_a_zip(inner):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("submission.zip", inner)
    _intake(buf.getvalue())


# -- the recording reader -------------------------------------------------------------------

def _clouds(n: int = 2):
    rng = np.random.default_rng(3)
    for i in range(n):
        xyz = rng.uniform(-1, 1, (6 * 8, 3)).astype(np.float32)
        rgb = rng.integers(0, 256, (6 * 8, 3), dtype=np.uint8)
        yield encode_cloud(xyz, rgb, height=6, stamp_ns=1_000 + i, frame_id="f", index=i)


@pytest.fixture(scope="module")
def mcaps():
    """Small valid MCAP files: zstd, lz4 and uncompressed chunks."""
    root = Path(tempfile.mkdtemp(prefix="fuzz-mcap-"))
    out = {c: write_mcap(root / f"{c}.mcap", _clouds(), compression=None if c == "none" else c)
           for c in ("zstd", "lz4", "none")}
    yield {c: p.read_bytes() for c, p in out.items()}
    shutil.rmtree(root, ignore_errors=True)


def _read(data: bytes, suffix: str = ".mcap") -> None:
    """Read bytes as a recording: clouds or a RecordingError, never anything else."""
    root = Path(tempfile.mkdtemp(prefix="fuzz-read-"))
    try:
        p = root / f"bag{suffix}"
        p.write_bytes(data)
        for fn in (list_topics, lambda x: count_clouds(x, "/oakd/points")):
            try:
                fn(p)
            except RecordingError:
                pass
        try:
            for msg in read_clouds(p, "/oakd/points"):
                try:
                    decode_cloud(msg)
                except RecordingError:
                    pass
        except RecordingError:
            pass
    finally:
        shutil.rmtree(root, ignore_errors=True)


def test_the_valid_files_read(mcaps):
    """The fuzz seeds are real recordings (so mutations start from something meaningful)."""
    for data in mcaps.values():
        root = Path(tempfile.mkdtemp())
        try:
            (root / "b.mcap").write_bytes(data)
            assert len(list(read_clouds(root / "b.mcap"))) == 2
        finally:
            shutil.rmtree(root)


@FUZZ
@given(st.sampled_from(["zstd", "lz4", "none"]), EDITS, CUTS)
def test_mutated_mcap(mcaps, compression, edits, cut):
    _read(_mutate(mcaps[compression], edits, cut))


@FUZZ
@given(st.sampled_from(["zstd", "lz4", "none"]),
       st.lists(st.tuples(st.integers(0, 2**31), st.sampled_from(
           [0xFFFFFFFF, 0x7FFFFFFF, 0, 1, 2**31 + 7])), min_size=1, max_size=4))
def test_mcap_with_huge_lengths(mcaps, compression, patches):
    """Length fields set to huge values (a record or chunk claiming gigabytes)."""
    b = bytearray(mcaps[compression])
    for pos, val in patches:
        at = pos % max(1, len(b) - 8)
        struct.pack_into("<Q" if val > 2**32 else "<I", b, at, val)
    _read(bytes(b))


@FUZZ
@given(st.binary(max_size=3000))
def test_random_bytes_as_recordings(data):
    _read(b"\x89MCAP0\r\n" + data)
    _read(data, ".bag")
    _read(data, ".db3")


LONG = settings(FUZZ, max_examples=600)


@pytest.mark.slow
@LONG
@given(ZIPS, EDITS, CUTS)
def test_mutated_zips_long(data, edits, cut):
    _intake(_mutate(data, edits, cut))


@pytest.mark.slow
@LONG
@given(st.sampled_from(["zstd", "lz4", "none"]), EDITS, CUTS)
def test_mutated_mcap_long(mcaps, compression, edits, cut):
    _read(_mutate(mcaps[compression], edits, cut))
