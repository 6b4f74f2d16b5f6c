"""Run the real ``grader`` CLI in a subprocess, on a small rubric and recording set."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
RECORDINGS = REPO / "fixtures" / "recordings"
SKELETON = REPO / "fixtures" / "submissions" / "skeleton" / "cylinder_node.py"
REFERENCE = REPO / "reference" / "cylinder_node.py"
PYENV_310 = "/root/.pyenv/versions/3.10.13/bin/python3"

# Fields that hold measured times: everything else in results.json must repeat exactly.
TIMING_KEYS = {"execution_time", "seconds", "durations", "reference_durations", "simulation",
               "reference_simulation", "wall_seconds", "stretch", "grader_traceback",
               "budget"}  # budget: the seconds each job was given, measured as the run went


def small_rubric(tmp: Path, *, timing_frames: int = 2, **limits) -> Path:
    """A copy of the bundled rubric with fewer timing frames (and optional limit overrides)."""
    src = REPO / "rubrics" / "assignment1.yaml"
    doc = yaml.safe_load(src.read_text())
    doc["timing"]["frames"] = timing_frames
    doc["limits"].update(limits)
    doc["scan_rules"] = str(REPO / "rubrics" / doc["scan_rules"])
    doc["questions"] = str(REPO / "rubrics" / doc["questions"])
    out = tmp / "rubric.yaml"
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


def bags(tmp: Path, names: list[str]) -> Path:
    """A --bags folder holding copies of some bundled recordings with their truth."""
    out = tmp / "bags"
    out.mkdir(exist_ok=True)
    for n in names:
        shutil.copytree(RECORDINGS / n, out / n)
        shutil.copy2(RECORDINGS / f"{n}.truth.json", out / f"{n}.truth.json")
    return out


def grader(*args: str, timeout: float = 900, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run ``python -m grader.cli ARGS`` and return the completed process."""
    e = dict(os.environ)
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "grader.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=e, cwd=REPO)


def results(out: Path) -> dict:
    return json.loads((out / "results.json").read_text())


def strip_timing(doc):
    """results.json without the fields that hold measured times.

    The lag check's text quotes measured milliseconds, so only its score is compared.
    """
    if isinstance(doc, dict) and "tests" in doc:
        doc = dict(doc)
        doc["tests"] = [
            {k: v for k, v in t.items() if k != "output"} if "lag" in t.get("tags", []) else t
            for t in doc["tests"]
        ]
    if isinstance(doc, dict):
        return {k: strip_timing(v) for k, v in doc.items() if k not in TIMING_KEYS}
    if isinstance(doc, list):
        return [strip_timing(v) for v in doc]
    return doc


def scores(doc: dict) -> dict[str, float]:
    return {t["tags"][1]: t["score"] for t in doc["tests"]}


def python310() -> str:
    """The Python 3.10 that installs are tested on: Gradescope's (Ubuntu 22.04) and the floor
    in pyproject.toml. ``GRADER_TEST_PYTHON310``, pyenv's 3.10.13, or ``python3.10`` on PATH.

    Returns:
        Its path.

    Raises:
        pytest.fail: None is there (a failure, not a skip: the install is then untested).
    """
    for cand in (os.environ.get("GRADER_TEST_PYTHON310"), PYENV_310, shutil.which("python3.10")):
        if cand and os.access(cand, os.X_OK):
            return cand
    pytest.fail(f"no Python 3.10 to test the install on: not {PYENV_310}, nor python3.10 on "
                "PATH; install one (pyenv install 3.10.13) or set GRADER_TEST_PYTHON310")


def clean_env(**extra: str) -> dict[str, str]:
    """This environment without what points a Python at this checkout's venv or cache."""
    env = {k: v for k, v in os.environ.items()
           if k not in {"VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME", "GRADER_CACHE"}}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if not p.startswith(str(REPO)))
    env.update(extra)
    return env


