"""Run the real ``grader`` CLI in a subprocess, on a small rubric and recording set."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
RECORDINGS = REPO / "fixtures" / "recordings"
SKELETON = REPO / "fixtures" / "submissions" / "skeleton" / "cylinder_node.py"
REFERENCE = REPO / "reference" / "cylinder_node.py"

# Fields that hold measured times: everything else in results.json must repeat exactly.
TIMING_KEYS = {"execution_time", "seconds", "durations", "reference_durations", "simulation",
               "reference_simulation", "wall_seconds", "stretch", "grader_traceback"}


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


def install_autograder(zpath: Path, root: Path, base_python: str) -> tuple[Path, Path, Path]:
    """Lay out ``root`` as Gradescope's setup.sh does, up to ``prepare``.

    The zip is unpacked into ``root/source`` (keeping its file modes) and its wheel installed
    into a venv ``root/venv`` made by ``base_python``; the grader's dependencies come from this
    interpreter, as pip would have installed them.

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
    venv = root / "venv"
    subprocess.run([base_python, "-m", "venv", "--without-pip", str(venv)], check=True)
    (whl,) = src.glob("*.whl")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"),
                    "install", "-q", "--no-deps", "--no-index", str(whl)], check=True)
    site = subprocess.run([str(venv / "bin" / "python"), "-c", "import sysconfig; print("
                           "sysconfig.get_paths()['purelib'])"], capture_output=True, text=True,
                          check=True).stdout.strip()
    (Path(site) / "_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return src, venv, Path(site)
