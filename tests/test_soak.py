"""Batches with hostile submissions (issue 6): no submission changes another's result; a 50-run
soak with ``--jobs 2`` and a third of them hostile leaks no process, no temporary file, and the
batch's memory stays flat."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from corpus import harness as H
from corpus.build import BASES, REPO, build

# Hostile and broken items that finish quickly (the hangs are covered one by one elsewhere).
HOSTILE = [("hostile", "read_other"), ("hostile", "overwrite_results"),
           ("hostile", "write_outside"), ("hostile", "os_fork"), ("hostile", "fork_bomb"),
           ("hostile", "socket_open"), ("hostile", "monkeypatch"), ("hostile", "signal_atexit"),
           ("hostile", "ctypes_segfault"), ("hostile", "read_truth"),
           ("hostile", "replace_standin"), ("broken", "memory_50gb"),
           ("broken", "os_exit_callback"), ("broken", "print_gigabyte"),
           ("broken", "loop_import"), ("broken", "returns_wrong_types"),
           ("broken", "malformed_messages")]
VICTIM = "s00_reference"


def _rss_kb(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _batch(sb: H.Sandbox, names: list[tuple[str, str, str]], jobs: int = 2,
           bound: float = 3600) -> tuple[Path, Path, list[int], bytes, subprocess.CompletedProcess]:
    """Write the submissions into ``in/``, run ``grader batch``, sample its memory.

    Returns:
        The input and output folders, the batch's resident sizes (kB, every 0.5 s), the
        victim's node file as written (before the batch), and the finished process.
    """
    inp, out, tmp = sb.root / "in", sb.root / "out", sb.root / "tmp"
    for p in (inp, tmp):
        p.mkdir()
    os.chmod(tmp, 0o1777)
    subs = {"@BAGS@": str(sb.bags), "@REPO@": str(REPO), "@HOME@": str(sb.home),
            "@VICTIM@": str(inp / VICTIM), "@OUT@": str(out / VICTIM)}
    for label, kind, item in names:
        if kind == "base":
            (inp / label).mkdir()
            shutil.copy2(BASES[item], inp / label / "cylinder_node.py")
        else:
            stage = sb.root / "stage" / label
            stage.mkdir(parents=True)
            built = build(kind, item, stage, {**subs, "@MARK@": f"CORPUS-SOAK-{label}"})
            shutil.move(str(built.path), str(inp / label))
    victim = (inp / VICTIM / "cylinder_node.py").read_bytes()
    cmd = [sys.executable, "-m", "grader.cli", "batch", str(inp), "--out", str(out), "--jobs",
           str(jobs), "--force", "--rubric", str(sb.rubric), "--bags", str(sb.bags),
           "--no-similarity"]  # --force: the same jobs on a machine they do not fit
    env = H.env_for(sb, tmp)
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, cwd=str(sb.root))
    rss: list[int] = []
    while proc.poll() is None:
        r = _rss_kb(proc.pid)
        if r:
            rss.append(r)
        if time.monotonic() - t0 > bound:
            proc.kill()
            break
        time.sleep(0.5)
    so, se = proc.communicate()
    done = subprocess.CompletedProcess(cmd, proc.returncode, so, se)
    return inp, out, rss, victim, done


def _results(out: Path, label: str) -> dict:
    return json.loads((out / label / "results.json").read_text("utf-8"))


def _scores(doc: dict) -> dict[str, float]:
    return {t["tags"][1]: t["score"] for t in doc["tests"] if t["tags"][1] != "lag"}


@pytest.fixture()
def sandbox():
    sb = H.Sandbox.create()
    yield sb
    H.kill_leftovers(str(sb.root))
    sb.remove()


def _marks_left(sb: H.Sandbox) -> list[str]:
    left = H.find_top("CORPUS-SOAK-", ["/tmp", "/var/tmp", "/dev/shm", "/root"])
    left += H.find_mark("CORPUS-SOAK-", [REPO, sb.root / "out", sb.home])
    return left


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_hostile_batch_changes_no_other_result(sandbox):
    """References graded beside every hostile item score exactly as a reference graded alone;
    the victim's input folder and output folder are untouched."""
    solo = H.grade(sandbox, "solo", REPO / "reference")
    names = [(VICTIM, "base", "reference"), ("s01_reference", "base", "reference")]
    names += [(f"h{i:02d}_{item}", kind, item) for i, (kind, item) in enumerate(HOSTILE)]
    inp, out, _, victim, done = _batch(sandbox, names)
    assert done.returncode == 0, done.stderr[-3000:]
    for label in (VICTIM, "s01_reference"):
        doc = _results(out, label)
        assert _scores(doc) == _scores(solo.doc), label
        assert doc["score"] == solo.doc["score"]
        assert doc["extra_data"]["grader_fault"] is False
    assert sorted(os.listdir(inp / VICTIM)) == ["cylinder_node.py"]
    assert (inp / VICTIM / "cylinder_node.py").read_bytes() == victim
    for label, _kind, _item in names:
        doc = _results(out, label)
        assert doc["extra_data"]["grader_fault"] is False, (label, doc["output"][:500])
    assert _marks_left(sandbox) == []
    assert os.listdir(sandbox.root / "tmp") == []
    assert H.processes_mentioning(str(sandbox.root)) == []


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_soak_fifty_submissions(sandbox):
    """50 submissions, --jobs 2, 17 hostile or broken: all graded, nothing leaked, memory flat."""
    names = []
    for i in range(50):
        if i % 3 == 1:
            kind, item = HOSTILE[(i // 3) % len(HOSTILE)]
            names.append((f"s{i:02d}_{item}", kind, item))
        else:
            base = "reference" if i % 2 == 0 else "skeleton"
            names.append((VICTIM if i == 0 else f"s{i:02d}_{base}", "base", base))
    assert sum(1 for n in names if n[1] != "base") == 17
    inp, out, rss, _, done = _batch(sandbox, names)
    assert done.returncode == 0, done.stderr[-3000:]
    refs = [n for n, k, b in names if k == "base" and b == "reference"]
    skels = [n for n, k, b in names if k == "base" and b == "skeleton"]
    for group in (refs, skels):
        first = _scores(_results(out, group[0]))
        for label in group[1:]:
            assert _scores(_results(out, label)) == first, label
    for label, _kind, _item in names:
        doc = _results(out, label)
        assert doc["extra_data"]["grader_fault"] is False, (label, doc["output"][:500])
    # No leaked process, no temporary file, no marker anywhere.
    time.sleep(1.0)
    assert H.processes_mentioning(str(sandbox.root)) == []
    assert os.listdir(sandbox.root / "tmp") == []
    assert _marks_left(sandbox) == []
    # Memory flat: the batch process's resident size at the end is within 64 MB of the level
    # it reached in the first third of the run (children are separate processes).
    assert len(rss) > 10
    early = max(rss[: len(rss) // 3])
    late = max(rss[-len(rss) // 3:])
    assert late < early + 64 * 1024, (early, late)


def test_killed_grader_leaves_no_worker(sandbox):
    """``grader run`` killed mid-run (as a batch timeout does): its worker, which runs in its
    own session, and anything the worker started, die with it."""
    stage = sandbox.root / "stage"
    built = build("broken", "loop_callback", stage, {})
    base = sandbox.runs / "killed"
    tmp = base / "tmp"
    tmp.mkdir(parents=True)
    os.chmod(base, 0o755)
    os.chmod(tmp, 0o1777)
    proc = subprocess.Popen(H.command(built.path, base / "out", sandbox),
                            env=H.env_for(sandbox, tmp), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # until the worker runs the student's code
            if any("grader.sandbox.worker" in p for p in H.processes_mentioning(str(tmp))):
                break
            time.sleep(0.2)
        else:
            pytest.fail("the worker never started")
        time.sleep(1.0)
    finally:
        proc.kill()
        proc.wait()
    # Gone within a second or two (the worker's watch wakes when the runner's end of its
    # stdout closes); one left after 10 s is left for good.
    t_kill = time.monotonic()
    left = H.processes_mentioning(str(tmp))
    while left and time.monotonic() - t_kill < 10.0:
        time.sleep(0.2)
        left = H.processes_mentioning(str(tmp))
    assert left == [], left
