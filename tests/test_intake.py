"""Intake: zips, folders, .py files and git commits become workspaces; unsafe input is refused."""

from __future__ import annotations

import hashlib
import os
import stat
import subprocess
import zipfile
from pathlib import Path

import pytest

from grader.intake import IntakeError, IntakeLimits, open_submission

NODE = (
    "import rclpy\nfrom rclpy.node import Node\nfrom sensor_msgs.msg import PointCloud2\n\n"
    "class CylinderProcessorNode(Node):\n    def __init__(self):\n"
    "        super().__init__('n')\n"
    "        self.sub = self.create_subscription(PointCloud2, '/oakd/points', self.cb, 10)\n"
)


def make_zip(path: Path, files: dict[str, bytes | str], **kw) -> Path:
    """Write a zip with FILES (name -> content) and return its path."""
    with zipfile.ZipFile(path, "w", kw.pop("compression", zipfile.ZIP_DEFLATED)) as z:
        for name, data in files.items():
            z.writestr(zipfile.ZipInfo(name), data)
    return path


def test_github_zip_unwraps_top_folder_and_skips_caches(tmp_path: Path) -> None:
    src = make_zip(
        tmp_path / "repo-main.zip",
        {
            "repo-main/cylinder_node.py": NODE,
            "repo-main/README.md": "hi",
            "repo-main/__pycache__/cylinder_node.cpython-310.pyc": b"\0" * 10,
            "repo-main/.git/HEAD": "ref: refs/heads/main",
            "repo-main/.venv/lib/x.py": "x",
            "repo-main/build/pkg/x.txt": "x",
            "repo-main/install/setup.bash": "x",
            "repo-main/log/latest": "x",
            "__MACOSX/repo-main/._cylinder_node.py": b"\x00\x05\x16\x07",
        },
    )
    ws = open_submission(src, tmp_path / "out")
    assert ws.root == (tmp_path / "out" / "submission").absolute()
    assert ws.files == ["README.md", "cylinder_node.py"]
    assert (ws.root / "cylinder_node.py").read_text() == NODE
    skipped = dict(ws.skipped)
    assert skipped["__pycache__/"] == "compiled Python cache"
    assert skipped[".git/"] == "git metadata"
    assert skipped[".venv/"] == "virtual environment"
    for d in ("build/", "install/", "log/"):
        assert skipped[d] == "colcon build output"
    assert "unwrapped top folder repo-main/" in ws.notes
    assert ws.source_kind == "zip"
    assert ws.sha256 == hashlib.sha256(src.read_bytes()).hexdigest()


def test_colcon_workspace_zip_keeps_src_layout(tmp_path: Path) -> None:
    src = make_zip(
        tmp_path / "ws.zip",
        {
            "ws/src/my_pkg/package.xml": "<package><name>my_pkg</name></package>",
            "ws/src/my_pkg/my_pkg/__init__.py": "",
            "ws/src/my_pkg/my_pkg/cylinder_node.py": NODE,
            "ws/build/my_pkg/junk.o": "x",
        },
    )
    ws = open_submission(src, tmp_path / "out")
    assert "src/my_pkg/my_pkg/cylinder_node.py" in ws.files
    assert ("build/", "colcon build output") in ws.skipped
    assert ws.notes == ["unwrapped top folder ws/"]


def test_files_at_root_are_not_unwrapped(tmp_path: Path) -> None:
    src = make_zip(tmp_path / "s.zip", {"cylinder_node.py": NODE, "lib/util.py": "x = 1\n"})
    ws = open_submission(src, tmp_path / "out")
    assert ws.files == ["cylinder_node.py", "lib/util.py"]
    assert ws.notes == []


def test_single_package_folder_is_not_unwrapped(tmp_path: Path) -> None:
    # The folder is a Python package: its name is part of the import path.
    src = make_zip(tmp_path / "s.zip", {"my_pkg/__init__.py": "", "my_pkg/node.py": NODE})
    ws = open_submission(src, tmp_path / "out")
    assert ws.files == ["my_pkg/__init__.py", "my_pkg/node.py"]


