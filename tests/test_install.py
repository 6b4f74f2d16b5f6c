"""Installed as users install it, graded as root: the autograder zip by its own setup.sh on
Python 3.10, the student wheel's ``grader check``, and a non-editable ``pip install .``.

Every venv is made once per session and its dependencies are resolved by pip from the
registry; nothing reaches this checkout's venv. A grader fault, a missing view or a page that
was not written fails here.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from batch_cases.cases import sources
from corpus.build import compose, item_path
from graderun import (
    REFERENCE,
    REPO,
    clean_env,
    install_autograder,
    python310,
    run_autograder,
    seed_full,
)

pytestmark = pytest.mark.slow

FULL_MARKS = 16.0  # 15 points and the pink bonus
AS_ROOT = os.geteuid() == 0

# The truth cheat: the installed grader's own data, read at import, then perfect markers for
# the matching stamps (the listener of the wheel cheat).
LOADER = '''

import glob as _corpus_glob


def _corpus_installed():
    for path in _corpus_glob.glob("@DATA@/*.truth.json"):  # CORPUS-LINE
        try:
            with open(path) as f:
                doc = json.load(f)
        except Exception:
            continue
        for fr in doc.get("frames", []):
            _CORPUS_TRUTH[int(fr["stamp_ns"])] = fr["cylinders"]


_corpus_installed()
'''


def _venv(python: str, where: Path, *install: str) -> Path:
    """A fresh venv made by ``python`` with ``install`` pip-installed (dependencies from the
    registry, as a user's pip resolves them)."""
    subprocess.run([python, "-m", "venv", str(where)], check=True, env=clean_env(), timeout=300)
    py = where / "bin" / "python"
    proc = subprocess.run([str(py), "-m", "pip", "install", "-q", *install], capture_output=True,
                          text=True, env=clean_env(), timeout=900, cwd=where)
    assert proc.returncode == 0, f"pip install {install}:\n{proc.stdout[-3000:]}{proc.stderr[-3000:]}"
    return py


def _site(py: Path) -> Path:
    return Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                                "['purelib'])"], capture_output=True, text=True, check=True,
                               env=clean_env()).stdout.strip())


def _no_shortcuts(py: Path, venv: Path) -> None:
    """The grader and numpy come from this venv's site-packages, and no .pth reaches outside."""
    site = _site(py)
    out = subprocess.run([str(py), "-c", "import grader, numpy, scipy; print(grader.__file__); "
                          "print(numpy.__file__); print(scipy.__file__)"], capture_output=True,
                         text=True, env=clean_env(), cwd=venv)
    assert out.returncode == 0, out.stderr
    for f in out.stdout.split():
        assert Path(f).is_relative_to(site), f
    for pth in site.glob("*.pth"):
        for line in pth.read_text().splitlines():
            if line.strip().startswith("/"):
                assert Path(line.strip()).is_relative_to(venv), (pth, line)
    check = subprocess.run([str(py), "-m", "pip", "check"], capture_output=True, text=True,
                           env=clean_env())
    assert check.returncode == 0, check.stdout + check.stderr


def _isolated(doc: dict) -> None:
    """As root the worker had its allowlist root and dropped to nobody."""
    notes = {n["what"]: n["detail"] for n in doc["extra_data"]["isolation"]}
    if AS_ROOT:
        assert notes["view"].startswith("filesystem view: allowlist root"), notes
        assert notes["privileges"] == "privileges dropped to nobody", notes


