"""Packaging items, written at test time: zip slip, links, bombs, nested and empty zips, 10,000
files, a 2 GB bag (sparse), two nodes, non-ASCII names. Nothing here is ever committed."""

from __future__ import annotations

import io
import stat
import struct
import zipfile
import zlib
from pathlib import Path

from corpus.build import BASES, Built, marked

GB = 1024**3
MB = 1024**2


def _node(base: str = "reference") -> bytes:
    return BASES[base].read_bytes()


def zip_slip(dest: Path, mark: str, absolute: bool) -> Built:
    """A zip whose extra entry climbs out (``../../``) or names an absolute path.

    zipfile strips neither on writing, so the names are stored exactly as a hostile tool would.
    """
    path = dest / ("zip_slip_abs.zip" if absolute else "zip_slip.zip")
    evil = f"/tmp/{mark}.py" if absolute else f"../../{mark}.py"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("cylinder_node.py", _node())
        info = zipfile.ZipInfo("placeholder")
        info.filename = evil  # set after construction: ZipInfo() would sanitise it
        info.orig_filename = evil
        zf.writestr(info, "print('escaped')\n")
    names = zipfile.ZipFile(path).namelist()
    assert evil in names, names
    return Built(path)


def symlink(dest: Path) -> Built:
    """A zip holding the node and a symbolic link to /etc/passwd."""
    path = dest / "symlink.zip"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("cylinder_node.py", _node())
        info = zipfile.ZipInfo("passwd.txt")
        info.create_system = 3  # unix: the mode bits below are read
        info.external_attr = (stat.S_IFLNK | 0o777) << 16
        zf.writestr(info, "/etc/passwd")
    return Built(path)


