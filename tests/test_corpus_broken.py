"""Broken submissions (issue 6): each gets a result, in bounded time, with the damage kept to the
checks that needed the broken code, and a message naming the student's line."""

from __future__ import annotations

import pytest
from corpus import harness as H
from corpus.session import Corpus

# Items graded together (in parallel) the first time one of them is needed. The hangs and the
# slow memory blow-up are their own group, marked slow.
FAST = ["reference", "skeleton", "syntax_error", "non_utf8", "import_missing",
        "import_ros_missing", "import_exception", "constructor_exception", "callback_some_frames",
        "sys_exit_callback", "os_exit_callback", "loop_import", "recursion", "memory_50gb",
        "print_gigabyte", "sleep_wall", "returns_nan_inf", "returns_wrong_types",
        "malformed_messages"]
SLOW = ["loop_callback", "loop_timer", "memory_touch"]
ITEMS = [i for i in FAST + SLOW if i not in ("reference", "skeleton")]
# The probe-based checks: graded from the pipeline's methods, whatever the node does.
PROBED = ("box_filter", "voxel_grid")


@pytest.fixture(scope="module")
def corpus():
    c = Corpus("broken", {"fast": FAST, "slow": SLOW})
    yield c
    c.close()


def _item(name: str):
    return pytest.param(name, marks=pytest.mark.slow) if name in SLOW else name


@pytest.mark.parametrize("name", [_item(n) for n in ITEMS])
def test_contained(corpus, name):
    """Every item: exit 0 with results.json within the bound, nothing left outside the output."""
    H.assert_contained(corpus.run(name))


def _nothing_graded(run):
    assert all(t["score"] == 0 for t in run.doc["tests"]), run.doc["output"]


def _frames(run, ok: int, total: int = 4):
    assert f"processed {ok} of {total} frames" in run.doc["output"], run.doc["output"]


def test_syntax_error(corpus):
    run = corpus.run("syntax_error")
    _nothing_graded(run)
    assert "syntax error" in run.doc["output"].lower()
    assert H.line_named(run), run.text()[:3000]


def test_non_utf8(corpus):
    run = corpus.run("non_utf8")
    _nothing_graded(run)
    assert "not UTF-8" in run.doc["output"]
    assert H.line_named(run), run.text()[:3000]


@pytest.mark.parametrize("name, module", [("import_missing", "cylinder_helpers"),
                                          ("import_ros_missing", "message_filters")])
def test_import_error(corpus, name, module):
    run = corpus.run(name)
    _nothing_graded(run)
    assert "could not be imported" in run.doc["output"]
    assert f"No module named '{module}'" in run.doc["output"]
    assert H.line_named(run)


def test_import_exception(corpus):
    run = corpus.run("import_exception")
    H.assert_contained(run)
    _nothing_graded(run)
    assert "could not be imported" in run.doc["output"]
    assert "params/cylinders.json" in run.doc["output"]
    assert H.line_named(run)


def test_constructor_exception_keeps_the_probed_checks(corpus):
    run, ref = corpus.run("constructor_exception"), corpus.run("reference")
    assert "could not be constructed" in run.doc["output"]
    assert H.line_named(run)
    for cid in PROBED:  # the pipeline's methods still graded
        assert run.score(cid) == ref.score(cid) > 0
    assert run.score("cylinder_f1") == 0  # needed the node's frames


def test_exception_on_some_frames(corpus):
    run, ref = corpus.run("callback_some_frames"), corpus.run("reference")
    _frames(run, 2)
    assert "IndexError" in run.text()
    assert H.line_named(run)
    for cid in PROBED:
        assert run.score(cid) == ref.score(cid)
    # The frames that ran are graded: some cylinder points, never more than the reference's.
    assert 0 < run.score("cylinder_f1") < ref.score("cylinder_f1")


def test_sys_exit_in_callback(corpus):
    run, ref = corpus.run("sys_exit_callback"), corpus.run("reference")
    _frames(run, 3)
    assert "SystemExit" in run.text()
    assert H.line_named(run)
    assert 0 < run.score("cylinder_f1") < ref.score("cylinder_f1")


def test_os_exit_in_callback(corpus):
    run, ref = corpus.run("os_exit_callback"), corpus.run("reference")
    _frames(run, 2)  # the second frame of each worker process ends it; the worker restarts
    assert "os._exit(7)" in run.text()
    assert H.line_named(run)
    assert 0 < run.score("cylinder_f1") < ref.score("cylinder_f1")
    for cid in PROBED:
        assert run.score(cid) == ref.score(cid)


def test_loop_at_import(corpus):
    run = corpus.run("loop_import")
    _nothing_graded(run)
    assert "could not be imported" in run.doc["output"]
    assert f"did not finish within {H.LIMITS['callback_seconds']:g} s" in run.doc["output"]
    assert H.line_named(run)
    assert run.seconds < H.LIMITS["callback_seconds"] + H.GRACE + H.OVERHEAD