def test_single_py(tmp_path: Path) -> None:
    src = tmp_path / "cylinder_node.py"
    src.write_text(NODE)
    ws = open_submission(src, tmp_path / "out")
    assert ws.files == ["cylinder_node.py"]
    assert ws.source_kind == "py"
    assert ws.sha256 == hashlib.sha256(NODE.encode()).hexdigest()


def test_folder_copy_is_fresh_and_hash_is_deterministic(tmp_path: Path) -> None:
    src = tmp_path / "sub"
    (src / "pkg").mkdir(parents=True)
    (src / "pkg" / "node.py").write_text(NODE)
    (src / "notes.txt").write_text("n")
    (src / "__pycache__").mkdir()
    (src / "__pycache__" / "x.pyc").write_bytes(b"x")
    (src / "link.py").symlink_to("/etc/passwd")
    os.mkfifo(src / "pipe")
    ws1 = open_submission(src, tmp_path / "o1")
    ws2 = open_submission(src, tmp_path / "o2")
    assert ws1.files == ["notes.txt", "pkg/node.py"]
    assert ws1.sha256 == ws2.sha256
    skipped = dict(ws1.skipped)
    assert skipped["link.py"] == "symbolic link (not followed)"
    assert skipped["pipe"].startswith("not a regular file")
    assert skipped["__pycache__/"] == "compiled Python cache"
    (ws1.root / "pkg" / "node.py").write_text("changed")
    assert (src / "pkg" / "node.py").read_text() == NODE  # graded copy, not the original
    (src / "notes.txt").write_text("m")
    assert open_submission(src, tmp_path / "o3").sha256 != ws1.sha256


def test_dest_inside_folder_is_refused(tmp_path: Path) -> None:
    (tmp_path / "a.py").write_text("x")
    with pytest.raises(IntakeError, match="outside the submission"):
        open_submission(tmp_path, tmp_path / "out")


def test_existing_workspace_is_refused(tmp_path: Path) -> None:
    src = tmp_path / "a.py"
    src.write_text("x")
    open_submission(src, tmp_path / "out")
    with pytest.raises(IntakeError, match="already exists"):
        open_submission(src, tmp_path / "out")


def _git(repo: Path, *args: str) -> str:
    env = {
        **os.environ,
        "GIT_AUTHOR_NAME": "s",
        "GIT_AUTHOR_EMAIL": "s@x",
        "GIT_COMMITTER_NAME": "s",
        "GIT_COMMITTER_EMAIL": "s@x",
        "GIT_CONFIG_GLOBAL": os.devnull,
        "GIT_CONFIG_NOSYSTEM": "1",
    }
    return subprocess.run(
        ["git", "-C", str(repo), *args], check=True, capture_output=True, text=True, env=env
    ).stdout.strip()


def test_git_commit_is_exported_without_touching_the_checkout(tmp_path: Path) -> None:
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    (repo / "cylinder_node.py").write_text(NODE)
    (repo / "data.mcap").write_bytes(b"\x89MCAP0\r\n" + b"x" * 100)
    _git(repo, "add", ".")
    _git(repo, "commit", "-qm", "first")
    first = _git(repo, "rev-parse", "HEAD")
    (repo / "cylinder_node.py").write_text(NODE + "# second\n")
    (repo / "extra.py").write_text("y = 2\n")
    _git(repo, "add", ".")
    _git(repo, "commit", "-qm", "second")
    (repo / "untracked.py").write_text("z")

    ws = open_submission(repo, tmp_path / "out", commit=first[:10])
    assert ws.source_kind == "git"
    assert ws.commit == first
    assert ws.files == ["cylinder_node.py"]
    assert (ws.root / "cylinder_node.py").read_text() == NODE
    assert ("data.mcap", "ROS bag file (the grader supplies the recordings)") in ws.skipped
    # The checkout is untouched: still on the second commit, untracked file still there.
    assert _git(repo, "rev-parse", "HEAD") != first
    assert (repo / "cylinder_node.py").read_text().endswith("# second\n")
    assert _git(repo, "status", "--porcelain") == "?? untracked.py"
    again = open_submission(repo, tmp_path / "out2", commit=first)
    assert again.sha256 == ws.sha256


