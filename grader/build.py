"""``grader build student``: a wheel without the reference, hidden checks or hidden recordings."""

from __future__ import annotations

import argparse
import ast
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from grader.errors import GraderError
from grader.resources import data_root, package_dir
from grader.yamlfile import load_yaml

EXIT_OK, EXIT_USAGE, EXIT_FAULT = 0, 2, 3
EDITION_FILE = "EDITION"
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "_data", ".pytest_cache")
# Modules that exist only to make what is withheld: the hidden stress scenes' layouts (the
# scene generator runs without it and knows only the public recordings).
HIDDEN_MODULES = ("grader/recordings/stress.py",)


class BuildError(GraderError):
    """A distributable (student wheel, Gradescope zip) cannot be built or leaks what it must not."""


@dataclass
class Withheld:
    """What the student edition must not hold."""

    checks: set[str] = field(default_factory=set)  # public: false, and not self_check
    recordings: set[str] = field(default_factory=set)  # hidden recordings by name
    reference: bool = True


def withheld(rubrics: Path) -> Withheld:
    """Collect the hidden check ids and hidden recordings of every bundled rubric."""
    w = Withheld()
    for path in sorted(rubrics.glob("*.yaml")):
        doc = load_yaml(path.read_text("utf-8")) or {}
        w.recordings |= {str(r) for r in doc.get("hidden_recordings") or []}
        for cat in (doc.get("categories") or {}).values():
            for chk in cat.get("checks") or []:
                # A self_check check runs in the student's `grader check`, so it ships.
                if not chk.get("public", True) and not chk.get("self_check"):
                    w.checks.add(str(chk["id"]))
    return w


def strip_checks(source: str, check_ids: set[str]) -> str:
    """Remove every top-level function registered as one of ``check_ids``.

    Args:
        source: A check module's source.
        check_ids: Hidden check ids.

    Returns:
        The source without those functions (decorators included).
    """
    tree = ast.parse(source)
    cut: list[tuple[int, int]] = []
    for node in tree.body:
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for dec in node.decorator_list:
            if (isinstance(dec, ast.Call) and getattr(dec.func, "id", None) == "register"
                    and dec.args and isinstance(dec.args[0], ast.Constant)
                    and dec.args[0].value in check_ids):
                start = min(d.lineno for d in node.decorator_list)
                cut.append((start, node.end_lineno or node.lineno))
    if not cut:
        return source
    lines = source.splitlines(keepends=True)
    for start, end in sorted(cut, reverse=True):
        lines[start - 1:end] = ["# (a check kept for the real grade is not in this edition)\n"]
    return "".join(lines)


def stage_student_tree(stage: Path, source_root: Path | None = None) -> Withheld:
    """Write a buildable copy of the project holding only what students may have.

    Args:
        stage: An empty folder.
        source_root: The checkout (default: where this grader lives).

    Returns:
        What was withheld.

    Raises:
        BuildError: The checkout has no pyproject.toml or rubrics.
    """
    from grader.selfcheck import public_rubric_doc

    root = source_root or package_dir().parent
    data = data_root() if source_root is None else root
    if not (root / "pyproject.toml").is_file():
        raise BuildError(f"{root}: no pyproject.toml (build from a checkout of the grader)")
    rubrics = data / "rubrics"
    if not rubrics.is_dir():
        raise BuildError(f"{rubrics}: no rubrics to ship")
    w = withheld(rubrics)
    shutil.copytree(root / "grader", stage / "grader", ignore=IGNORE)
    for rel in HIDDEN_MODULES:
        (stage / rel).unlink(missing_ok=True)
    for mod in (stage / "grader" / "checks").glob("*.py"):
        text = mod.read_text("utf-8")
        stripped = strip_checks(text, w.checks)
        if stripped != text:
            mod.write_text(stripped, "utf-8")
    (stage / "grader" / EDITION_FILE).write_text("student\n", "utf-8")
    # Rubrics: hidden checks, emptied categories, hidden recordings and checkoff questions out.
    (stage / "rubrics").mkdir()
    public_recordings: set[str] = set()
    for path in sorted(rubrics.glob("*.yaml")):
        doc = public_rubric_doc(load_yaml(path.read_text("utf-8")) or {})
        doc.pop("questions", None)
        public_recordings |= set(doc.get("recordings") or [])
        if doc.get("timing", {}).get("recording"):
            public_recordings.add(doc["timing"]["recording"])
        (stage / "rubrics" / path.name).write_text(
            "# Student edition: checks kept for the real grade are not listed here.\n"
            + yaml.safe_dump(doc, sort_keys=False), "utf-8")
        support = rubrics / path.stem
        if support.is_dir():
            dest = stage / "rubrics" / path.stem
            dest.mkdir()
            scan = doc.get("scan_rules")
            for f in support.iterdir():
                if f.is_file() and scan and f.name == Path(scan).name:
                    shutil.copy2(f, dest / f.name)
    recs = data / "fixtures" / "recordings"
    (stage / "fixtures" / "recordings").mkdir(parents=True)
    for name in sorted(public_recordings - w.recordings):
        if (recs / name).exists():
            src = recs / name
            if src.is_dir():
                shutil.copytree(src, stage / "fixtures" / "recordings" / name)
            else:
                shutil.copy2(src, stage / "fixtures" / "recordings" / name)
        truth = recs / f"{name}.truth.json"
        if truth.is_file():
            shutil.copy2(truth, stage / "fixtures" / "recordings" / truth.name)
    if (root / "README.md").is_file():
        shutil.copy2(root / "README.md", stage / "README.md")
    py = (root / "pyproject.toml").read_text("utf-8")
    py = re.sub(r'^(version\s*=\s*")([^"+]+)"', r'\1\2+student"', py, count=1, flags=re.M)
    # The reference never goes in; only rubrics and the public recordings are force-included.
    py = re.sub(r'^"reference"\s*=.*\n', "", py, flags=re.M)
    (stage / "pyproject.toml").write_text(py, "utf-8")
    return w


