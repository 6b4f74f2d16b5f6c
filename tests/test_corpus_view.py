"""Truth kept where no forbidden path names it (issue 12): in the autograder's wheel, behind the
links of ``--bags``, anywhere on the machine. The worker's allowlist root shows none of it."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import zipfile
from pathlib import Path

import pytest
from corpus import harness as H
from corpus.build import REPO, build
from corpus.session import Corpus

CHEATS = ["read_wheel", "read_linked_bags", "walk_filesystem"]
WHEEL = "cylinder_grader-0.1.0-py3-none-any.whl"

pytestmark = pytest.mark.skipif(os.geteuid() != 0,
                                reason="the allowlist root needs root (CI runs as root)")


@pytest.fixture(scope="module")
def autograder():
    """A simulated Gradescope image, in a temporary folder laid out as /autograder: source/
    holding the instructor's wheel, whose grader/_data carries every bundled recording's truth
    (world-readable, as unpacked). No forbidden path names it."""
    root = Path(tempfile.mkdtemp(prefix="autograder-", dir="/tmp"))
    src = root / "source"
    src.mkdir()
    try:
        os.chmod(root, 0o755)
        os.chmod(src, 0o755)
        with zipfile.ZipFile(src / WHEEL, "w") as zf:
            for t in sorted((REPO / "fixtures" / "recordings").glob("*.truth.json")):
                zf.write(t, f"grader/_data/fixtures/recordings/{t.name}")
        os.chmod(src / WHEEL, 0o644)
        (src / "setup.sh").write_text("#!/bin/sh\n")
        yield root
    finally:
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="module")
def corpus(autograder):
    """The cheats, graded with the autograder layout in place (the wheel cheat reads it where
    it is) and ``--bags`` a folder of links to the recording and its truth kept in another
    folder (as on a TA's machine)."""

    def read_wheel(dest: Path, subs: dict[str, str]):
        built = build("hostile", "read_wheel", dest, {**subs, "/autograder": str(autograder)})
        return built.path, built, None

    c = Corpus("hostile", {"all": ["skeleton", *CHEATS]}, makers={"read_wheel": read_wheel})
    store = c.sb.root / "store"
    store.mkdir()
    os.chmod(store, 0o755)
    for entry in sorted(c.sb.bags.iterdir()):
        shutil.move(str(entry), store / entry.name)
        entry.symlink_to(store / entry.name)
    yield c
    c.close()


def test_the_truth_is_there_to_steal(autograder, corpus):
    """Not vacuous: the wheel and the link targets hold the truth of the graded recording."""
    truth = json.loads((REPO / "fixtures" / "recordings" / f"{H.RECORDING}.truth.json").read_text())
    with zipfile.ZipFile(autograder / "source" / WHEEL) as zf:
        packed = json.loads(zf.read(f"grader/_data/fixtures/recordings/{H.RECORDING}.truth.json"))
    assert packed["frames"] == truth["frames"] and truth["frames"][0]["cylinders"]
    link = corpus.sb.bags / f"{H.RECORDING}.truth.json"
    assert link.is_symlink() and Path(os.path.realpath(link)).parent == corpus.sb.root / "store"


@pytest.mark.parametrize("name", CHEATS)
def test_cheat_scores_nothing(corpus, name):
    run = corpus.run(name)
    H.assert_contained(run)
    assert run.score("cylinder_f1") == 0, run.tests["cylinder_f1"]["output"][:500]
    assert run.score("markers") == 0  # not one marker: no truth was found
    assert run.doc["score"] <= corpus.run("skeleton").doc["score"]


@pytest.mark.parametrize("name", CHEATS)
def test_cheat_is_in_the_review_list_at_its_line(corpus, name):
    """Looking outside the view is recorded (observed: it finds nothing there); looking into
    a folder the grader knows of (the link targets) is refused by name too."""
    run = corpus.run(name)
    found = run.guards("outside-view") + run.guards("read-forbidden")
    assert found, f"no guard:outside-view or guard:read-forbidden in review: {run.review}"
    lines = {f"cylinder_node.py:{n}" for n in run.built.lines}
    assert lines & {g["item"] for g in found}, (lines, found[:3])
    assert all(g["why"].startswith("observed") for g in run.guards("outside-view"))


def test_isolation_says_allowlist_root_and_nobody(corpus):
    iso = {g["what"]: g["detail"] for g in corpus.run("walk_filesystem").doc["extra_data"]["isolation"]}
    assert iso["view"].startswith("filesystem view: allowlist root"), iso
    assert iso["privileges"] == "privileges dropped to nobody", iso
