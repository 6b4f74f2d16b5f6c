"""The grade's spill: large arrays kept in files and mapped, equal to what they replace."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from grader import spill
from grader.recordings.decoded import FrameTruth
from grader.recordings.model import Cloud
from grader.spill import Spill, SpillDict, is_mapped, spilling


@dataclass
class Holder:
    a: np.ndarray
    b: np.ndarray
    more: dict = field(default_factory=dict)


def test_array_is_an_equal_mapping(tmp_path: Path) -> None:
    s = Spill(tmp_path / "s")
    rng = np.random.default_rng(0)
    for a in (rng.normal(size=(100_000, 3)).astype(np.float32),
              rng.integers(0, 9, size=(300_000,), dtype=np.int16),
              np.asfortranarray(rng.normal(size=(500, 300))),
              rng.normal(size=(1000, 300))[:, ::2]):  # not contiguous: a contiguous copy
        got = s.array(a)
        assert is_mapped(got) and not is_mapped(a)
        assert got.dtype == a.dtype and got.shape == a.shape
        assert np.array_equal(got, a)
        assert type(got) is np.ndarray  # not np.memmap: results of numpy ops stay plain
    assert s.bytes > 0 and len(list((tmp_path / "s").iterdir())) == 4


def test_writes_stay_private(tmp_path: Path) -> None:
    s = Spill(tmp_path / "s")
    a = np.arange(200_000, dtype=np.int64)
    got = s.array(a)
    got[:10] = -1  # copy-on-write: allowed, as on the array it replaced
    assert got[0] == -1 and a[0] == 0
    again = np.load(next((tmp_path / "s").iterdir()))
    assert again[0] == 0  # the file is untouched


def test_small_and_read_only_arrays(tmp_path: Path) -> None:
    s = Spill(tmp_path / "s")
    small = np.zeros(10)
    assert s.array(small) is small
    ro = np.zeros(100_000)
    ro.flags.writeable = False
    got = s.array(ro)
    assert is_mapped(got) and not got.flags.writeable
    assert s.array(got) is got  # mapped already: not written again


def test_keep_walks_objects_and_keeps_aliases(tmp_path: Path) -> None:
    s = Spill(tmp_path / "s")
    a = np.ones(100_000)
    h = Holder(a, a, {"x": (a, np.zeros(3)), "y": [np.full(70_000, 2.0)]})
    out = s.keep(h)
    assert out is h  # changed in place: every holder of the object sees the mappings
    assert is_mapped(h.a) and h.a is h.b  # one array reached twice: one file, one mapping
    assert h.more["x"][0] is h.a and not is_mapped(h.more["x"][1])
    assert is_mapped(h.more["y"][0]) and np.array_equal(h.more["y"][0], np.full(70_000, 2.0))
    assert len(list((tmp_path / "s").iterdir())) == 2


def test_spill_dict_only_spills_while_a_grade_spills(tmp_path: Path) -> None:
    d = SpillDict()
    d["a"] = np.ones(100_000)
    assert not is_mapped(d["a"])
    with spilling(tmp_path) as sp:
        assert spill.active() is sp
        d["b"] = np.ones(100_000)
        d.setdefault("c", (np.ones(100_000),))
        assert is_mapped(d["b"]) and is_mapped(d["c"][0])
        folder = sp.folder
        assert folder.stat().st_mode & 0o077 == 0  # private
    assert spill.active() is None and not folder.exists()
    assert float(d["b"].sum()) == 100_000.0  # still readable after the folder went


def test_frame_truth_derived_spills(tmp_path: Path) -> None:
    xyz = np.zeros((50_000, 3), np.float32)
    ft = FrameTruth(0, 0, Cloud(xyz, None, 1, 50_000), None)
    with spilling(tmp_path):
        ft.derived["k"] = np.arange(100_000)
        assert is_mapped(ft.derived["k"])


def test_a_full_grade_keeps_its_arrays_mapped(tmp_path: Path) -> None:
    """A real (bundled-recording) grade: input clouds, published clouds and the checks'
    per-frame arrays are all file mappings, not heap, on a first grade (cold caches)."""
    from grader.options import GradeOptions
    from grader.rubric import load_rubric
    from grader.run import grade

    pytest.importorskip("yaml")
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from graderun import REFERENCE, small_rubric

    rubric = load_rubric(str(small_rubric(tmp_path)))
    opts = GradeOptions(submission=REFERENCE, out=tmp_path / "out", rubric=rubric, quick=True,
                        frame_cache=tmp_path / "frames")
    g = grade(opts)
    assert not g.grader_fault and g.results["score"] > 0
    truths = g.context["truths"]
    frames = [ft for rt in truths.values() for ft in rt.frames]
    assert frames and all(is_mapped(ft.cloud.xyz) and is_mapped(ft.plane_index)
                          for ft in frames if ft.truth is not None)
    clouds = [pc for rec in g.evidence.recordings.values() for fr in rec.frames
              for pc in fr.clouds if pc.cloud is not None and pc.cloud.xyz.nbytes >= spill.MIN_BYTES]
    assert clouds and all(is_mapped(pc.cloud.xyz) for pc in clouds)
    derived = [v for ft in frames for v in ft.derived.values()]
    boxes = [v for v in derived if type(v).__name__ == "BoxView"]
    assert boxes and all(is_mapped(b.xyz) for b in boxes if b.xyz.nbytes >= spill.MIN_BYTES)