def test_git_checkout_without_commit_is_graded_as_a_folder(tmp_path: Path) -> None:
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    (repo / "node.py").write_text(NODE)
    ws = open_submission(repo, tmp_path / "out")
    assert ws.source_kind == "folder" and ws.files == ["node.py"]
    assert (".git/", "git metadata") in ws.skipped
    assert any("no commit given" in n for n in ws.notes)
    with pytest.raises(IntakeError, match="not a git checkout"):
        open_submission(repo / "node.py", tmp_path / "out2", commit="HEAD")


def test_git_bad_rev_is_a_clear_error(tmp_path: Path) -> None:
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    (repo / "a.py").write_text("x")
    _git(repo, "add", ".")
    _git(repo, "commit", "-qm", "one")
    with pytest.raises(IntakeError, match="no commit 'deadbeef'"):
        open_submission(repo, tmp_path / "out", commit="deadbeef")
    with pytest.raises(IntakeError, match="not a commit id"):
        open_submission(repo, tmp_path / "out", commit="--output=/tmp/x")
    plain = repo / "plain"  # inside a repository, but not one itself
    plain.mkdir()
    with pytest.raises(IntakeError, match="not a git repository"):
        open_submission(plain, tmp_path / "out", commit="HEAD")
    assert not (tmp_path / "out" / "submission").exists()


@pytest.mark.parametrize(
    "name",
    ["../evil.py", "/etc/x", "a/../../evil.py", "..\\evil.py", "C:/Windows/x.py", "C:\\x.py"],
)
def test_zip_slip_is_refused(tmp_path: Path, name: str) -> None:
    src = make_zip(tmp_path / "s.zip", {"ok.py": "x", name: "evil"})
    with pytest.raises(IntakeError) as exc:
        open_submission(src, tmp_path / "out")
    assert repr(name) in str(exc.value)
    assert not (tmp_path / "evil.py").exists()
    assert not (tmp_path / "out" / "submission").exists()


def test_backslash_separators_are_folders(tmp_path: Path) -> None:
    src = make_zip(tmp_path / "s.zip", {"pkg\\node.py": NODE, "README.md": "r"})
    assert open_submission(src, tmp_path / "out").files == ["README.md", "pkg/node.py"]


def test_symlink_entry_is_refused(tmp_path: Path) -> None:
    src = tmp_path / "s.zip"
    with zipfile.ZipFile(src, "w") as z:
        z.writestr("ok.py", "x")
        info = zipfile.ZipInfo("link.py")
        info.create_system = 3
        info.external_attr = (stat.S_IFLNK | 0o777) << 16
        z.writestr(info, "/etc/passwd")
    with pytest.raises(IntakeError, match="'link.py' is a symbolic link"):
        open_submission(src, tmp_path / "out")


def test_fifo_entry_is_refused(tmp_path: Path) -> None:
    src = tmp_path / "s.zip"
    with zipfile.ZipFile(src, "w") as z:
        info = zipfile.ZipInfo("pipe")
        info.create_system = 3
        info.external_attr = (stat.S_IFIFO | 0o644) << 16
        z.writestr(info, "")
    with pytest.raises(IntakeError, match="'pipe' is a device, fifo or socket"):
        open_submission(src, tmp_path / "out")


