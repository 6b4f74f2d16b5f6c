"""``grader batch``: Canvas names, roster, CSVs, resumption and real batches via the CLI."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import test_container
from batch_cases.cases import (
    small_rubric,
    sources,
    write_canvas_folder,
    write_canvas_zip,
    write_roster,
)

from grader.batch.canvas import (
    Student,
    Submission,
    collect_submissions,
    load_roster,
    original_name,
    parse_canvas_name,
)
from grader.batch.gradebook import Outcome, write_grades_csv, write_summary_csv
from grader.batch.index import histogram_svg, index_context
from grader.batch.state import Manifest, job_key, submission_sha256
from grader.rubric import load_rubric

cgroup_factory = test_container.cgroup_factory  # the fixture, for a batch in a real cgroup

GRADES_HEADER = "Student,ID,SIS User ID,SIS Login ID,Section,Assignment 1 (777)"
SUMMARY_HEADER = (
    "student,key,user_id,sis_user_id,section,status,late,score,max_score,preprocessing,"
    "plane_segmentation,cylinder_detection,semantic_labeling,ros_integration,pink_bonus,"
    "banned_libraries,oral_checkoff,graded_file,submission_sha256,reason"
)


def batch(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "grader.cli", "batch", *args, "--quick"],
        capture_output=True, text=True, timeout=timeout,
    )


def lines(path: Path) -> list[str]:
    return path.read_text("utf-8").splitlines()


def results(out: Path, key: str) -> dict:
    return json.loads((out / key / "results.json").read_text("utf-8"))


# -- names, roster, grouping ----------------------------------------------------------------


def test_canvas_names() -> None:
    cn = parse_canvas_name("smithjohn_12345_67890_cylinder_node.py")
    assert (cn.lastfirst, cn.user_id, cn.submission_id, cn.original, cn.late) == (
        "smithjohn", "12345", "67890", "cylinder_node.py", False)
    late = parse_canvas_name("oconnorsean_late_222_333_my_ws.zip")
    assert late.late and late.user_id == "222" and late.original == "my_ws.zip"
    assert parse_canvas_name("cylinder_node.py") is None
    assert parse_canvas_name("smith_john_node.py") is None
    assert original_name("cylinder_node-2.py") == "cylinder_node.py"
    assert original_name("my-node.py") == "my-node.py"


def test_roster_from_canvas_export(tmp_path: Path) -> None:
    roster = load_roster(write_roster(tmp_path / "roster.csv"))
    s = roster["1005"]
    assert (s.name, s.sis_user_id, s.sis_login_id, s.section) == (
        "Evans, Eve", "S1005", "eevans", "Lab 1")
    assert "points possible" not in {v.name.lower() for v in roster.values()}


def test_roster_without_ids_is_refused(tmp_path: Path) -> None:
    from grader.batch import BatchError

    (tmp_path / "r.csv").write_text("Name,Email\nA,a@x\n")
    with pytest.raises(BatchError, match="ID"):
        load_roster(tmp_path / "r.csv")


def test_collect_groups_files_by_student(tmp_path: Path) -> None:
    roster = load_roster(write_roster(tmp_path / "roster.csv"))
    subs = collect_submissions(write_canvas_zip(tmp_path / "dl.zip"), tmp_path / "w", roster)
    by = {s.key: s for s in subs}
    assert len(subs) == 9
    assert by["evanseve_1005"].late and not by["alvarezana_1001"].late
    multi = by["hillhana_1008"]
    assert multi.path.is_dir() and sorted(p.name for p in multi.path.iterdir()) == [
        "README.txt", "cylinder_node.py"]
    # Canvas's resubmission counter is dropped so the module name stays importable.
    assert by["bakerben_1002"].path.name == "cylinder_node.py"
    assert by["garciagia_1007"].path.suffix == ".zip"
    assert by["chenchloe_1003"].student.name == "Chen, Chloe"
    # The same download unzipped into a folder gives the same students and content.
    subs2 = collect_submissions(write_canvas_folder(tmp_path / "dl"), tmp_path / "w2", roster)
    assert [s.key for s in subs2] == [s.key for s in subs]
    assert [submission_sha256(s.path) for s in subs2] == [submission_sha256(s.path) for s in subs]


def test_plain_folder_of_submissions(tmp_path: Path) -> None:
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "Team A.py").write_text("x = 1\n")
    (tmp_path / "in" / "teamb").mkdir()
    (tmp_path / "in" / "teamb" / "node.py").write_text("y = 2\n")
    (tmp_path / "in" / "notes.txt").write_text("ignored\n")
    subs = collect_submissions(tmp_path / "in", tmp_path / "w")
    assert [(s.key, s.path.name) for s in subs] == [("team_a", "Team A.py"), ("teamb", "teamb")]


# -- state ----------------------------------------------------------------------------------


def test_sha256_of_a_folder_ignores_location_and_caches(tmp_path: Path) -> None:
    a = tmp_path / "a"
    (a / "pkg").mkdir(parents=True)
    (a / "pkg" / "n.py").write_text("x = 1\n")
    b = tmp_path / "b"
    (b / "pkg" / "__pycache__").mkdir(parents=True)
    (b / "pkg" / "n.py").write_text("x = 1\n")
    (b / "pkg" / "__pycache__" / "n.pyc").write_bytes(b"junk")
    assert submission_sha256(a) == submission_sha256(b)
    (b / "pkg" / "n.py").write_text("x = 2\n")
    assert submission_sha256(a) != submission_sha256(b)


def test_manifest_survives_reload(tmp_path: Path) -> None:
    m = Manifest(tmp_path / "m.json")
    k = job_key("s" * 64, "r" * 64, {"bags": None})
    (tmp_path / "out").mkdir()
    assert not m.is_done("alice", k, tmp_path / "out")
    m.record("alice", {"job_key": k, "status": "graded"})
    (tmp_path / "out" / "results.json").write_text("{}")
    m2 = Manifest(tmp_path / "m.json")
    assert m2.is_done("alice", k, tmp_path / "out")
    assert not m2.is_done("alice", job_key("s" * 64, "x" * 64, {"bags": None}), tmp_path / "out")
    (tmp_path / "out" / "results.json").unlink()  # results gone: regrade
    assert not m2.is_done("alice", k, tmp_path / "out")


# -- CSVs and the index, from made-up results -------------------------------------------------


def _doc(score: float, status: str = "graded") -> dict:
    extra = {"categories": {"preprocessing": {"score": 2.0}, "cylinder_detection": {"score": 5}},
             "deductions": [{"id": "banned_libraries", "points": -5.0}] if score < 5 else [],
             "grader_fault": status == "grader_fault", "graded_file": "cylinder_node.py",
             "submission_sha256": "ab" * 32}
    if status == "timed_out":
        extra.update(status="timed_out", reason="timed out: too slow")
    return {"score": score, "extra_data": extra,
            "tests": [{"name": "Box filter", "status": "failed", "tags": ["preprocessing",
                                                                          "box_filter"]}]}


def _outcomes(tmp_path: Path) -> list[Outcome]:
    mk = lambda key, name, uid: Submission(key, tmp_path, Student(name, uid, f"S{uid}",  # noqa: E731
                                                                    f"l{uid}", "Lab 1"))
    return [
        Outcome(mk("b", "Baker, Ben", "2"), _doc(12.5)),
        Outcome(mk("a", "Alvarez, Ana", "1"), _doc(3.0)),
        Outcome(mk("c", "Chen, Chloe", "3"), _doc(0.0, "grader_fault")),
        Outcome(mk("d", "Davis, Dan", "4"), _doc(0.0, "timed_out")),
    ]


def test_grades_csv_is_canvas_import_format(tmp_path: Path) -> None:
    rubric = load_rubric()
    write_grades_csv(tmp_path / "g.csv", _outcomes(tmp_path), rubric, "Assignment 1", "777")
    rows = list(csv.reader((tmp_path / "g.csv").open(encoding="utf-8")))
    assert ",".join(rows[0]) == GRADES_HEADER
    assert rows[1] == ["Points Possible", "", "", "", "", "15"]
    assert rows[2] == ["Alvarez, Ana", "1", "S1", "l1", "Lab 1", "3"]
    assert rows[3][-1] == "12.5"
    # Fault and timeout: left empty (Canvas keeps what was there), never a silent zero.
    assert rows[4][0] == "Chen, Chloe" and rows[4][-1] == ""
    assert rows[5][0] == "Davis, Dan" and rows[5][-1] == ""


def test_summary_csv_columns(tmp_path: Path) -> None:
    rubric = load_rubric()
    write_summary_csv(tmp_path / "s.csv", _outcomes(tmp_path), rubric)
    rows = list(csv.DictReader((tmp_path / "s.csv").open(encoding="utf-8")))
    assert lines(tmp_path / "s.csv")[0] == SUMMARY_HEADER
    a = rows[0]
    assert (a["key"], a["status"], a["score"], a["preprocessing"], a["banned_libraries"]) == (
        "a", "graded", "3", "2", "-5")
    assert rows[3]["status"] == "timed_out" and rows[3]["reason"] == "timed out: too slow"
    assert rows[3]["preprocessing"] == ""


def test_index_numbers(tmp_path: Path) -> None:
    ctx = index_context(_outcomes(tmp_path), load_rubric())
    assert ctx["counts"] == {"total": 4, "graded": 2, "grader_fault": 1, "timed_out": 1}
    assert [p["key"] for p in ctx["problems"]] == ["c", "d"]
    assert ctx["failed"][0]["id"] == "box_filter" and ctx["failed"][0]["count"] == 2
    svg = histogram_svg([0, 3, 3.5, 12.5, 16], 16)
    assert svg.startswith("<svg") and "3–4: 2" in svg and "15–16 (inclusive): 1" in svg


# -- real batches -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_batch(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A Canvas download of a good, a failing and a hanging submission, graded once."""
    tmp = tmp_path_factory.mktemp("batch")
    dl = write_canvas_folder(tmp / "download", ["good", "failing", "hanging"])
    rubric = small_rubric(tmp / "small.yaml")
    roster = write_roster(tmp / "roster.csv")
    out = tmp / "out"
    args = [str(dl), "--out", str(out), "--rubric", str(rubric), "--roster", str(roster),
            "--jobs", "2", "--force", "--timeout", "12", "--assignment-id", "777"]
    t0 = time.monotonic()
    proc = batch(*args)
    return {"tmp": tmp, "dl": dl, "out": out, "args": args, "proc": proc,
            "seconds": time.monotonic() - t0}


