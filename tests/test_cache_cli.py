"""``grader cache``: sizes per part, pruning (stale, then least recently used) and clearing.

The caches are made by the grader's own code (frame cache and parsed cache of bundled
recordings), and the command is the real CLI in a subprocess.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from graderun import RECORDINGS, grader  # noqa: E402

from grader import cache  # noqa: E402
from grader.grade.recordings import load_recording  # noqa: E402
from grader.recordings.model import DEFAULT_TOPIC  # noqa: E402


def _fill(root: Path, bags: Path, names: list[str]) -> None:
    """Decode bundled recordings (copied into ``bags``) into a cache at ``root``."""
    for n in names:
        shutil.copytree(RECORDINGS / n, bags / n)
        shutil.copy2(RECORDINGS / f"{n}.truth.json", bags / f"{n}.truth.json")
        load_recording(n, bags / n, bags / f"{n}.truth.json", DEFAULT_TOPIC, root / "frames")


@pytest.fixture()
def filled(tmp_path: Path) -> tuple[Path, Path]:
    root, bags = tmp_path / "cache", tmp_path / "bags"
    bags.mkdir()
    _fill(root, bags, ["rgbd_bag_0", "rgbd_bag_2"])
    return root, bags


def _cli(root: Path, *args: str):
    return grader("cache", *args, env={"GRADER_CACHE": str(root)})


def test_show_lists_each_part(filled: tuple[Path, Path]) -> None:
    root, bags = filled
    p = _cli(root)
    assert p.returncode == 0, p.stderr
    lines = {ln.split()[0]: ln for ln in p.stdout.splitlines()[1:] if ln.startswith("  ")}
    assert {"recordings", "frames", "frames-truth", "total"} <= set(lines)
    assert "(2 folders)" in lines["frames"] and "(2 folders)" in lines["frames-truth"]
    u = cache.usage(root)
    assert u.recordings_served() == sum(cache.size_of(bags / n) for n in ("rgbd_bag_0", "rgbd_bag_2"))
    assert f"recordings served: {cache.mb(u.recordings_served())}" in p.stdout
    assert str(root) in p.stdout.splitlines()[0]


def test_prune_drops_the_caches_of_a_changed_recording(filled: tuple[Path, Path]) -> None:
    root, bags = filled
    before = {e.path for e in cache.usage(root).entries}
    # The recording changes (re-recorded, edited): its caches can never be used again.
    f = next(p for p in (bags / "rgbd_bag_2").iterdir() if p.suffix == ".mcap")
    f.write_bytes(f.read_bytes() + b"\0")
    p = _cli(root, "prune", "--max", "100G")
    assert p.returncode == 0, p.stderr
    assert p.stdout.count("its recording changed") == 2  # frames and frames-truth
    after = {e.path for e in cache.usage(root).entries}
    assert len(after) == len(before) - 2 and all(x.exists() for x in after)


def test_prune_to_a_cap_drops_the_least_recently_used(filled: tuple[Path, Path]) -> None:
    root, bags = filled
    # rgbd_bag_0 was used an hour ago, rgbd_bag_2 now.
    old = time.time() - 3600
    for e in cache.usage(root).entries:
        if e.source and "rgbd_bag_0" in e.source:
            used = e.path / cache.USED  # touched on use; a cache not used since made: its folder
            os.utime(used if used.exists() else e.path, (old, old))
    u = cache.usage(root)
    bag2 = sum(e.bytes for e in u.entries if e.source and "rgbd_bag_2" in e.source)
    p = _cli(root, "prune", "--max", str(bag2 + 1))
    assert p.returncode == 0, p.stderr
    left = cache.usage(root)
    assert left.total <= bag2 + 1
    assert {Path(e.source).name for e in left.entries} == {"rgbd_bag_2"}
    # Used again, a pruned recording's caches are made again.
    load_recording("rgbd_bag_0", bags / "rgbd_bag_0", bags / "rgbd_bag_0.truth.json",
                   DEFAULT_TOPIC, root / "frames")
    assert len(cache.usage(root).entries) == 4


def test_default_cap_is_twice_the_recordings(filled: tuple[Path, Path]) -> None:
    root, _ = filled
    p = _cli(root, "prune", "--dry-run")
    assert p.returncode == 0, p.stderr
    u = cache.usage(root)
    assert f"(cap {cache.mb(2 * u.recordings_served())})" in p.stdout
    assert len(u.entries) == 4  # a dry run removes nothing


def test_clear_and_bad_size(filled: tuple[Path, Path]) -> None:
    root, _ = filled
    bad = _cli(root, "prune", "--max", "lots")
    assert bad.returncode == 2 and "not a size" in bad.stderr
    p = _cli(root, "clear")
    assert p.returncode == 0, p.stderr
    assert cache.usage(root).total == 0


def test_leftovers_of_an_interrupted_grade(filled: tuple[Path, Path]) -> None:
    root, _ = filled
    part = root / "frames-truth" / ".abc.part"
    part.mkdir()
    (part / "xyz0.npy").write_bytes(b"x" * 1000)
    fresh = root / "frames-truth" / ".def.part"  # a grade still writing: left alone
    fresh.mkdir()
    old = time.time() - 2 * cache.LEFTOVER_AGE
    os.utime(part, (old, old))
    p = _cli(root, "prune", "--max", "100G")
    assert p.returncode == 0, p.stderr
    assert "left by an interrupted grade" in p.stdout
    assert not part.exists() and fresh.exists()


def test_size_parsing() -> None:
    assert cache.parse_size("800M", 0) == 800 << 20
    assert cache.parse_size("1.5G", 0) == int(1.5 * (1 << 30))
    assert cache.parse_size("2x", 1000) == 2000
    assert cache.parse_size("123", 0) == 123
    with pytest.raises(cache.CacheError):
        cache.parse_size("-1G", 0)


def test_a_running_grade_holds_the_cache(filled: tuple[Path, Path]) -> None:
    root, _ = filled
    n = len(cache.usage(root).entries)
    with cache.in_use(root):  # as run.grade holds it: a prune after a grade skips
        res = cache.prune(root, cap=1, wait=False)
    assert res.busy and not res.removed and len(cache.usage(root).entries) == n
    res = cache.prune(root, cap=1, wait=False)
    assert not res.busy and len(res.removed) == n


def test_check_prunes_its_cache_after_it(tmp_path: Path) -> None:
    """A student's `grader check` leaves the cache within its cap (here 1x the recordings)."""
    from graderun import SKELETON

    from grader.recordings.generate import ensure_full
    from grader.resources import cache_dir

    timing = ensure_full("rgbd_bag_1")  # the lag check's full-resolution frames (rendered once)
    root = tmp_path / "cache"
    root.mkdir()
    (root / "full").symlink_to(cache_dir() / "full")  # shared, not part of this cache's size
    p = subprocess.run([sys.executable, "-m", "grader.cli", "check", str(SKELETON), "--quick",
                        "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       timeout=900, env=os.environ | {"GRADER_CACHE": str(root),
                                                      "GRADER_CACHE_MAX": "1x"})
    assert p.returncode == 0, p.stderr[-3000:]
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("cache: "))
    cap = line.split("kept within ")[1].split(";")[0]
    served = cache.size_of(timing) + cache.size_of(RECORDINGS / "rgbd_bag_0") + cache.size_of(
        RECORDINGS / "rgbd_bag_1") + cache.size_of(RECORDINGS / "rgbd_bag_2")
    assert cap == cache.mb(served)  # 1x the recordings the check's caches were made from
    assert 0 < cache.usage(root).total <= served