def wheel_leaks(wheel: Path, w: Withheld) -> list[str]:
    """What a built wheel holds that it must not (empty when clean)."""
    leaks = []
    with zipfile.ZipFile(wheel) as zf:
        for name in zf.namelist():
            parts = name.split("/")
            if "reference" in parts:
                leaks.append(f"{name}: the reference solution")
            if name in HIDDEN_MODULES:
                leaks.append(f"{name}: a module that makes what is withheld")
            for rec in w.recordings:
                if any(p == rec or p.startswith(f"{rec}.") for p in parts):
                    leaks.append(f"{name}: hidden recording {rec}")
            text = zf.read(name).decode("utf-8", errors="replace") if name.endswith(".py") else ""
            leaks += [f"{name}: names hidden recording {rec}" for rec in sorted(w.recordings)
                      if text and re.search(rf"\b{re.escape(rec)}\b", text)]
            if text and "/checks/" in name:
                for cid in w.checks:
                    if re.search(rf"@register\(\s*['\"]{re.escape(cid)}['\"]", text):
                        leaks.append(f"{name}: hidden check {cid}")
            if name.endswith(".yaml") and "/rubrics/" in name:
                doc = load_yaml(zf.read(name)) or {}
                for cat in (doc.get("categories") or {}).values() if isinstance(doc, dict) else []:
                    for chk in cat.get("checks") or []:
                        if not chk.get("public", True) or chk.get("id") in w.checks:
                            leaks.append(f"{name}: hidden check {chk.get('id')}")
    return leaks


def build_student_wheel(out_dir: Path, source_root: Path | None = None) -> Path:
    """Build the student edition's wheel into ``out_dir``.

    Args:
        out_dir: Where the wheel goes.
        source_root: The checkout (default: this grader's).

    Returns:
        The wheel's path.

    Raises:
        BuildError: The build failed, or the wheel holds something withheld.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="grader-student-") as tmp:
        stage = Path(tmp) / "stage"
        stage.mkdir()
        w = stage_student_tree(stage, source_root)
        wheels = Path(tmp) / "wheels"
        cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels)]
        try:
            import hatchling  # noqa: F401 - present: build offline, without isolation
            cmd.append("--no-build-isolation")
        except ImportError:
            pass
        proc = subprocess.run([*cmd, str(stage)], capture_output=True, text=True)
        if proc.returncode != 0:
            raise BuildError(f"pip wheel failed:\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
        built = sorted(wheels.glob("*.whl"))
        if len(built) != 1:
            raise BuildError(f"pip wheel made {len(built)} wheels, expected one")
        leaks = wheel_leaks(built[0], w)
        if leaks:
            raise BuildError("the student wheel holds withheld files:\n" + "\n".join(leaks))
        dest = out_dir / built[0].name
        shutil.copy2(built[0], dest)
    return dest


def cli_build_student(args: argparse.Namespace) -> int:
    """``grader build student --out DIR``."""
    try:
        wheel = build_student_wheel(Path(args.out))
    except BuildError as exc:
        print(f"grader build student: {exc}", file=sys.stderr)
        return EXIT_FAULT
    print(f"student edition: {wheel}")
    return EXIT_OK
