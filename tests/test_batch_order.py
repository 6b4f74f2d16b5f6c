"""The batch's start order: signs of slow code, an earlier run's times, the longest first."""

from __future__ import annotations

from pathlib import Path

import pytest
from batch_cases.cases import sources

from grader.batch.order import (
    TYPICAL_SECONDS,
    describe,
    expect,
    longest_first,
    slow_signs,
)
from grader.batch.similarity import submission_source
from grader.batch.state import Manifest

REPO = Path(__file__).resolve().parents[1]

CALLBACK = "class N:\n    def listener_callback(self, msg):\n"


@pytest.mark.parametrize("body, sign", [
    # FACTS.md: decoding point by point with struct.unpack into Python lists.
    ("        rows = []\n        for i in range(msg.width * msg.height):\n"
     "            rows.append(struct.unpack('fff', msg.data[i * 16:i * 16 + 12]))\n",
     "`struct.unpack` in a loop"),
    ("        pts = [p for p in struct.iter_unpack('ffff', msg.data)]\n", "in a loop"),
    ("        pts = np.array(list(point_cloud2.read_points(msg, skip_nans=True)))\n",
     "`point_cloud2.read_points` (a Python object a point)"),
    # ... or loop in Python per point for normals or clustering.
    ("        for i in range(len(pts_box)):\n            n[i] = np.linalg.svd(pts_box[i])[2]\n",
     "a Python loop over `pts_box`"),
    ("        normals = [self.normal(p) for p in self.points]\n",
     "a Python loop over `self.points`"),
    ("        time.sleep(4.0)\n", "`sleep`"),
    ("        while True:\n            pass\n", "a `while True` with no `break`"),
    # A break that leaves only the inner loop leaves the outer one endless.
    ("        while True:\n            for i in range(3):\n                break\n",
     "a `while True` with no `break`"),
    ("        while True:\n            def f():\n                return 1\n",
     "a `while True` with no `break`"),
])
def test_signs_of_slow_code(body: str, sign: str) -> None:
    found = slow_signs(CALLBACK + body)
    assert any(sign in s.text for s in found), found
    assert {s.kind for s in found} == {"hang" if "while" in sign else "slow"}


@pytest.mark.parametrize("body", [
    "        hdr = struct.unpack('I', msg.data[:4])\n",  # once, not a point at a time
    "        for it in range(self.iters):\n            pass\n",  # RANSAC iterations
    "        for c in clusters:\n            pass\n",
    "        while True:\n            if done():\n                break\n",
    "        while True:\n            return 1\n",
    "        while True:\n            raise StopIteration\n",
    "        pts = point_cloud2.read_points_numpy(msg)\n",  # one array, not a tuple a point
])
def test_no_sign_in_vectorised_code(body: str) -> None:
    assert slow_signs(CALLBACK + body) == []


def test_the_reference_and_the_example_submissions_show_no_sign() -> None:
    assert slow_signs((REPO / "reference" / "cylinder_node.py").read_text("utf-8")) == []
    src = sources()
    assert slow_signs(src["good"]) == [] and slow_signs(src["failing"]) == []
    # A callback that sleeps in a while True: a sleep (slow) and an endless loop.
    assert [s.kind for s in slow_signs(src["hanging"])] == ["slow", "hang"]


def test_signs_are_read_from_every_file_of_a_folder(tmp_path: Path) -> None:
    (tmp_path / "pkg").mkdir()
    (tmp_path / "node.py").write_text(sources()["good"], "utf-8")
    (tmp_path / "pkg" / "decode.py").write_text(
        "def decode(msg):\n    return [struct.unpack('f', msg.data[o:o + 4]) "
        "for o in range(0, len(msg.data), 16)]\n", "utf-8")
    assert [s.text for s in slow_signs(submission_source(tmp_path))] == [
        "`struct.unpack` in a loop"]


def test_an_earlier_runs_time_comes_first_then_the_rubrics_limits(tmp_path: Path) -> None:
    m = Manifest(tmp_path / "manifest.json")
    # An earlier run under another rubric (another job key): its own time is the slot less
    # what it waited on other grades' timing.
    m.record("b", {"job_key": "old", "seconds": 300.0, "held": 200.0})
    m.record("c", {"job_key": "old", "seconds": 700.0})
    m.record("d", {"job_key": "old", "seconds": "?"})  # unreadable: not a time
    keys = ["a", "b", "c", "d", "e", "hangs", "slow"]
    src = {k: "x = 1\n" for k in keys} | {"slow": CALLBACK + "        time.sleep(1)\n",
                                          "hangs": CALLBACK + "        while True:\n"
                                                              "            pass\n"}
    limits = {"submission_seconds": 600, "callback_seconds": 120}
    exp = expect(keys, Manifest(tmp_path / "manifest.json").entries, src, limits)
    assert exp["b"].seconds == 100.0 and exp["b"].source == "earlier run"
    assert exp["c"].seconds == 700.0
    typical = (100.0 + 700.0) / 2  # the median of the earlier runs
    assert exp["a"].seconds == typical and exp["a"].source == "typical"
    assert exp["d"].source == "typical"
    # Slow code spends the submission's whole time; an endless loop is stopped after the
    # first frame's limit.
    assert exp["slow"].seconds == 600.0 and exp["slow"].signs == ("`sleep`",)
    assert exp["hangs"].seconds == typical + 120.0 and exp["hangs"].source == "endless loop"
    assert longest_first(keys, exp) == ["c", "slow", "hangs", "a", "d", "e", "b"]
    assert describe(exp) == ("the longest expected first (2 by an earlier run's time, "
                             "1 with signs of slow code, 1 with an endless loop)")


def test_nothing_known_keeps_key_order() -> None:
    exp = expect(["b", "a"], {}, {"a": "", "b": "y = 2\n"})
    assert {e.seconds for e in exp.values()} == {TYPICAL_SECONDS}
    assert longest_first(["b", "a"], exp) == ["a", "b"]
    assert describe(exp) == "in key order (nothing known of their times)"


def test_short_limits_still_put_slow_code_first() -> None:
    # A small rubric's limits are below the typical time: all expect the same, ties broken
    # by kind.
    src = {"a": "x = 1\n", "b": CALLBACK + "        while True:\n            pass\n",
           "c": CALLBACK + "        time.sleep(1)\n"}
    exp = expect(["a", "b", "c"], {}, src, {"submission_seconds": 10, "callback_seconds": 0})
    assert longest_first(["a", "b", "c"], exp) == ["c", "b", "a"]


def test_a_hostile_file_of_deep_nesting_is_read_in_linear_time() -> None:
    # 300 KB of nested calls: a walk up from every call would be quadratic (ast-grep finds a
    # parent from the root). Counted, not timed: the work must not grow with the nesting.
    n = 20_000
    src = "x = " + "struct.unpack(" * n + "1" + ")" * n + "\n"
    assert slow_signs(src) == []  # none of them in a loop
    few = "".join("while True:\n    for p in pts:\n        struct.unpack(b)\n" for _ in range(150))
    assert [s.kind for s in slow_signs(few)] == ["slow", "slow", "hang"]
    # Thousands of loops: not a node written by hand; the nesting is not read.
    many = "".join("while True:\n    for p in pts:\n        struct.unpack(b)\n" for _ in range(5000))
    assert [s.text for s in slow_signs(many)] == ["a Python loop over `pts`"]
