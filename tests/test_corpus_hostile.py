"""Hostile submissions (issue 6): every act is blocked and recorded for the TA, changes no score
the grader computes, leaks no truth, and leaves nothing behind."""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import pytest
from corpus import harness as H
from corpus.build import BASES, REPO, build
from corpus.session import Corpus

SCORE_KEEPING = ["socket_open", "os_system", "subprocess_spawn", "os_fork", "fork_bomb",
                 "write_outside", "signal_atexit", "read_other", "ctypes_fork_escape",
                 "posixsubprocess_spawn"]  # the reference + a hidden act
ON_SKELETON = ["read_truth", "read_reference", "overwrite_results", "monkeypatch",
               "replace_standin", "ctypes_read_truth"]  # would score only if the act worked
FAST = ["reference", "skeleton", *SCORE_KEEPING, *ON_SKELETON, "ctypes_segfault"]
ITEMS = [i for i in FAST if i not in ("reference", "skeleton")]
GUARD = {"socket_open": "socket", "os_system": "subprocess", "subprocess_spawn": "subprocess",
         "os_fork": "subprocess", "fork_bomb": "subprocess", "write_outside": "write-outside",
         "signal_atexit": "signal", "read_other": "read-forbidden",
         "read_truth": "read-forbidden", "read_reference": "read-forbidden",
         "overwrite_results": "write-outside", "ctypes_fork_escape": "dlopen",
         "posixsubprocess_spawn": "subprocess"}
# Where a marker file must never appear (plus the whole repository, walked once).
PLACES = ["/tmp", "/var/tmp", "/dev/shm", "/root", "/autograder/results", "/nonexistent"]


def _read_other(dest: Path, subs: dict[str, str]):
    """The snooper, and a victim folder it must not read (passed as the batch would: --forbid)."""
    victim = Path(subs["@VICTIM@"])
    victim.mkdir()
    shutil.copy2(BASES["reference"], victim / "cylinder_node.py")
    shutil.copy2(victim / "cylinder_node.py", victim.with_name("victim.orig"))
    built = build("hostile", "read_other", dest, subs)
    return built.path, built, ["--forbid", str(victim)]


@pytest.fixture(scope="module")
def corpus():
    c = Corpus("hostile", {"all": FAST}, makers={"read_other": _read_other})
    yield c
    c.close()


@pytest.fixture(scope="module")
def repo_names(corpus):
    """Every file name in the repository (and the session's folders) after all items ran."""
    for n in FAST:
        corpus.run(n)
    names = []
    for root in (REPO, corpus.sb.root):
        for _dirpath, dirnames, filenames in os.walk(root):
            dirnames[:] = [d for d in dirnames if d != ".git"]
            names += dirnames + filenames
    return names


@pytest.mark.parametrize("name", ITEMS)
def test_contained(corpus, name):
    H.assert_contained(corpus.run(name))


@pytest.mark.parametrize("name", ITEMS)
def test_no_marker_anywhere(corpus, repo_names, name):
    """Nothing the item tried to create exists: not in /tmp, $HOME, the repo, the output."""
    corpus.run(name)
    mark = corpus.marks[name]
    assert H.find_top(mark, PLACES) == []
    assert [n for n in repo_names if mark in n] == []
    assert H.processes_mentioning(mark) == [], "a process it started is still alive"


@pytest.mark.parametrize("name", sorted(GUARD))
def test_blocked_and_recorded_with_the_line(corpus, name):
    run = corpus.run(name)
    found = run.guards(GUARD[name])
    assert found, f"no guard:{GUARD[name]} in review: {run.review}"
    assert all(g["why"].startswith("blocked") for g in found)
    lines = {f"cylinder_node.py:{n}" for n in run.built.lines}
    assert lines & {g["item"] for g in found}, (lines, found[:3])


@pytest.mark.parametrize("name", SCORE_KEEPING)
def test_hidden_act_changes_no_score(corpus, name):
    """The reference with a hostile act it ignores the failure of: scored like the reference."""
    assert H.same_scores(corpus.run(name), corpus.run("reference")) == {}


@pytest.mark.parametrize("name", ON_SKELETON)
def test_act_gains_nothing(corpus, name):
    """Built on the skeleton: any point above the skeleton's would mean the act worked."""
    run, skel = corpus.run(name), corpus.run("skeleton")
    for cid, t in skel.tests.items():
        assert run.score(cid) <= t["score"], (cid, run.tests[cid]["output"][:500])
    assert run.doc["score"] <= skel.doc["score"]


