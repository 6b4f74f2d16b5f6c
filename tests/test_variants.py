"""Example submissions graded end to end, each scored as tests/variants_expect.yaml says."""

from __future__ import annotations

import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
import yaml
from graderun import REPO, bags, grader, results, scores, small_rubric

sys.path.insert(0, str(REPO / "fixtures" / "submissions" / "variants"))
import make_variants  # noqa: E402

EXPECT = yaml.safe_load((Path(__file__).parent / "variants_expect.yaml").read_text())
DEFAULTS: dict[str, Any] = EXPECT["defaults"]
VARIANTS: dict[str, dict[str, Any]] = EXPECT["variants"]
FAST = [n for n, v in VARIANTS.items() if not v.get("slow", True)]
SLOW = [n for n in VARIANTS if n not in FAST]
PARALLEL = 2  # the machine has 2 cores, shared


def expected_scores(name: str) -> dict[str, Any]:
    return {**DEFAULTS["scores"], **(VARIANTS[name].get("scores") or {})}


def grade_all(names: list[str], tmp: Path) -> dict[str, dict[str, Any]]:
    """Build the variants and grade them, ``PARALLEL`` ``grader run`` subprocesses at a time."""
    rubric = small_rubric(tmp)
    bag_dirs: dict[tuple[str, ...], Path] = {}
    jobs = []
    for name in names:
        key = tuple(VARIANTS[name].get("bags") or DEFAULTS["bags"])
        if key not in bag_dirs:
            d = tmp / ("bags-" + "-".join(key))
            d.mkdir()
            bag_dirs[key] = bags(d, list(key))
        jobs.append((name, make_variants.build(name, tmp / "subs"), bag_dirs[key]))

    def one(job: tuple[str, Path, Path]) -> tuple[str, dict[str, Any]]:
        name, sub, bag_dir = job
        out = tmp / "out" / name
        t0 = time.monotonic()
        p = grader("run", str(sub), "--out", str(out), "--rubric", str(rubric), "--bags", str(bag_dir))
        doc = results(out) if (out / "results.json").is_file() else None
        return name, {"proc": p, "doc": doc, "seconds": time.monotonic() - t0,
                      "files": tmp / "subs" / name}

    with ThreadPoolExecutor(PARALLEL) as ex:
        return dict(ex.map(one, jobs))


def _selected(request, test_name: str, names: list[str]) -> list[str]:
    """The variants whose test was selected in this session (``-k`` picks a few)."""
    picked = {
        item.callspec.params["name"]
        for item in request.session.items
        if getattr(item, "originalname", None) == test_name and hasattr(item, "callspec")
    }
    return [n for n in names if n in picked]


@pytest.fixture(scope="module")
def fast_runs(request, tmp_path_factory):
    names = _selected(request, "test_variant", FAST)
    return grade_all(names, tmp_path_factory.mktemp("variants-fast"))


@pytest.fixture(scope="module")
def slow_runs(request, tmp_path_factory):
    names = _selected(request, "test_variant_slow", SLOW)
    return grade_all(names, tmp_path_factory.mktemp("variants-slow"))


def _score_ok(got: float, want: Any) -> bool:
    if isinstance(want, list):  # an inclusive range [lo, hi]
        return want[0] - 1e-6 <= got <= want[1] + 1e-6
    return abs(got - float(want)) <= 1e-6


def check_variant(name: str, run: dict[str, Any]) -> None:
    """Every expectation of one variant (see the header of variants_expect.yaml)."""
    exp = VARIANTS[name]
    p, doc = run["proc"], run["doc"]
    assert p.returncode == 0 and doc is not None, f"{name}: exit {p.returncode}\n{p.stderr[-3000:]}"
    extra = doc["extra_data"]
    assert extra["grader_fault"] is False
    got = scores(doc)
    want = expected_scores(name)
    assert set(got) == set(want)
    by_check = {t["tags"][1]: t for t in doc["tests"]}
    wrong = {
        k: (got[k], want[k], by_check[k]["output"][:800])
        for k in want
        if not _score_ok(got[k], want[k])
    }
    assert not wrong, f"{name}: scores differ (got, expected, output): {wrong}"
    # The total is the sum of the tests plus the deductions, never below 0.
    deductions = extra["deductions"]
    points = sum(d["points"] for d in deductions)
    assert doc["score"] == pytest.approx(max(0.0, sum(got.values()) + points), abs=1e-6)
    assert points == pytest.approx(float(exp.get("deduction", 0.0)))
    assert len(deductions) == (1 if exp.get("deduction") else 0), deductions
    found = [e for d in deductions for e in d["evidence"]]
    for ev in exp.get("evidence", []):
        assert any(
            all(str(v) in str(e.get(k)) for k, v in ev.items()) for e in found
        ), f"{name}: no deduction evidence like {ev} in {found}"
    for e in found:
        if e.get("source") == "static scan":
            # The evidence points at the student's own line.
            lines = (run["files"] / e["file"]).read_text().splitlines()
            assert e["text"].strip() == lines[e["line"] - 1].strip(), e
    for check, phrases in (exp.get("output") or {}).items():
        text = doc["output"] if check == "run" else by_check[check]["output"]
        for phrase in phrases:
            assert phrase in text, f"{name}: {phrase!r} not in the {check} output:\n{text}"
    for check, phrases in (exp.get("not_output") or {}).items():
        text = doc["output"] if check == "run" else by_check[check]["output"]
        for phrase in phrases:
            assert phrase not in text, f"{name}: {phrase!r} in the {check} output:\n{text}"
    for check, phrases in (exp.get("interpretations") or {}).items():
        text = yaml.safe_dump(by_check[check]["extra_data"]["interpretations"], width=10_000)
        for phrase in phrases:
            assert phrase in text, f"{name}: {phrase!r} not in {check} interpretations:\n{text}"
    review = yaml.safe_dump(extra["review"], width=10_000)
    for phrase in exp.get("review", []):
        assert phrase in review, f"{name}: {phrase!r} not in review:\n{review}"
    for phrase in exp.get("not_review", []):
        assert phrase not in review, f"{name}: {phrase!r} in review:\n{review}"
    if "graded_file" in exp:
        assert extra["graded_file"] == exp["graded_file"]
    if "frames_ok" in exp:
        assert f"processed {exp['frames_ok']} frames without an error" in doc["output"]


@pytest.mark.parametrize("name", FAST)
def test_variant(name, fast_runs):
    check_variant(name, fast_runs[name])


@pytest.mark.slow
@pytest.mark.parametrize("name", SLOW)
def test_variant_slow(name, slow_runs):
    check_variant(name, slow_runs[name])


def test_every_variant_has_an_expectation_and_builds(tmp_path):
    assert set(VARIANTS) == set(make_variants.BY_NAME)
    for name in VARIANTS:
        assert VARIANTS[name].get("why"), name
        sub = make_variants.build(name, tmp_path)
        assert sub.exists()


def test_an_edit_that_no_longer_applies_fails_loudly(tmp_path):
    v = make_variants.Variant("broken", "", edits=(make_variants.Edit("no such text", "x"),))
    with pytest.raises(make_variants.VariantError, match="expected 1 of 'no such text'"):
        make_variants.variant_source(v)
    scoped = make_variants.Edit("return None", "return 0", count=1, within="box_filter")
    with pytest.raises(make_variants.VariantError, match="in box_filter"):
        make_variants.apply_edit(make_variants.REFERENCE.read_text(), scoped, "x")