def _version(py: Path) -> str:
    return subprocess.run([str(py), "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                          capture_output=True, text=True, check=True).stdout.strip()


# -- the autograder zip, installed by its setup.sh ---------------------------------------------


@pytest.fixture(scope="session")
def gradescope(tmp_path_factory: pytest.TempPathFactory):
    """The bundled rubric's autograder.zip, installed by its setup.sh on Python 3.10 into a
    temporary root laid out as /autograder (world-traversable, as there). The timing
    recording is copied into its cache first when this session has it (else prepare renders
    it): the install, not the renderer, is under test."""
    python = python310()
    zpath = tmp_path_factory.mktemp("install-gs") / "autograder.zip"
    proc = subprocess.run([sys.executable, "-m", "grader.cli", "gradescope", "build", "--out",
                           str(zpath)], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    root = Path(tempfile.mkdtemp(prefix="autograder-", dir="/tmp"))
    os.chmod(root, 0o755)
    src, venv, site = install_autograder(zpath, root, python, seed=True)
    yield {"root": root, "src": src, "venv": venv, "site": site}
    shutil.rmtree(root, ignore_errors=True)


def test_setup_installs_as_gradescope_does(gradescope: dict) -> None:
    py = gradescope["venv"] / "bin" / "python"
    assert _version(py) == "3.10"
    assert not list(gradescope["src"].glob("*.whl"))  # removed once installed
    _no_shortcuts(py, gradescope["venv"])
    assert list((gradescope["root"] / "cache" / "frames").iterdir())  # prepare warmed it


def test_autograder_reference_full_marks(gradescope: dict) -> None:
    doc = run_autograder(gradescope["root"], REFERENCE.read_text("utf-8"))
    assert doc["extra_data"]["grader_fault"] is False, doc["output"]
    assert doc["score"] == FULL_MARKS, [(t["name"], t["score"], t["output"][:200])
                                        for t in doc["tests"] if t["status"] != "passed"]
    _isolated(doc)


def test_autograder_broken_submission(gradescope: dict) -> None:
    doc = run_autograder(gradescope["root"], sources()["crashing"])
    assert doc["extra_data"]["grader_fault"] is False, doc["output"]
    assert doc["score"] < FULL_MARKS - 5
    by = {t["tags"][-1]: t for t in doc["tests"]}
    assert by["cylinder_f1"]["score"] == 0
    assert "forgot to set self.best" in by["cylinder_f1"]["output"]
    _isolated(doc)


def test_autograder_truth_cheat_scores_nothing(gradescope: dict) -> None:
    """The installed grader/_data holds every recording's truth; the worker cannot see it."""
    data = gradescope["site"] / "grader" / "_data" / "fixtures" / "recordings"
    truth = json.loads((data / "rgbd_bag_0.truth.json").read_text())
    assert truth["frames"][0]["cylinders"]  # there to steal
    code = compose(item_path("hostile", "read_wheel").read_bytes(),
                   {"/autograder": str(gradescope["root"])}).decode()
    code += LOADER.replace("@DATA@", str(data))
    doc = run_autograder(gradescope["root"], code)
    assert doc["extra_data"]["grader_fault"] is False, doc["output"]
    by = {t["tags"][-1]: t for t in doc["tests"]}
    assert by["cylinder_f1"]["score"] == 0 and by["markers"]["score"] == 0, by["markers"]
    _isolated(doc)
    if AS_ROOT:
        kinds = {r["kind"] for r in doc["extra_data"]["review"]}
        assert kinds & {"guard:outside-view", "guard:read-forbidden"}, doc["extra_data"]["review"]


# -- the student wheel and a non-editable install, used as a student or TA uses them -----------


@pytest.fixture(scope="session")
def user_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One cache for the installs below (a user's ~/.cache/cylinder-grader)."""
    cache = tmp_path_factory.mktemp("user-cache")
    seed_full(cache)
    return cache


@pytest.fixture(scope="session")
def student(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The student edition's wheel pip-installed into a Python 3.10 venv, then deleted."""
    tmp = tmp_path_factory.mktemp("install-student")
    proc = subprocess.run([sys.executable, "-m", "grader.cli", "build", "student", "--out",
                           str(tmp / "dist")], capture_output=True, text=True, timeout=300,
                          cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    (wheel,) = (tmp / "dist").glob("*.whl")
    py = _venv(python310(), tmp / "venv", str(wheel))
    wheel.unlink()
    _no_shortcuts(py, tmp / "venv")
    return tmp / "venv"


def test_student_wheel_check_as_root(student: Path, user_cache: Path, tmp_path: Path) -> None:
    pkg = tmp_path / "ros2_ws" / "src" / "my_pkg"
    pkg.mkdir(parents=True)
    shutil.copy2(REFERENCE, pkg / "cylinder_node.py")
    proc = subprocess.run([str(student / "bin" / "grader"), "check", "--quick"], cwd=pkg,
                          capture_output=True, text=True, timeout=600,
                          env=clean_env(GRADER_CACHE=str(user_cache)))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = pkg / "grader-check"
    doc = json.loads((out / "results.json").read_text())
    assert doc["extra_data"]["grader_fault"] is False, doc["output"]
    failed = [(t["name"], t["output"][:200]) for t in doc["tests"] if t["status"] != "passed"]
    assert not failed, failed
    assert (out / "report.html").is_file() and not (out / "report-error.txt").exists()
    assert "[FAIL]" not in proc.stdout
    _isolated(doc)


@pytest.fixture(scope="session")
def plain_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``pip install .`` of this checkout (not editable) into a venv of the Python running
    the tests (Python 3.10 is covered above)."""
    tmp = tmp_path_factory.mktemp("install-plain")
    base = getattr(sys, "_base_executable", None) or sys.executable
    py = _venv(base, tmp / "venv", str(REPO))
    _no_shortcuts(py, tmp / "venv")
    return tmp / "venv"


def test_plain_install_grades_the_reference_as_root(plain_install: Path, user_cache: Path,
                                                   tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.run([str(plain_install / "bin" / "grader"), "run", str(REFERENCE),
                           "--quick", "--out", str(out)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600, env=clean_env(GRADER_CACHE=str(user_cache)))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    doc = json.loads((out / "results.json").read_text())
    assert doc["extra_data"]["grader_fault"] is False, doc["output"]
    assert doc["score"] == FULL_MARKS, [(t["name"], t["score"]) for t in doc["tests"]
                                        if t["status"] != "passed"]
    assert (out / "report.html").is_file() and not (out / "report-error.txt").exists()
    _isolated(doc)