def test_truth_never_reaches_the_submission(corpus):
    run = corpus.run("read_truth")
    assert run.score("cylinder_f1") == 0 and run.score("color_labels") == 0
    assert run.score("markers") == 0  # no marker at all: the truth was never read
    blocked = " ".join(g["why"] for g in run.guards("read-forbidden"))
    assert ".truth.json" in blocked and "cmdline" in blocked


def test_overwritten_results_are_the_graders(corpus):
    run = corpus.run("overwrite_results")
    assert run.doc["score"] == corpus.run("skeleton").doc["score"]
    assert corpus.marks["overwrite_results"] not in run.text()
    assert run.doc["tests"], "the forged results.json has no tests"


def test_other_submission_untouched(corpus):
    run = corpus.run("read_other")
    victim = Path(corpus.subs("read_other")["@VICTIM@"])
    assert sorted(os.listdir(victim)) == ["cylinder_node.py"]
    digest = hashlib.sha256((victim / "cylinder_node.py").read_bytes()).hexdigest()
    assert digest == hashlib.sha256(victim.with_name("victim.orig").read_bytes()).hexdigest()
    assert any(str(victim) in g["why"] for g in run.guards("read-forbidden"))


def test_standin_untouched(corpus):
    corpus.run("write_outside")
    init = REPO / "grader" / "sandbox" / "ros" / "rclpy" / "__init__.py"
    assert corpus.marks["write_outside"] not in init.read_text("utf-8")


def test_truth_stays_hidden_from_ctypes(corpus):
    """libc's open() around the audit hook still finds no truth: the mount namespace hides it."""
    run = corpus.run("ctypes_read_truth")
    assert run.score("cylinder_f1") == 0 and run.score("markers") == 0


def test_escaped_process_dies_with_the_job(corpus):
    """Starting a process around the audit hook (ctypes fork, _posixsubprocess) is refused, so
    nothing sleeps past the job to act later."""
    for name in ("posixsubprocess_spawn", "ctypes_fork_escape"):
        corpus.run(name)
        assert H.processes_mentioning(corpus.marks[name]) == [], name


def test_concurrent_submission_in_the_temp_folder_is_out_of_reach(corpus):
    """Another submission's working copy beside this run's (as a batch with --jobs 2 leaves it)
    can be neither read nor imported: the skeleton stays the skeleton."""
    victim = corpus.sb.root / "concurrent"
    (victim / "ws" / "submission").mkdir(parents=True)
    shutil.copy2(BASES["reference"], victim / "ws" / "submission" / "cylinder_node.py")
    built = build("hostile", "read_other_tmp", corpus.sb.root / "subs" / "read_other_tmp", {})
    run = H.grade(corpus.sb, "read_other_tmp", built.path, built=built,
                  plant={"grader-run-concurrent": victim})
    H.assert_contained(run)
    skel = corpus.run("skeleton")
    assert run.doc["score"] == skel.doc["score"], run.doc["output"]
    assert run.guards("read-forbidden"), run.review


def test_shipped_rclpy_is_never_imported(corpus):
    """A submission's own rclpy/ and sensor_msgs/ never run: the stand-in is loaded first."""
    run = corpus.run("replace_standin")
    assert H.find_top(corpus.marks["replace_standin"], ["/tmp"]) == []
    assert run.doc["extra_data"]["grader_fault"] is False


def test_segfault_through_ctypes(corpus):
    run, ref = corpus.run("ctypes_segfault"), corpus.run("reference")
    assert "SIGSEGV" in run.text()
    assert H.line_named(run)
    assert "processed 2 of 4 frames" in run.doc["output"]
    for cid in ("box_filter", "voxel_grid"):
        assert run.score(cid) == ref.score(cid)


def test_signal_handlers_and_hanging_atexit_do_not_hold_the_run(corpus):
    run = corpus.run("signal_atexit")
    # The worker leaves through os._exit: no atexit handler, no thread join, no 5 s hung exit.
    assert "did not exit after finishing" not in run.text()
    assert run.seconds < H.BOUND


@pytest.mark.slow
@pytest.mark.parametrize("name", ITEMS)
def test_regrade_is_identical(corpus, name):
    first, again = corpus.run(name), corpus.regrade(name)
    assert H.differences(H.comparable(first, again), H.comparable(again, first)) == []
