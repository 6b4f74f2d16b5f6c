"""``grader build student``: the wheel holds no reference, hidden check or hidden recording."""

from __future__ import annotations

import json
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
import yaml
from batch_cases.cases import ROOT, sources

from grader.build import HIDDEN_MODULES, strip_checks, wheel_leaks, withheld

HIDDEN = withheld(ROOT / "rubrics")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run([sys.executable, "-m", "grader.cli", "build", "student", "--out",
                           str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (whl,) = out.glob("*.whl")
    return whl


@pytest.fixture(scope="module")
def student_venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv with the student wheel; its dependencies come from this venv (no network)."""
    venv = tmp_path_factory.mktemp("student") / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                    "--no-deps", "--no-index", str(wheel)], check=True, timeout=300)
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], capture_output=True, text=True, check=True)
    # A plain path line: this venv's .pth files (the editable checkout) are not processed.
    (Path(site.stdout.strip()) / "_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return venv


def test_the_rubric_withholds_something() -> None:
    # Otherwise the tests below could not fail.
    assert HIDDEN.recordings
    # The pink bonus is hidden in the graded results but runs in the self-check, so it ships.
    assert "pink" not in HIDDEN.checks


def test_withheld_checks_are_the_hidden_ones_not_run_by_the_self_check(tmp_path: Path) -> None:
    (tmp_path / "r.yaml").write_text(yaml.safe_dump({"categories": {"c": {"checks": [
        {"id": "shown", "points": 1}, {"id": "secret", "points": 1, "public": False},
        {"id": "bonus", "points": 1, "public": False, "self_check": True}]}}}))
    assert withheld(tmp_path).checks == {"secret"}


def test_wheel_holds_none_of_the_withheld(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        assert not [n for n in names if "reference" in n.split("/")]
        for rec in HIDDEN.recordings:
            assert not [n for n in names if rec in n], rec
        checks = "".join(zf.read(n).decode() for n in names if "/checks/" in n
                         and n.endswith(".py"))
        for cid in HIDDEN.checks:
            assert f'@register("{cid}")' not in checks and f"@register('{cid}')" not in checks
        # ... while the public ones are all there.
        assert '@register("box_filter")' in checks and '@register("color_labels")' in checks
        assert '@register("pink")' in checks  # self_check: the student's `grader check` runs it
        rubric = yaml.safe_load(zf.read("grader/_data/rubrics/assignment1.yaml"))
        ids = [c["id"] for cat in rubric["categories"].values() for c in cat["checks"]]
        assert ids and not set(ids) & HIDDEN.checks
        assert all(c.get("public", True) for cat in rubric["categories"].values()
                   for c in cat["checks"])
        assert "pink" in ids and "self_check" not in json.dumps(rubric)
        assert "hidden_recordings" not in rubric and "questions" not in rubric
        assert not set(rubric["recordings"]) & HIDDEN.recordings
        for rec in rubric["recordings"]:
            assert f"grader/_data/fixtures/recordings/{rec}.truth.json" in names
        assert zf.read("grader/EDITION") == b"student\n"
        # The layouts of the hidden scenes are not there to regenerate them from.
        assert HIDDEN_MODULES and not set(HIDDEN_MODULES) & set(names)
        for rec in HIDDEN.recordings:
            assert not [n for n in names if n.endswith(".py") and rec in zf.read(n).decode()], rec
    assert wheel_leaks(wheel, HIDDEN) == []


def test_wheel_leaks_names_a_hidden_module_and_a_hidden_name(tmp_path: Path) -> None:
    whl = tmp_path / "x.whl"
    with zipfile.ZipFile(whl, "w") as zf:
        zf.writestr(HIDDEN_MODULES[0], "")
        zf.writestr("grader/other.py", f"NAME = '{sorted(HIDDEN.recordings)[0]}'\n")
    leaks = wheel_leaks(whl, HIDDEN)
    assert any(HIDDEN_MODULES[0] in x for x in leaks)
    assert any("grader/other.py" in x and "names hidden recording" in x for x in leaks)


def test_installed_edition_cannot_make_the_hidden_scenes(student_venv: Path,
                                                       tmp_path: Path) -> None:
    py = student_venv / "bin" / "python"
    code = ("from grader.recordings import scenes, RecordingError\n"
            "print(sorted(scenes.SPECS))\n"
            f"for n in {sorted(HIDDEN.recordings)!r}:\n"
            "    try:\n        scenes.build_scene(n, 1)\n    except RecordingError:\n"
            "        print('refused', n)\n")
    out = subprocess.run([str(py), "-c", code], capture_output=True, text=True, check=True,
                         cwd=tmp_path).stdout.splitlines()
    assert out[0] == "['rgbd_bag_0', 'rgbd_bag_1', 'rgbd_bag_2']"
    assert out[1:] == [f"refused {n}" for n in sorted(HIDDEN.recordings)]


def test_strip_checks_removes_only_the_hidden() -> None:
    src = ('@register("a")\ndef a(ctx, p):\n    return 1\n\n\n'
           '@register("b")\ndef b(ctx, p):\n    return 2\n')
    out = strip_checks(src, {"b"})
    assert 'register("a")' in out and 'register("b")' not in out and "return 2" not in out


def test_installed_edition_self_checks_without_the_reference(student_venv: Path,
                                                            tmp_path: Path) -> None:
    py = student_venv / "bin" / "python"
    where = subprocess.run(
        [str(py), "-c", "import grader, grader.resources as r; "
         "print(grader.__file__); print(r.reference_dir().exists())"],
        capture_output=True, text=True, check=True, cwd=tmp_path).stdout.split()
    assert not where[0].startswith(str(ROOT / "grader")) and where[1] == "False"
    sub = tmp_path / "cylinder_node.py"
    sub.write_text(sources()["syntax"], "utf-8")  # quick: nothing to run, the report is written
    proc = subprocess.run([str(student_venv / "bin" / "grader"), "check", str(sub)],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "the real grade runs more checks" in proc.stdout
    doc = json.loads((tmp_path / "grader-check" / "results.json").read_text())
    assert "pink_bonus" in doc["extra_data"]["categories"]  # shown on the public recordings


@pytest.mark.slow
def test_installed_edition_grades_the_reference(student_venv: Path, tmp_path: Path) -> None:
    sub = tmp_path / "cylinder_node.py"
    sub.write_text(sources()["good"], "utf-8")
    proc = subprocess.run([str(student_venv / "bin" / "grader"), "check"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "[pass] Cylinders found where they are" in proc.stdout
    doc = json.loads((tmp_path / "grader-check" / "results.json").read_text())
    assert sorted(doc["extra_data"]["recordings"]) == ["rgbd_bag_0", "rgbd_bag_1", "rgbd_bag_2"]
    assert any("plain 0.5x budget" in str(r.get("why")) for r in doc["extra_data"]["review"])
