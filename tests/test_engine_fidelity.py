"""Every variant and corpus case grades the same on the stand-in and on real rclpy (Jazzy)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import fidelity
import pytest
import yaml
from graderun import REPO, bags, grader, results, small_rubric

from grader.sandbox import engines

FIDELITY = Path(fidelity.__file__)
DOCS = REPO / "docs" / "engines.md"
CASES = [f"{k}/{n}" for k, n in fidelity.cases()]
LANES = 2  # the machine has 2 cores, shared
# Per case (both engines) on a loaded 2-core machine, with room for the hang cases' limits.
CASE_BOUND = 180

# Skipped on a developer's machine without the [ros] extra; CI installs it, so there a missing
# rclpy fails instead of leaving the fidelity step green with nothing run.
needs_rclpy = pytest.mark.skipif(engines.rclpy_missing() is not None and not os.environ.get("CI"),
                                 reason=f"real rclpy is not installed ({engines.rclpy_missing()}); "
                                        f"{engines.INSTALL_HINT} enables this test")


def _selected(request, test_name: str) -> list[str]:
    """The cases whose test was selected in this session (``-k`` picks a few)."""
    picked = {item.callspec.params["case"] for item in request.session.items
              if getattr(item, "originalname", None) == test_name and hasattr(item, "callspec")}
    return [c for c in CASES if c in picked]


@pytest.fixture(scope="module")
def runs(request, tmp_path_factory) -> dict[str, dict[str, Any]]:
    """Each selected case's two summaries, ``LANES`` processes each running its share in turn."""
    picked = _selected(request, "test_engines_agree")
    out = tmp_path_factory.mktemp("fidelity")
    lanes = [picked[i::LANES] for i in range(LANES)]
    t0 = time.monotonic()
    procs = [subprocess.Popen([sys.executable, str(FIDELITY), str(out), *lane], cwd=REPO,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
             for lane in lanes if lane]
    try:
        logs = [p.communicate(timeout=CASE_BOUND * max(1, len(picked)))[0] for p in procs]
    finally:
        for p in procs:  # a timed-out or interrupted session leaves no lane running
            if p.poll() is None:
                p.kill()
                p.wait()
    seconds = time.monotonic() - t0
    docs = {}
    for case in picked:
        f = out / f"{case.replace('/', '__')}.json"
        docs[case] = json.loads(f.read_text("utf-8")) if f.is_file() else {
            "harness_error": "no result: " + b"\n".join(logs).decode("utf-8", "replace")[-3000:]}
    print(f"\nfidelity: {len(picked)} cases on both engines in {seconds:.0f} s")
    return docs


@needs_rclpy
@pytest.mark.slow
# The first case's time includes the fixture, which runs every case (the session's 600 s
# timeout is per test).
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("case", CASES)
def test_engines_agree(runs, case):
    doc = runs[case]
    assert "harness_error" not in doc, doc.get("traceback") or doc["harness_error"]
    assert "intake_error" not in doc, doc["intake_error"]
    if "not_run" in doc:  # e.g. a file that is not UTF-8: graded as nothing, on no engine
        pytest.skip(f"the grader runs no node for this case ({doc['not_run']})")
    diffs = fidelity.differences(doc["standin"], doc["rclpy"])
    left, stale = fidelity.unexplained(case, diffs, fidelity.known_differences())
    shown = "\n".join(f"  {p}: stand-in {a!r} / rclpy {b!r}" for p, a, b in left[:20])
    assert not left, f"{case}: the engines disagree (fix the stand-in or document it):\n{shown}"
    assert not stale, f"{case}: documented differences no longer seen, remove them: {stale}"


# The lag point, compared on its own: measured time on full-resolution frames, each engine
# timing the reference on itself. A fast node and one that falls behind (per-point Python
# decoding, whose cost is the interpreter's on either engine).
LAG_SLOW = "bug_struct_decode"
# How far the two engines' times may differ: one run each, on a shared, loaded machine.
LAG_FACTOR = 2.5


def _lag(doc: dict[str, Any]) -> tuple[float, float, float | None]:
    """(score, student median, reference median) of the lag check in a results.json.

    The reference median is None when the reference was not timed (the node earned the full
    point on its raw times).
    """
    import statistics

    test = next(t for t in doc["tests"] if "lag" in t["tags"])
    d = test["extra_data"]["details"]
    ref = d.get("reference_durations")
    return (float(test["score"]), statistics.median(d["durations"]),
            statistics.median(ref) if ref else None)


@needs_rclpy
@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_lag_point_agrees(tmp_path):
    import make_variants

    subs = {"reference": REPO / "reference" / "cylinder_node.py",
            LAG_SLOW: make_variants.build(LAG_SLOW, tmp_path / "subs")}
    rubric = small_rubric(tmp_path, timing_frames=2)
    bag_dir = bags(tmp_path, ["rgbd_bag_0"])
    got: dict[tuple[str, str], tuple[float, float, float]] = {}
    for name, sub in subs.items():
        for engine in fidelity.ENGINES:
            out = tmp_path / f"out-{name}-{engine}"
            p = grader("run", str(sub), "--out", str(out), "--rubric", str(rubric), "--bags",
                       str(bag_dir), "--engine", engine)
            assert p.returncode == 0, p.stderr[-3000:]
            doc = results(out)
            assert doc["extra_data"]["engine"]["name"] == engine
            got[name, engine] = _lag(doc)
    print("\nlag (score, median s, reference median s):", got)
    # The reference keeps up on both engines; the slow node does not, on either.
    assert got["reference", "standin"][0] == got["reference", "rclpy"][0] == 1.0
    assert got[LAG_SLOW, "standin"][0] <= 0.5 and got[LAG_SLOW, "rclpy"][0] <= 0.5
    # The reference's own time (decoding, Humble's per-byte check of every published cloud) is
    # alike on both engines, and so is how much slower than it the slow node is.
    # (Graded as a submission the reference earns the full point untimed: its own median is
    # its reference time.)
    ref = [got["reference", e][1] for e in fidelity.ENGINES]
    assert max(ref) / min(ref) < LAG_FACTOR, ref
    rel = [got[LAG_SLOW, e][1] / got[LAG_SLOW, e][2] for e in fidelity.ENGINES]
    assert max(rel) / min(rel) < LAG_FACTOR, rel


# -- the harness itself (no rclpy needed) ----------------------------------------------------

def test_differences_names_each_leaf():
    a = {"frames": {"b/0": {"markers": [["viz", "c", 0, [0.1, 0.2, 1.0]]]}},
         "scores": {"markers": 0.5}}
    b = {"frames": {"b/0": {"markers": [["viz", "c", 0, [0.1, 0.2, 1.1]]]}},
         "scores": {"markers": 0.5, "pink": 1.0}}
    diffs = fidelity.differences(a, b)
    assert [d[0] for d in diffs] == ["/frames/b/0/markers", "/scores/pink"]
    assert fidelity.differences(a, json.loads(json.dumps(a))) == []


def test_unexplained_splits_known_and_stale():
    known = {"variant/x": [{"paths": ["/probes/*/error", "/scores/never"], "reason": "r"}]}
    diffs = [("/probes/hsv/error", 1, 2), ("/scores/pink", 0, 1)]
    left, stale = fidelity.unexplained("variant/x", diffs, known)
    assert left == [("/scores/pink", 0, 1)]
    assert stale == ["/scores/never"]
    known["variant/x"][0]["intermittent"] = True
    assert fidelity.unexplained("variant/x", [], known) == ([], [])


def test_known_differences_are_documented():
    """Every case tests/fidelity_known.yaml excuses is named, with its reason, in docs/engines.md."""
    known = fidelity.known_differences()
    text = DOCS.read_text("utf-8")
    cases = set(CASES)
    for case, entries in known.items():
        assert case in cases, f"{case}: not a fidelity case"
        assert f"`{case}`" in text, f"{case}: missing from {DOCS.name}"
        for e in entries:
            assert e.get("reason") and e.get("paths"), f"{case}: an entry needs paths and a reason"
            # A grade must agree across engines: no entry may excuse a score.
            assert not any(p.startswith("/scores") or p in ("*", "/*") for p in e["paths"]), case


def test_every_case_is_listed_once():
    assert len(CASES) == len(set(CASES))
    doc = yaml.safe_load((REPO / "tests" / "variants_expect.yaml").read_text("utf-8"))
    assert {f"variant/{n}" for n in doc["variants"]} <= set(CASES)
    corpus = REPO / "tests" / "corpus"
    for kind in fidelity.CORPUS_KINDS:
        for p in (corpus / kind).glob("*.py"):
            assert f"{kind}/{p.stem}" in CASES
    assert all(re.fullmatch(r"(variant|broken|hostile)/\w+", c) for c in CASES)