def test_small_batch_outputs(small_batch: dict) -> None:
    proc, out = small_batch["proc"], small_batch["out"]
    assert proc.returncode == 0, proc.stderr
    assert "3 submissions: 2 graded, 0 grader faults, 1 timed out" in proc.stdout
    first = proc.stdout.splitlines()[0]
    assert first.startswith("grader batch: 2 job(s) side by side") and "3 to grade" in first
    assert "each grade gets" in first
    # Without a terminal, a plain line a grade, with the count, failures and an estimate.
    done = [ln for ln in proc.stderr.splitlines() if ln.startswith("[")]
    assert len(done) == 3 and done[-1].startswith("[3/3] ") and "failures: 1" in done[-1]
    timeline = json.loads((out / ".batch" / "timeline.json").read_text())
    assert timeline["jobs"] == 2 and len(timeline["grades"]) == 3
    # The hanging one (a sleep in a while True) is started first, before the two in key order.
    assert first.endswith("started the longest expected first (1 with signs of slow code)")
    start = {g["key"]: g["start"] for g in timeline["grades"]}
    assert start["evanseve_1005"] <= min(start.values())
    good = results(out, "alvarezana_1001")
    assert good["extra_data"]["grader_fault"] is False and good["score"] > 5
    assert results(out, "chenchloe_1003")["score"] < good["score"]
    hung = results(out, "evanseve_1005")
    assert hung["extra_data"]["status"] == "timed_out"
    assert "timed out" in hung["extra_data"]["reason"] and "12 s" in hung["extra_data"]["reason"]
    assert hung["tests"] and all(t["output"].startswith("Not graded") for t in hung["tests"])
    for key in ("alvarezana_1001", "chenchloe_1003", "evanseve_1005"):
        assert (out / key / "report.html").is_file(), key
        assert not (out / key / "report-error.txt").exists(), (out / key / "report-error.txt")
    for key in ("alvarezana_1001", "chenchloe_1003"):  # graded: the real page, not a fallback
        assert "not graded</h1>" not in (out / key / "report.html").read_text("utf-8"), key
    g = lines(out / "grades.csv")
    assert g[0] == GRADES_HEADER and g[1] == "Points Possible,,,,,15"
    assert g[4] == '"Evans, Eve",1005,S1005,eevans,Lab 1,'  # timed out: left empty
    assert lines(out / "summary.csv")[0] == SUMMARY_HEADER
    index = (out / "index.html").read_text("utf-8")
    assert "Grader faults and timeouts" in index and "timed out" in index
    assert 'href="alvarezana_1001/report.html"' in index and "<svg" in index
    sim = (out / "similarity.html").read_text("utf-8")
    assert "a place to look" in sim.lower() and "never a verdict" in sim.lower()
    # The good and the hanging one share the reference's code beyond the skeleton.
    assert "similarity/alvarezana_1001__evanseve_1005.html" in sim
    # No worker was left behind by the timeout.
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert str(out / ".batch") not in ps and "evanseve_1005" not in ps


