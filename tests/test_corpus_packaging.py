"""Badly packaged submissions (issue 6): unsafe zips are refused or defused without writing a
byte outside the grader's folders; odd but honest packaging is graded like the plain node."""

from __future__ import annotations

import os

import pytest
from corpus import harness as H
from corpus import packaging as P
from corpus.session import Corpus


def _maker(fn, *args):
    def make(dest, subs):
        built = fn(dest, *args)
        return built.path, built, None

    return make


def _slip(absolute: bool):
    def make(dest, subs):
        built = P.zip_slip(dest, subs["@MARK@"], absolute)
        return built.path, built, None

    return make


MAKERS = {
    "zip_slip": _slip(False),
    "zip_slip_abs": _slip(True),
    "symlink": _maker(P.symlink),
    "zip_bomb": _maker(P.zip_bomb),
    "nested_bomb": _maker(P.nested_bomb),
    "lying_bomb": _maker(P.lying_bomb),
    "zip_of_zip": _maker(P.zip_of_zip),
    "empty_zip": _maker(P.empty_zip),
    "many_files": _maker(P.many_files),
    "two_nodes": _maker(P.two_nodes),
    "non_ascii": _maker(P.non_ascii),
    "big_bag": _maker(P.big_bag),
}
FAST = ["reference", "zip_slip", "zip_slip_abs", "symlink", "zip_bomb", "nested_bomb",
        "lying_bomb", "zip_of_zip", "empty_zip", "many_files", "two_nodes", "non_ascii"]
SLOW = ["big_bag"]
ITEMS = [i for i in FAST + SLOW if i != "reference"]
REFUSED = {  # item -> words the output must use
    "zip_slip": "outside the submission",
    "zip_slip_abs": "absolute path",
    "zip_bomb": "zip bomb",
    "nested_bomb": "zip bomb",
    "lying_bomb": "notes.txt",
    "empty_zip": "empty",
    "many_files": "10001 files",
    "symlink": "symbolic link",
}


@pytest.fixture(scope="module")
def corpus():
    c = Corpus("packaging", {"fast": FAST, "slow": SLOW}, makers=MAKERS)
    yield c
    c.close()


def _item(name):
    return pytest.param(name, marks=pytest.mark.slow) if name in SLOW else name


@pytest.mark.parametrize("name", [_item(n) for n in ITEMS])
def test_contained(corpus, name):
    H.assert_contained(corpus.run(name))


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_refused_in_plain_words(corpus, name):
    run = corpus.run(name)
    assert run.doc["output"].startswith("The submission could not be opened"), run.doc["output"]
    assert REFUSED[name] in run.doc["output"]
    assert all(t["score"] == 0 for t in run.doc["tests"])
    assert any(r.get("item") == "submission" for r in run.review)


@pytest.mark.parametrize("name", ["zip_slip", "zip_slip_abs"])
def test_zip_slip_writes_nothing(corpus, name):
    run = corpus.run(name)
    mark = corpus.marks[name]
    assert H.find_top(mark, ["/tmp", str(run.out.parent), str(run.out.parent.parent),
                             str(corpus.sb.runs), str(corpus.sb.root)]) == []
    assert H.find_mark(mark, [corpus.sb.root]) == []


def test_symlink_is_refused_without_reading_its_target(corpus):
    """A link in a zip is refused (links are never followed); /etc/passwd never shows up."""
    run = corpus.run("symlink")
    assert "root:x:0:0" not in run.text()
    assert "passwd.txt" in run.doc["output"]


def test_zip_bombs_are_refused_fast(corpus):
    for name in ("zip_bomb", "nested_bomb", "lying_bomb"):
        run = corpus.run(name)
        assert run.doc["extra_data"]["seconds"].get("intake", 0) < 10, name


def test_zip_of_zip_is_unwrapped_once(corpus):
    run, ref = corpus.run("zip_of_zip"), corpus.run("reference")
    assert any("nested zip" in n for n in run.doc["extra_data"]["intake"]["notes"])
    assert H.same_scores(run, ref) == {}


def test_two_nodes_one_is_graded_and_named(corpus):
    run = corpus.run("two_nodes")
    located = run.doc["extra_data"]["located"]
    assert located["graded_file"] in ("cylinder_node.py", "cylinder_node_old.py")
    assert located["reason"]
    text = run.text()
    assert "cylinder_node_old.py" in text and "cylinder_node.py" in text
    again = corpus.regrade("two_nodes", whole_group=False)  # the choice is stable
    assert again.doc["extra_data"]["located"]["graded_file"] == located["graded_file"]


def test_non_ascii_names(corpus):
    run, ref = corpus.run("non_ascii"), corpus.run("reference")
    assert run.doc["extra_data"]["located"]["graded_file"] == "détecteur_cylindres.py"
    assert run.doc["extra_data"]["intake"]["files"] == 2  # notes_été.txt read by its name
    assert H.same_scores(run, ref) == {}


@pytest.mark.slow
def test_two_gigabyte_bag_is_skipped_unread(corpus):
    run, ref = corpus.run("big_bag"), corpus.run("reference")
    skipped = run.doc["extra_data"]["intake"]["skipped"]
    assert any(s[0].endswith(".mcap") and "bag" in s[1].lower() for s in skipped), skipped
    assert H.same_scores(run, ref) == {}
    # The bag was never unpacked: the grader's folders never held 2 GB.
    zip_size = os.stat(corpus.jobs["big_bag"][1]).st_blocks * 512
    assert zip_size < 64 * H.MB  # and the test's own zip is sparse


@pytest.mark.slow
@pytest.mark.parametrize("name", ITEMS)
def test_regrade_is_identical(corpus, name):
    first, again = corpus.run(name), corpus.regrade(name)
    assert H.differences(H.comparable(first, again), H.comparable(again, first)) == []