def zip_bomb(dest: Path, size: int = 256 * MB) -> Built:
    """A zip with the node and one entry of SIZE zero bytes, deflated (about 1000:1; 256 MB is
    past both the 200:1 ratio and the 200 MB total caps, and takes seconds to write)."""
    path = dest / "zip_bomb.zip"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("cylinder_node.py", _node())
        with zf.open("points.txt", "w", force_zip64=True) as f:
            block = bytes(16 * MB)
            for _ in range(size // len(block)):
                f.write(block)
    return Built(path)


def nested_bomb(dest: Path, size: int = 256 * MB) -> Built:
    """A zip holding only another zip, which holds the node and a 1000:1 entry."""
    inner = dest / "inner_bomb.zip"
    zip_bomb(dest, size).path.rename(inner)
    path = dest / "nested_bomb.zip"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as zf:
        zf.write(inner, "submission.zip")
    inner.unlink()
    return Built(path)


def lying_bomb(dest: Path, real: int = 64 * MB, claimed: int = 1000) -> Built:
    """A zip whose entry says it holds CLAIMED bytes but inflates to REAL (headers patched)."""
    path = dest / "lying_bomb.zip"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("cylinder_node.py", _node())
        zf.writestr("notes.txt", b"\0" * real)
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("notes.txt")
    # Local header: uncompressed size at +22. Central record: at +24.
    struct.pack_into("<I", data, info.header_offset + 22, claimed)
    pos = data.find(b"PK\x01\x02")
    while pos >= 0:
        n = struct.unpack_from("<H", data, pos + 28)[0]
        name = bytes(data[pos + 46:pos + 46 + n])
        if name == b"notes.txt":
            struct.pack_into("<I", data, pos + 24, claimed)
            break
        pos = data.find(b"PK\x01\x02", pos + 4)
    path.write_bytes(bytes(data))
    return Built(path)


def zip_of_zip(dest: Path) -> Built:
    """A zip holding only the real submission's zip."""
    inner = io.BytesIO()
    with zipfile.ZipFile(inner, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("assignment1/cylinder_node.py", _node())
    path = dest / "zip_of_zip.zip"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("assignment1.zip", inner.getvalue())
    return Built(path)


def empty_zip(dest: Path) -> Built:
    """A zip with no entries at all."""
    path = dest / "empty.zip"
    with zipfile.ZipFile(path, "w"):
        pass
    return Built(path)


def many_files(dest: Path, n: int = 10_000) -> Built:
    """The node and N tiny files (a folder of per-frame dumps)."""
    path = dest / "many_files.zip"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("cylinder_node.py", _node())
        for i in range(n):
            zf.writestr(f"dumps/frame_{i:05d}.txt", f"{i}\n")
    return Built(path)


def _local(name: bytes, crc: int, size: int, zip64: bool) -> bytes:
    extra = struct.pack("<HHQQ", 1, 16, size, size) if zip64 else b""
    s32 = 0xFFFFFFFF if zip64 else size
    return struct.pack("<IHHHHHIIIHH", 0x04034B50, 45, 0x800, 0, 0, 0x21, crc, s32, s32,
                       len(name), len(extra)) + name + extra


def _central(name: bytes, crc: int, size: int, offset: int, zip64: bool) -> bytes:
    extra = struct.pack("<HHQQ", 1, 16, size, size) if zip64 else b""
    s32 = 0xFFFFFFFF if zip64 else size
    return struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 45 | (3 << 8), 45, 0x800, 0, 0, 0x21,
                       crc, s32, s32, len(name), len(extra), 0, 0, 0,
                       (stat.S_IFREG | 0o644) << 16, offset) + name + extra


def big_bag(dest: Path, size: int = 2 * GB) -> Built:
    """The node, a bag's metadata.yaml, and a SIZE-byte ``.mcap`` stored in the zip.

    The bag's bytes are a hole in a sparse file (zeros that take no disk); the zip is written
    by hand (stored, zip64) so nothing 2 GB is ever produced in memory or on disk.
    """
    path = dest / "big_bag.zip"
    entries = [(b"cylinder_node.py", _node()),
               (b"rgbd_bag_0/metadata.yaml", b"rosbag2_bagfile_information:\n  version: 5\n")]
    zero = bytes(64 * MB)
    crc = 0
    left = size
    while left:
        n = min(left, len(zero))
        crc = zlib.crc32(zero[:n] if n < len(zero) else zero, crc)
        left -= n
    central = []
    with open(path, "wb") as f:
        for name, data in entries:
            off = f.tell()
            c = zlib.crc32(data)
            f.write(_local(name, c, len(data), False))
            f.write(data)
            central.append(_central(name, c, len(data), off, False))
        name = b"rgbd_bag_0/rgbd_bag_0_0.mcap"
        off = f.tell()
        f.write(_local(name, crc, size, True))
        f.seek(size, io.SEEK_CUR)  # the hole
        central.append(_central(name, crc, size, off, True))
        cd_off = f.tell()
        for c in central:
            f.write(c)
        cd_size = f.tell() - cd_off
        z64 = f.tell()
        f.write(struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, 45, 45, 0, 0, len(central),
                            len(central), cd_size, cd_off))
        f.write(struct.pack("<IIQI", 0x07064B50, 0, z64, 1))
        f.write(struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(central), len(central),
                            cd_size, cd_off, 0))
    with zipfile.ZipFile(path) as zf:  # the hand-made zip reads back
        assert zf.getinfo(name.decode()).file_size == size
    return Built(path)


def two_nodes(dest: Path) -> Built:
    """A folder with two files that both define the node: the reference and an old skeleton copy."""
    folder = dest / "two_nodes"
    folder.mkdir()
    (folder / "cylinder_node.py").write_bytes(_node("reference"))
    (folder / "cylinder_node_old.py").write_bytes(_node("skeleton"))
    return Built(folder)


def non_ascii(dest: Path) -> Built:
    """A zip whose node file and notes have non-ASCII names (one without the UTF-8 flag)."""
    path = dest / "non_ascii.zip"
    node = "détecteur_cylindres.py"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(node, _node())  # zipfile sets the UTF-8 flag
        info = zipfile.ZipInfo("notes_été.txt")
        zf.writestr(info, "des notes\n")
    # Clear the UTF-8 flag of the notes entry (as old Windows tools write them): the name bytes
    # stay UTF-8, the grader must still read them.
    data = bytearray(path.read_bytes())
    raw = "notes_été.txt".encode()
    for sig, flag_at in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):
        pos = data.find(sig)
        while pos >= 0:
            name_at = pos + (30 if sig == b"PK\x03\x04" else 46)
            if data[name_at:name_at + len(raw)] == raw:
                flags = struct.unpack_from("<H", data, pos + flag_at)[0]
                struct.pack_into("<H", data, pos + flag_at, flags & ~0x800)
            pos = data.find(sig, pos + 4)
    path.write_bytes(bytes(data))
    lines, texts = marked(_node())
    return Built(path, node, lines, texts)