def test_rerun_regrades_nothing_then_only_the_changed_one(small_batch: dict) -> None:
    out, args = small_batch["out"], small_batch["args"]
    assert small_batch["proc"].returncode == 0
    before = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/results.json")}
    proc = batch(*args)
    assert proc.returncode == 0, proc.stderr
    assert "0 graded now, 3 unchanged" in proc.stdout
    assert proc.stdout.splitlines()[0] == (
        "grader batch: nothing to grade: all 3 submission(s) unchanged since the last run "
        "(same content, rubric and options)")
    assert {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/results.json")} == before
    # Change one submission: only it is graded again.
    f = small_batch["dl"] / "chenchloe_1003_5003_cylinder_node.py"
    f.write_text(sources()["failing"] + "\n# resubmitted\n", "utf-8")
    proc = batch(*args)
    assert proc.returncode == 0, proc.stderr
    assert "1 graded now, 2 unchanged" in proc.stdout
    assert proc.stdout.splitlines()[0].endswith(
        "started the longest expected first (1 by an earlier run's time)")
    after = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/results.json")}
    changed = {k for k in after if after[k] != before[k]}
    assert changed == {"chenchloe_1003"}


def test_bad_arguments_exit_2(tmp_path: Path) -> None:
    assert batch(str(tmp_path / "nope"), "--out", str(tmp_path / "o")).returncode == 2
    (tmp_path / "empty").mkdir()
    proc = batch(str(tmp_path / "empty"), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "no submissions" in proc.stderr


def test_jobs_planned_on_cpus_and_memory() -> None:
    from grader.batch.plan import BATCH_OWN_MB, JOB_MEMORY_MB, plan_jobs
    from grader.container import MB, ContainerLimits

    def box(mb: int | None, cpus: float) -> ContainerLimits:
        return ContainerLimits(memory_bytes=mb and mb * MB, cpus=cpus,
                               machine_memory_bytes=24 * 1024 * MB, machine_cpus=8, cgroup="v1")

    four = box(4096, 4)
    plan = plan_jobs(four, None, 30)
    assert (plan.jobs, plan.fits) == (2, 2)  # 4 CPUs, but memory for 2
    assert plan.memory_mb == (4096 - BATCH_OWN_MB) // 2 and plan.cpus == 2
    assert "4 CPU(s) and 4096 MB memory (cgroup v1) fit 2" in plan.describe()
    with pytest.raises(ValueError, match="--jobs 4 does not fit.*use --jobs 2"):
        plan_jobs(four, 4, 30)
    forced = plan_jobs(four, 4, 30, force=True)
    assert forced.forced and forced.jobs == 4 and forced.memory_mb == (4096 - BATCH_OWN_MB) // 4
    assert forced.memory_mb < JOB_MEMORY_MB and "--force" in forced.describe()
    assert plan_jobs(box(2048, 1), None, 30).jobs == 1
    assert plan_jobs(box(768, 0.5), None, 30).jobs == 1  # never none
    assert plan_jobs(box(None, 8), None, 3).jobs == 3  # no more than there is to grade
    # Room for more than the CPUs: grades waiting on another's timing leave their CPU free.
    big = plan_jobs(box(None, 2), None, 30)
    assert (big.jobs, big.most, big.memory_mb) == (2, 4, (24 * 1024 - BATCH_OWN_MB) // 4)
    assert "up to 4 side by side while some wait" in big.describe()
    assert plan_jobs(four, None, 30).most == 2  # the memory fits two
    # Each job's worker is planned on its share, not on the whole container.
    share = four.share(plan.memory_mb, plan.cpus)
    assert share.memory_mb == plan.memory_mb and share.worker_memory_mb(3072) < four.worker_memory_mb(
        3072)


def test_a_grade_waiting_on_anothers_timing_leaves_its_cpu(tmp_path: Path) -> None:
    from types import SimpleNamespace

    from grader.batch.plan import plan_jobs
    from grader.batch.runner import Job, _room
    from grader.container import MB, ContainerLimits

    lim = ContainerLimits(memory_bytes=None, cpus=2, machine_memory_bytes=24 * 1024 * MB,
                          machine_cpus=2)
    plan = plan_jobs(lim, None, 30)

    def job(pid: int) -> Job:
        return Job(sub=None, sha256="", key="", out=tmp_path, proc=SimpleNamespace(pid=pid))

    running = [job(101), job(102)]
    assert not _room(plan, running, tmp_path)  # two at work on two CPUs
    (tmp_path / "turn-101").touch()  # waits for its timing turn: its CPU is free
    assert _room(plan, running, tmp_path)
    running += [job(103)]
    (tmp_path / "held-102").touch()
    assert _room(plan, running, tmp_path)
    running += [job(104)]
    assert not _room(plan, running, tmp_path)  # four side by side: the most the plan allows


def test_jobs_that_do_not_fit_are_refused(tmp_path: Path) -> None:
    dl = write_canvas_folder(tmp_path / "dl", ["good"])
    proc = batch(str(dl), "--out", str(tmp_path / "o"), "--jobs", "4096")
    assert proc.returncode == 2
    assert "--jobs 4096 does not fit" in proc.stderr and "use --jobs " in proc.stderr
    assert not list((tmp_path / "o").glob("*/results.json"))
    assert batch(str(dl), "--out", str(tmp_path / "o"), "--jobs", "x").returncode == 2
    assert batch(str(dl), "--out", str(tmp_path / "o"), "--shard", "4/3").returncode == 2


def test_partition_is_balanced_and_the_same_every_time(tmp_path: Path) -> None:
    from grader.batch.shards import partition, submission_bytes

    (tmp_path / "in").mkdir()
    for i, size in enumerate([900, 100, 500, 500, 300, 700, 200, 50]):
        (tmp_path / "in" / f"s{i}.py").write_text("x" * size)
    subs = collect_submissions(tmp_path / "in", tmp_path / "w")
    parts = partition(subs, 3)
    assert sorted(s.key for p in parts for s in p) == sorted(s.key for s in subs)
    totals = [sum(submission_bytes(s.path) for s in p) for p in parts]
    assert max(totals) - min(totals) <= 900
    again = partition(list(reversed(subs)), 3)
    assert [[s.key for s in p] for p in again] == [[s.key for s in p] for p in parts]


def test_merge_refuses_what_is_not_a_whole_split(tmp_path: Path) -> None:
    (tmp_path / "a" / ".batch").mkdir(parents=True)
    (tmp_path / "a" / ".batch" / "shard.json").write_text(
        json.dumps({"shard": [1, 2], "total": 1, "submissions": []}))
    proc = subprocess.run([sys.executable, "-m", "grader.cli", "batch", "merge",
                           str(tmp_path / "a"), "--out", str(tmp_path / "m")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "parts 2/2 are missing" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "grader.cli", "batch", "merge",
                           str(tmp_path), "--out", str(tmp_path / "m")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "not the output of a grader batch" in proc.stderr


SHARD_CLASS = ["good", "renamed", "failing", "crashing", "syntax", "multi"]


@pytest.mark.slow
def test_three_shards_merged_are_one_batch(tmp_path: Path) -> None:
    """Three shards graded by separate processes (as a Slurm array would), then merged, give
    the grades, summary, per-student scores and similarity of one batch of the same class."""
    dl = write_canvas_folder(tmp_path / "dl", SHARD_CLASS)
    rubric = small_rubric(tmp_path / "small.yaml")
    roster = write_roster(tmp_path / "roster.csv")
    common = ["--rubric", str(rubric), "--roster", str(roster), "--assignment-id", "777",
              "--timeout", "60", "--quick"]
    cli = [sys.executable, "-m", "grader.cli", "batch", str(dl)]
    shards = [subprocess.Popen([*cli, "--out", str(tmp_path / f"part{k}"), "--shard", f"{k}/3",
                                "--jobs", "1", *common],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
              for k in (1, 2, 3)]
    whole = subprocess.run([*cli, "--out", str(tmp_path / "whole"), "--jobs", "1", *common],
                           capture_output=True, text=True, timeout=400)
    assert whole.returncode == 0, whole.stderr
    keys = []
    for k, p in enumerate(shards, 1):
        stdout, stderr = p.communicate(timeout=400)
        assert p.returncode == 0, stderr
        assert f"(part {k}/3: 2 of 6)" in stdout.splitlines()[0]
        keys += [d.parent.name for d in (tmp_path / f"part{k}").glob("*/results.json")]
    assert sorted(keys) == sorted(d.parent.name for d in (tmp_path / "whole").glob(
        "*/results.json")) and len(keys) == 6
    merged = tmp_path / "merged"
    proc = subprocess.run([sys.executable, "-m", "grader.cli", "batch", "merge",
                           *(str(tmp_path / f"part{k}") for k in (3, 1, 2)), "--out", str(merged),
                           "--rubric", str(rubric), "--assignment-id", "777"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "6 submissions: 6 graded" in proc.stdout
    w = tmp_path / "whole"
    assert (merged / "grades.csv").read_text() == (w / "grades.csv").read_text()
    assert (merged / "summary.csv").read_text() == (w / "summary.csv").read_text()
    for key in keys:
        assert results(merged, key)["score"] == results(w, key)["score"], key
        assert [t["score"] for t in results(merged, key)["tests"]] == [
            t["score"] for t in results(w, key)["tests"]], key
        assert (merged / key / "report.html").is_file()
    # Similarity across the parts: the same pairs as one batch finds (good, renamed, multi
    # share the reference's code, and no two of them are in one part).
    assert (merged / "similarity.html").read_text() == (w / "similarity.html").read_text()
    assert "bakerben_1002" in (merged / "similarity.html").read_text()
    index = (merged / "index.html").read_text()
    assert all(f'href="{key}/report.html"' in index for key in keys)


@pytest.mark.slow
def test_auto_jobs_in_a_2gb_1cpu_cgroup(cgroup_factory, tmp_path: Path) -> None:
    """In a 2 GB / 1-CPU cgroup, --jobs auto plans one job, says so first, and every
    submission gets a result."""
    dl = write_canvas_folder(tmp_path / "dl", ["good", "failing", "hanging"])
    rubric = small_rubric(tmp_path / "small.yaml")
    mem, cpu = cgroup_factory(2048, 1.0)
    out = tmp_path / "out"

    def join() -> None:
        for d in (mem, cpu):
            (d / "cgroup.procs").write_text(str(os.getpid()))

    proc = subprocess.run([sys.executable, "-m", "grader.cli", "batch", str(dl), "--out",
                           str(out), "--rubric", str(rubric), "--timeout", "12", "--quick"],
                          capture_output=True, text=True, timeout=400, preexec_fn=join)
    assert proc.returncode == 0, proc.stderr
    first = proc.stdout.splitlines()[0]
    assert first.startswith("grader batch: 1 job(s) side by side: 1 CPU(s) and 2048 MB memory (cgroup v1)")
    assert f"each grade gets {2048 - 128} MB" in first and "up to" not in first
    assert len(list(out.glob("*/results.json"))) == 3
    assert "3 submissions: 2 graded, 0 grader faults, 1 timed out" in proc.stdout
    assert (mem / "memory.oom_control").read_text().count("oom_kill 0") == 1


@pytest.mark.slow
def test_interrupted_batch_picks_up_where_it_stopped(tmp_path: Path) -> None:
    dl = write_canvas_folder(tmp_path / "dl", ["good", "renamed", "failing", "multi"])
    rubric = small_rubric(tmp_path / "small.yaml")
    out = tmp_path / "out"
    args = [sys.executable, "-m", "grader.cli", "batch", str(dl), "--out", str(out),
            "--rubric", str(rubric), "--jobs", "1", "--no-similarity", "--quick"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    manifest = out / ".batch" / "manifest.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if manifest.exists() and len(json.loads(manifest.read_text())["entries"]) >= 1:
            break
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGTERM)
    proc.communicate(timeout=60)
    done = json.loads(manifest.read_text())["entries"]
    assert 1 <= len(done) < 4
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert f"{4 - len(done)} graded now, {len(done)} unchanged" in proc.stdout
    assert len(json.loads(manifest.read_text())["entries"]) == 4


@pytest.mark.slow
def test_canvas_zip_of_nine(tmp_path: Path) -> None:
    dl = write_canvas_zip(tmp_path / "submissions.zip")
    rubric = small_rubric(tmp_path / "small.yaml")
    roster = write_roster(tmp_path / "roster.csv")
    out = tmp_path / "out"
    proc = batch(str(dl), "--out", str(out), "--rubric", str(rubric), "--roster", str(roster),
                 "--jobs", "2", "--force", "--timeout", "30", "--assignment-id", "777")
    assert proc.returncode == 0, proc.stderr
    rows = {r["key"]: r for r in csv.DictReader((out / "summary.csv").open(encoding="utf-8"))}
    assert len(rows) == 9
    assert rows["evanseve_1005"]["status"] == "timed_out" and rows["evanseve_1005"]["late"] == "yes"
    good = float(rows["alvarezana_1001"]["score"])
    for key in ("bakerben_1002", "garciagia_1007", "hillhana_1008"):
        assert rows[key]["status"] == "graded" and float(rows[key]["score"]) == good
    assert rows["garciagia_1007"]["graded_file"].endswith("cyl_pkg/cylinder_node.py")
    for key in ("chenchloe_1003", "davisdan_1004", "ivanovivan_1009"):  # failing, crash, syntax
        assert rows[key]["status"] == "graded" and float(rows[key]["score"]) < good
    crash = results(out, "davisdan_1004")
    assert "forgot to set self.best" in json.dumps(crash)
    banned = results(out, "foxfinn_1006")
    assert banned["extra_data"]["grader_fault"] is False, banned["output"]
    assert [d["id"] for d in banned["extra_data"]["deductions"]] == ["banned_libraries"]
    assert lines(out / "grades.csv")[0] == GRADES_HEADER


def test_plain_zip_of_folders(tmp_path: Path) -> None:
    import zipfile

    with zipfile.ZipFile(tmp_path / "class.zip", "w") as zf:
        zf.writestr("alice/node.py", "a = 1\n")
        zf.writestr("alice/lib/helpers.py", "h = 1\n")
        zf.writestr("bob/node.py", "b = 1\n")
        zf.writestr("carol.py", "c = 1\n")
        zf.writestr("__MACOSX/._carol.py", "junk")
    subs = {s.key: s for s in collect_submissions(tmp_path / "class.zip", tmp_path / "w")}
    assert sorted(subs) == ["alice", "bob", "carol"]
    assert (subs["alice"].path / "lib" / "helpers.py").read_text() == "h = 1\n"
    assert subs["bob"].path.is_dir() and subs["carol"].path.name == "carol.py"


def test_zip_with_unsafe_names_is_refused(tmp_path: Path) -> None:
    import zipfile

    from grader.batch import BatchError

    with zipfile.ZipFile(tmp_path / "evil.zip", "w") as zf:
        zf.writestr("../escape_1_2_x.py", "x = 1\n")
    with pytest.raises(BatchError):
        collect_submissions(tmp_path / "evil.zip", tmp_path / "w")
    assert not (tmp_path / "escape_1_2_x.py").exists()


class _Tty:
    def __init__(self, tty: bool) -> None:
        self.text, self.tty = "", tty

    def isatty(self) -> bool:
        return self.tty

    def write(self, s: str) -> None:
        self.text += s

    def flush(self) -> None:
        pass


def test_progress_live_on_a_terminal_plain_lines_otherwise() -> None:
    from grader.batch.display import BatchDisplay

    tty = _Tty(True)
    p = BatchDisplay(tty, 3)
    p.show(["alice", "bob"])
    p.finished("alice", "graded", 40.0)
    p.finished("bob", "timed_out", 60.0)
    p.show(["carol"])
    p.close()
    assert "bob: timed_out" in tty.text and "2/3" in tty.text
    assert "running: carol  failures: 1" in tty.text and "left ~" in tty.text
    assert "\x1b[K" not in tty.text.replace("\x1b[2K", "")  # drawn by rich, not by hand
    pipe = _Tty(False)
    p = BatchDisplay(pipe, 3)
    p.show(["alice", "bob"])
    p.finished("bob", "timed_out", 60.0)
    p.close()
    assert pipe.text.startswith("[1/3] bob: timed_out (60 s); running: alice  failures: 1")
    assert "\x1b" not in pipe.text and pipe.text.count("\n") == 1
    assert "elapsed 0:00  left ~0:00" in pipe.text