def test_zip_bomb_300mb_entry_is_refused(tmp_path: Path) -> None:
    src = tmp_path / "bomb.zip"
    with zipfile.ZipFile(src, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        with z.open("bomb.txt", "w", force_zip64=True) as f:
            block = bytes(1 << 20)
            for _ in range(300):
                f.write(block)
    assert src.stat().st_size < 5 * 1024 * 1024
    with pytest.raises(IntakeError, match=r"'bomb.txt' expands \d+:1 to 300 MB \(a zip bomb\?\)"):
        open_submission(src, tmp_path / "out")


def test_lying_header_sizes_are_caught_while_streaming(tmp_path: Path) -> None:
    src = tmp_path / "liar.zip"
    with zipfile.ZipFile(src, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("big.py", b"#" * (3 * 1024 * 1024))
    data = bytearray(src.read_bytes())
    # Claim 100 bytes in the central directory (what zipfile trusts) and the local header.
    cd = data.rindex(b"PK\x01\x02")
    data[cd + 24 : cd + 28] = (100).to_bytes(4, "little")
    data[22:26] = (100).to_bytes(4, "little")
    src.write_bytes(bytes(data))
    with pytest.raises(IntakeError, match=r"'big.py' cannot be read \(the zip is damaged\)"):
        open_submission(src, tmp_path / "out")
    # Whatever happens, never more than the declared bytes reach the disk.
    assert not (tmp_path / "out" / "submission").exists()


def test_total_size_cap_is_enforced(tmp_path: Path) -> None:
    src = make_zip(tmp_path / "s.zip", {f"f{i}.txt": os.urandom(60_000) for i in range(5)})
    limits = IntakeLimits(max_total_bytes=200_000)
    with pytest.raises(IntakeError, match="add up to"):
        open_submission(src, tmp_path / "out", limits=limits)


def test_zip_of_a_zip_is_unwrapped_once(tmp_path: Path) -> None:
    inner = make_zip(tmp_path / "submission.zip", {"repo-main/cylinder_node.py": NODE})
    outer = make_zip(
        tmp_path / "outer.zip",
        {"submission.zip": inner.read_bytes(), "__MACOSX/._submission.zip": "x"},
    )
    ws = open_submission(outer, tmp_path / "out")
    assert ws.files == ["cylinder_node.py"]
    assert "unwrapped nested zip submission.zip" in ws.notes
    assert "unwrapped top folder repo-main/" in ws.notes
    assert ws.sha256 == hashlib.sha256(outer.read_bytes()).hexdigest()
    assert not (tmp_path / "out" / ".intake-tmp").exists()


def test_zip_of_zip_of_zip_is_unwrapped_only_once(tmp_path: Path) -> None:
    a = make_zip(tmp_path / "a.zip", {"node.py": NODE})
    b = make_zip(tmp_path / "b.zip", {"a.zip": a.read_bytes()})
    c = make_zip(tmp_path / "c.zip", {"b.zip": b.read_bytes()})
    ws = open_submission(c, tmp_path / "out")
    assert ws.files == []
    assert ("a.zip", "archive inside the submission (not unpacked)") in ws.skipped


def test_empty_zip(tmp_path: Path) -> None:
    src = make_zip(tmp_path / "s.zip", {})
    with pytest.raises(IntakeError, match="^the zip is empty$"):
        open_submission(src, tmp_path / "out")
    only_dirs = make_zip(tmp_path / "d.zip", {"repo-main/": ""})
    with pytest.raises(IntakeError, match="the zip is empty"):
        open_submission(only_dirs, tmp_path / "out2")


def test_not_a_zip(tmp_path: Path) -> None:
    src = tmp_path / "s.zip"
    src.write_bytes(b"this is not a zip")
    with pytest.raises(IntakeError, match="not a readable zip"):
        open_submission(src, tmp_path / "out")


def test_too_many_files_is_a_clear_error(tmp_path: Path) -> None:
    src = tmp_path / "many.zip"
    with zipfile.ZipFile(src, "w", zipfile.ZIP_STORED) as z:
        for i in range(10_000):
            z.writestr(f"f/{i}.txt", "")
    with pytest.raises(IntakeError, match="has 10000 files .* the limit is 5000"):
        open_submission(src, tmp_path / "out")


def test_big_mcap_is_skipped_without_being_read(tmp_path: Path) -> None:
    src = tmp_path / "s.zip"
    payload = os.urandom(4 * 1024 * 1024)
    with zipfile.ZipFile(src, "w", zipfile.ZIP_STORED) as z:
        z.writestr("cylinder_node.py", NODE)
        z.writestr("bags/rgbd_bag_0/rgbd_bag_0_0.mcap", payload)
        z.writestr("bags/rgbd_bag_0/metadata.yaml", "rosbag2_bagfile_information: {}")
    # Corrupt the bag's bytes: reading it would fail the CRC check, skipping it does not.
    data = bytearray(src.read_bytes())
    at = data.index(payload[:64])
    data[at + 1000] ^= 0xFF
    src.write_bytes(bytes(data))
    ws = open_submission(src, tmp_path / "out")
    assert (
        "bags/rgbd_bag_0/rgbd_bag_0_0.mcap",
        "ROS bag file (the grader supplies the recordings)",
    ) in ws.skipped
    assert ws.files == ["bags/rgbd_bag_0/metadata.yaml", "cylinder_node.py"]


def test_compressible_bag_is_skipped_not_refused(tmp_path: Path) -> None:
    src = tmp_path / "s.zip"
    with zipfile.ZipFile(src, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        z.writestr("node.py", NODE)
        z.writestr("rec/rec_0.db3", bytes(8 * 1024 * 1024))  # 8 MB of zeros: > 200:1
    ws = open_submission(src, tmp_path / "out")
    assert ws.files == ["node.py"]
    assert dict(ws.skipped)["rec/rec_0.db3"].startswith("ROS bag file")


def test_large_and_data_files_are_skipped(tmp_path: Path) -> None:
    src = make_zip(
        tmp_path / "s.zip",
        {
            "node.py": NODE,
            "notes.txt": os.urandom(6 * 1024 * 1024),
            "cloud.npy": os.urandom(2 * 1024 * 1024),
            "small.npy": os.urandom(100),
            "old.db3": "x",
        },
        compression=zipfile.ZIP_STORED,
    )
    ws = open_submission(src, tmp_path / "out")
    skipped = dict(ws.skipped)
    assert skipped["notes.txt"] == "larger than 5 MB (6 MB)"
    assert skipped["cloud.npy"] == "data file larger than 1 MB (2 MB)"
    assert "old.db3" in skipped
    assert ws.files == ["node.py", "small.npy"]


def test_non_ascii_names_survive(tmp_path: Path) -> None:
    src = tmp_path / "s.zip"
    with zipfile.ZipFile(src, "w") as z:
        z.writestr("nœud_cylindre.py", NODE)  # zipfile sets the UTF-8 flag
        z.writestr("PLACE.py", "x = 1\n")
    # A genuine cp437 name (old Windows tools): the bytes of "Ñandú", no UTF-8 flag.
    src.write_bytes(src.read_bytes().replace(b"PLACE", "Ñandú".encode("cp437")))
    infos = zipfile.ZipFile(src).infolist()
    assert infos[0].flag_bits & 0x800 and not infos[1].flag_bits & 0x800
    ws = open_submission(src, tmp_path / "out")
    assert ws.files == sorted(["nœud_cylindre.py", "Ñandú.py"])
    assert (ws.root / "nœud_cylindre.py").read_text() == NODE


def test_utf8_names_without_the_flag_are_repaired(tmp_path: Path) -> None:
    # What some macOS/Windows tools write: UTF-8 bytes, no UTF-8 flag.
    src = tmp_path / "s.zip"
    with zipfile.ZipFile(src, "w") as z:
        z.writestr("PLACEHOLDER_.py", "x = 1\n")
    data = src.read_bytes().replace(b"PLACEHOLDER_", "café_rosé".encode().ljust(12, b"_"))
    src.write_bytes(data)
    ws = open_submission(src, tmp_path / "out")
    assert ws.files == ["café_rosé_.py"]


def test_encrypted_entry_is_refused(tmp_path: Path) -> None:
    src = make_zip(tmp_path / "s.zip", {"a.py": "x"})
    data = bytearray(src.read_bytes())
    cd = data.rindex(b"PK\x01\x02")
    data[cd + 8] |= 0x1
    src.write_bytes(bytes(data))
    with pytest.raises(IntakeError, match="'a.py' is password-protected"):
        open_submission(src, tmp_path / "out")


def test_unsupported_file_type(tmp_path: Path) -> None:
    src = tmp_path / "s.tar.gz"
    src.write_bytes(b"\x1f\x8b")
    with pytest.raises(IntakeError, match="submit a .zip, a folder, a .py file"):
        open_submission(src, tmp_path / "out")
    with pytest.raises(IntakeError, match="does not exist"):
        open_submission(tmp_path / "missing.zip", tmp_path / "out")