def seed_full(cache: Path) -> bool:
    """Copy the bundled rubric's full-resolution timing recording from this session's cache
    into ``cache`` when it is current here, so that each install does not render it again
    (a minute of rendering, not what an install test is about). Copied, not linked: prepare
    locks what is in its cache.

    Args:
        cache: Another grader cache folder.

    Returns:
        Whether it was copied (else the install renders it).
    """
    from grader.recordings.generate import is_full_current
    from grader.resources import cache_dir

    name = yaml.safe_load((REPO / "rubrics" / "assignment1.yaml").read_text())["timing"]["recording"]
    if not is_full_current(name):
        return False
    src, dest = cache_dir() / "full", cache / "full"
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copytree(src / name, dest / name)
    for suffix in (".truth.json", ".generator"):
        shutil.copy2(src / f"{name}{suffix}", dest / f"{name}{suffix}")
    return True


def install_autograder(zpath: Path, root: Path, python: str, quick: bool = True,
                       seed: bool = False) -> tuple[Path, Path, Path]:
    """Install ``autograder.zip`` into ``root`` as Gradescope does: unpacked into
    ``root/source`` (file modes kept), ``run_autograder`` copied to ``root``, then the zip's own
    ``setup.sh`` run (its venv made by ``python``, the wheel pip-installed with the dependencies
    pip resolves, the wheel removed, ``prepare``).

    Args:
        zpath: The zip ``grader gradescope build`` wrote.
        root: An empty folder laid out as ``/autograder``.
        python: The interpreter setup.sh makes the venv from.
        quick: Prepare the bundled 320x180 recordings (``GRADER_GS_QUICK=1``), as the tests
            grade.
        seed: Put the timing recording into the root's cache first (:func:`seed_full`).

    Returns:
        ``(source folder, venv folder, the venv's site-packages)``.
    """
    src = root / "source"
    with zipfile.ZipFile(zpath) as zf:
        zf.extractall(src)
        for info in zf.infolist():
            mode = (info.external_attr >> 16) & 0o777
            if mode:
                os.chmod(src / info.filename, mode)
    shutil.copy2(src / "run_autograder", root / "run_autograder")
    if seed:
        seed_full(root / "cache")
    env = clean_env(AUTOGRADER_ROOT=str(root), GRADER_SETUP_PYTHON=python)
    if quick:
        env["GRADER_GS_QUICK"] = "1"
    proc = subprocess.run(["bash", str(src / "setup.sh")], cwd=src, env=env, capture_output=True,
                          text=True, timeout=1200)
    assert proc.returncode == 0, f"setup.sh failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    venv = root / "venv"
    site = subprocess.run([str(venv / "bin" / "python"), "-c", "import sysconfig; print("
                           "sysconfig.get_paths()['purelib'])"], capture_output=True, text=True,
                          check=True, env=clean_env()).stdout.strip()
    return src, venv, Path(site)


def run_autograder(root: Path, code: str, timeout: float | None = None,
                   wait: bool = True) -> dict | subprocess.Popen:
    """Write ``code`` as ``root/submission/cylinder_node.py`` and run ``root/run_autograder`` as
    Gradescope does (on the bundled 320x180 recordings).

    Args:
        root: A root installed by :func:`install_autograder`.
        code: The submission's node.
        timeout: ``GRADER_GS_TIMEOUT`` (the autograder's own deadline), seconds.
        wait: Wait and return ``results.json``; else return the running process.

    Returns:
        The results document, or the process.
    """
    shutil.rmtree(root / "submission", ignore_errors=True)
    shutil.rmtree(root / "results", ignore_errors=True)
    (root / "submission").mkdir()
    (root / "submission" / "cylinder_node.py").write_text(code, "utf-8")
    env = clean_env(AUTOGRADER_ROOT=str(root), GRADER_GS_QUICK="1")
    if timeout:
        env["GRADER_GS_TIMEOUT"] = str(timeout)
    cmd = ["bash", str(root / "run_autograder")]
    if not wait:
        return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return json.loads((root / "results" / "results.json").read_text())
