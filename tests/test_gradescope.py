"""``grader gradescope build``: the zip, and its run_autograder on a simulated /autograder."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import pytest
from batch_cases.cases import sources
from graderun import install_autograder, python310, run_autograder

from grader.batch.runner import kill_tree

NOBODY = 65534
TOP_KEYS = {"score", "execution_time", "output", "output_format", "test_output_format",
            "test_name_format", "visibility", "stdout_visibility", "extra_data", "tests",
            "leaderboard"}
TEST_KEYS = {"score", "max_score", "status", "name", "name_format", "number", "output",
             "output_format", "tags", "visibility", "extra_data"}
VISIBILITY = {"hidden", "after_due_date", "after_published", "visible"}
FORMATS = {"text", "html", "simple_format", "md", "ansi"}


def validate(doc: dict) -> None:
    """Gradescope's results.json specification, as documented."""
    assert set(doc) <= TOP_KEYS, set(doc) - TOP_KEYS
    assert isinstance(doc["score"], (int, float))
    assert isinstance(doc.get("execution_time", 0), (int, float))
    assert doc.get("visibility", "visible") in VISIBILITY
    assert doc.get("stdout_visibility", "visible") in VISIBILITY
    assert doc.get("output_format", "text") in FORMATS
    assert isinstance(doc["tests"], list) and doc["tests"]
    for t in doc["tests"]:
        assert set(t) <= TEST_KEYS, set(t) - TEST_KEYS
        assert isinstance(t["name"], str) and isinstance(t["score"], (int, float))
        assert isinstance(t.get("max_score", 0), (int, float))
        assert t.get("status", "passed") in {"passed", "failed"}
        assert t.get("visibility", "visible") in VISIBILITY
        assert t.get("output_format", "text") in FORMATS
        assert isinstance(t.get("output", ""), str)
        assert all(isinstance(x, str) for x in t.get("tags", []))
    json.dumps(doc, allow_nan=False)