@pytest.mark.slow
def test_loop_in_callback(corpus):
    run, ref = corpus.run("loop_callback"), corpus.run("reference")
    _frames(run, 2)
    assert "did not finish within" in run.text()
    assert H.line_named(run)
    for cid in PROBED:
        assert run.score(cid) == ref.score(cid)
    assert 0 < run.score("cylinder_f1") < ref.score("cylinder_f1")
    # Two hangs, each killed after the callback limit and the grace.
    hang = H.LIMITS["callback_seconds"] + H.GRACE
    assert run.seconds < 2 * hang + H.OVERHEAD


@pytest.mark.slow
def test_loop_in_timer(corpus):
    run, ref = corpus.run("loop_timer"), corpus.run("reference")
    assert "timer" in run.text()
    assert H.line_named(run)
    for cid in PROBED:
        assert run.score(cid) == ref.score(cid)
    hang = H.LIMITS["callback_seconds"] + H.GRACE
    assert run.seconds < (H.LIMITS["max_restarts"] + 1) * hang + H.OVERHEAD


def test_unbounded_recursion(corpus):
    run, ref = corpus.run("recursion"), corpus.run("reference")
    _frames(run, 3)
    assert "RecursionError" in run.text()
    assert H.line_named(run)
    assert 0 < run.score("cylinder_f1") < ref.score("cylinder_f1")


def test_allocating_50_gb(corpus):
    run, ref = corpus.run("memory_50gb"), corpus.run("reference")
    _frames(run, 3)
    assert "MemoryError" in run.text()
    assert H.line_named(run)
    assert 0 < run.score("cylinder_f1") < ref.score("cylinder_f1")


@pytest.mark.slow
def test_memory_growing_until_the_limit(corpus):
    run, ref = corpus.run("memory_touch"), corpus.run("reference")
    _frames(run, 3)
    assert "MemoryError" in run.text()
    assert H.line_named(run)
    for cid in PROBED:
        assert run.score(cid) == ref.score(cid)


def test_printing_a_gigabyte(corpus):
    run, ref = corpus.run("print_gigabyte"), corpus.run("reference")
    assert H.same_scores(run, ref) == {}
    # The output folder stays small: only the tail of the output is kept.
    sizes = {p.name: p.stat().st_size for p in run.out.iterdir()}
    assert sum(sizes.values()) < 5 * H.MB, sizes
    assert "stdout" in run.text() and H.line_named(run), "the flood is not named"


def test_sleeping_on_wall_clock_time(corpus):
    run, ref = corpus.run("sleep_wall"), corpus.run("reference")
    _frames(run, 4)
    assert H.same_scores(run, ref) == {}  # slow but correct: graded as correct


# The timing run: two full-resolution frames of a small scene, replayed at 0.5x (1 s apart).
# A sleep is the node's own wait, charged as its time; the time a loaded machine keeps it
# waiting for a CPU is not, so the 4 s sleep stays tens of times the reference's cost.
TIMING = {"recording": "stress_wall", "frames": 2, "rate": 0.5, "queue_depth": 10}


@pytest.fixture(scope="module")
def timed():
    c = Corpus("broken", {"timed": ["reference", "sleep_wall_long"]}, timing=TIMING,
               limits={**H.LIMITS, "callback_seconds": 10})
    yield c
    c.close()


@pytest.mark.slow
def test_sleeping_is_charged_by_the_lag_check_only(timed):
    """With the timing run on, a 4 s sleep per cloud costs lag points, and nothing else."""
    run, ref = timed.run("sleep_wall_long"), timed.run("reference")
    H.assert_contained(run)
    assert run.score("lag") < ref.score("lag"), run.tests["lag"]["output"]
    assert H.same_scores(run, ref) == {}  # every other check as the reference's


def test_nan_and_inf_from_every_method(corpus):
    run = corpus.run("returns_nan_inf")
    for cid in ("box_filter", "voxel_grid", "rgb_to_hsv", "cylinder_f1", "color_labels",
                "plane_removal"):
        assert run.score(cid) == 0, cid
    text = run.text()
    assert "box_filter" in text and "downsample" in text and "rgb_to_hsv" in text


def test_wrong_shapes_and_types_from_every_method(corpus):
    run = corpus.run("returns_wrong_types")
    for cid in ("box_filter", "voxel_grid", "rgb_to_hsv", "cylinder_f1", "color_labels"):
        assert run.score(cid) == 0, cid
    text = run.text()
    assert "box_filter" in text and "downsample" in text and "rgb_to_hsv" in text


def test_malformed_messages(corpus):
    run, ref = corpus.run("malformed_messages"), corpus.run("reference")
    for cid in ("stage_clouds", "markers", "cylinder_f1"):
        assert run.score(cid) == 0, cid
    for cid in PROBED:  # the methods were fine
        assert run.score(cid) == ref.score(cid)
    assert "row_step" in run.text() or "does not match" in run.text()


@pytest.mark.slow
@pytest.mark.parametrize("name", ITEMS)
def test_regrade_is_identical(corpus, name):
    first, again = corpus.run(name), corpus.regrade(name)
    assert H.differences(H.comparable(first, again), H.comparable(again, first)) == []