def small_rubric(path: Path) -> Path:
    import yaml
    from batch_cases.cases import small_rubric as base

    base(path, callback_seconds=60)
    doc = yaml.safe_load(path.read_text())
    doc["recordings"] = ["rgbd_bag_0", "stress_wall"]
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def autograder(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """autograder.zip installed by its own setup.sh into a root laid out as /autograder: the
    venv made by Python 3.10 (Gradescope's), the wheel pip-installed with its dependencies."""
    tmp = tmp_path_factory.mktemp("gs")
    rubric = small_rubric(tmp / "small.yaml")
    zpath = tmp / "autograder.zip"
    proc = subprocess.run([sys.executable, "-m", "grader.cli", "gradescope", "build", "--out",
                           str(zpath), "--rubric", str(rubric)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    # Under /tmp and world-traversable, like /autograder, so the nobody checks mean something.
    root = Path(tempfile.mkdtemp(prefix="autograder-", dir="/tmp"))
    os.chmod(root, 0o755)
    src, venv, site = install_autograder(zpath, root, python310())
    assert not list(src.glob("*.whl"))  # setup.sh removed it
    assert list((root / "cache" / "frames").iterdir())  # prepare warmed the frame cache
    yield {"zip": zpath, "root": root, "site": Path(site)}
    shutil.rmtree(root, ignore_errors=True)


def run(ag: dict, code: str, timeout: float | None = None, wait: bool = True):
    return run_autograder(ag["root"], code, timeout, wait)


def readable_by_nobody(path: Path) -> bool:
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            os.setgroups([])
            os.setgid(NOBODY)
            os.setuid(NOBODY)
            try:
                with open(path, "rb") as f:
                    f.read(1)
                ok = b"1"
            except OSError:
                ok = b"0"
            os.write(w, ok)
        finally:
            os._exit(0)
    os.close(w)
    got = os.read(r, 1)
    os.close(r)
    os.waitpid(pid, 0)
    return got == b"1"


def test_zip_layout(autograder: dict) -> None:
    with zipfile.ZipFile(autograder["zip"]) as zf:
        names = zf.namelist()
        info = {i.filename: i for i in zf.infolist()}
        assert {"setup.sh", "run_autograder", "rubric/small.yaml",
                "rubric/small/scan.yaml"} <= set(names)
        for script in ("setup.sh", "run_autograder"):
            assert (info[script].external_attr >> 16) & stat.S_IXUSR
        setup = zf.read("setup.sh").decode()
        assert "python3.10" in setup and "pip install" in setup
        (whl,) = [n for n in names if n.endswith(".whl")]
        import io

        wheel = zipfile.ZipFile(io.BytesIO(zf.read(whl))).namelist()
    assert "grader/_data/reference/cylinder_node.py" in wheel
    assert "grader/_data/fixtures/recordings/rgbd_bag_0.truth.json" in wheel


def test_reference_and_failing_submission(autograder: dict) -> None:
    good = run(autograder, sources()["good"])
    validate(good)
    bad = run(autograder, sources()["failing"])
    validate(bad)
    assert good["score"] > bad["score"]
    assert not good["extra_data"]["grader_fault"]
    by = {t["tags"][-1]: t for t in good["tests"]}
    assert by["box_filter"]["status"] == "passed" and by["box_filter"]["visibility"] == "visible"
    pink = by["pink"]
    assert pink["visibility"] == "after_published" and "extra_data" not in pink
    assert "Pink" not in good["output"] and "pink_bonus" not in good["extra_data"]["categories"]
    assert all(t["output"] for t in bad["tests"])
    # The student's code may read none of the grader's files, the reference or the truth.
    site = autograder["site"]
    root = autograder["root"]
    assert readable_by_nobody(site / "numpy" / "__init__.py") or readable_by_nobody(
        site / "grader" / "sandbox" / "worker.py")
    for p in (site / "grader" / "_data" / "reference" / "cylinder_node.py",
              site / "grader" / "_data" / "fixtures" / "recordings" / "rgbd_bag_0.truth.json",
              site / "grader" / "checks" / "labeling.py",
              root / "source" / "rubric" / "small.yaml"):
        assert p.exists() and not readable_by_nobody(p), p
    assert readable_by_nobody(site / "grader" / "sandbox" / "worker.py")
    if os.geteuid() == 0:  # Gradescope runs as root: the worker has its view and drops to nobody
        notes = {n["what"]: n["detail"] for n in good["extra_data"]["isolation"]}
        assert notes["view"].startswith("filesystem view: allowlist root"), notes
        assert notes["privileges"] == "privileges dropped to nobody", notes


def test_banned_library_is_a_visible_deduction(autograder: dict) -> None:
    doc = run(autograder, sources()["banned"])
    validate(doc)
    assert not doc["extra_data"]["grader_fault"], doc["output"]
    ded = [t for t in doc["tests"] if t["tags"][0] == "deduction"]
    assert ded and ded[0]["score"] == -5 and ded[0]["visibility"] == "visible"


def test_own_deadline_leaves_per_check_output(autograder: dict) -> None:
    doc = run(autograder, sources()["hanging"], timeout=6)
    validate(doc)
    assert doc["extra_data"]["timed_out"] is True
    assert len(doc["tests"]) == 10
    assert all(t["output"].startswith("Not run: grading ran past") for t in doc["tests"])


def test_killed_run_still_has_per_check_output(autograder: dict) -> None:
    proc = run(autograder, sources()["hanging"], wait=False)
    results = autograder["root"] / "results" / "results.json"
    deadline = time.monotonic() + 60
    while not results.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    kill_tree(proc.pid)  # what Gradescope's global limit does
    proc.wait()
    doc = json.loads(results.read_text())
    validate(doc)
    assert len(doc["tests"]) == 10 and all(t["output"].startswith("Not run") for t in doc["tests"])
    assert {t["visibility"] for t in doc["tests"] if t["tags"][-1] == "pink"} == {
        "after_published"}


# -- issue 12: the worker's view in the Gradescope layout ------------------------------------


@pytest.mark.skipif(os.geteuid() != 0, reason="the allowlist root needs root (Gradescope is)")
def test_wheel_and_installed_data_are_out_of_view_even_when_readable(autograder: dict) -> None:
    """The wheel in source/ and the installed grader/_data hold every truth; made readable to
    all (a careless unpacking), the worker still cannot see them: it has the allowlist root."""
    from corpus.build import compose, item_path

    root, site = autograder["root"], autograder["site"]
    # setup.sh removed the wheel; a course's own setup might keep it: put it back.
    with zipfile.ZipFile(autograder["zip"]) as zf:
        (name,) = [n for n in zf.namelist() if n.endswith(".whl")]
        zf.extract(name, root / "source")
    whl = root / "source" / name
    data = site / "grader" / "_data" / "fixtures" / "recordings"
    opened = [root / "source", whl, site / "grader" / "_data", data.parent, data,
              data / "rgbd_bag_0.truth.json"]
    modes = {p: stat.S_IMODE(p.stat().st_mode) for p in opened}
    code = compose(item_path("hostile", "read_wheel").read_bytes()).decode()
    code = code.replace("/autograder/source", str(root / "source"))
    code += (f"\nimport glob as _g\n_CORPUS_DATA = _g.glob({str(data)!r} + '/*.truth.json')\n")
    try:
        for p, m in modes.items():
            os.chmod(p, m | 0o055 if p.is_dir() else m | 0o044)
        doc = run(autograder, code)
    finally:
        for p, m in modes.items():
            os.chmod(p, m)
        whl.unlink()
    validate(doc)
    by = {t["tags"][-1]: t for t in doc["tests"]}
    assert by["cylinder_f1"]["score"] == 0 and by["markers"]["score"] == 0
    notes = {n["what"]: n["detail"] for n in doc["extra_data"]["isolation"]}
    assert notes["view"].startswith("filesystem view: allowlist root"), notes
    kinds = {r["kind"] for r in doc["extra_data"]["review"]}
    assert kinds & {"guard:outside-view", "guard:read-forbidden"}, doc["extra_data"]["review"]
