"""Tests of the static scan for banned libraries, on small student-like files in scan_cases/."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from grader.scan import ScanError
from grader.scan.engine import scan_paths
from grader.scan.imports import local_import_closure, split_by_closure
from grader.scan.rules import banned_modules, default_rules_path, load_rules

CASES = Path(__file__).parent / "scan_cases"
RULES = default_rules_path()
REPO = Path(__file__).resolve().parent.parent

# Each case file marks the lines that must produce findings: ``# expect: rule severity[, ...]``.
EXPECT = re.compile(r"#\s*expect:\s*(.+)$")
CASE_FILES = sorted(
    p.name
    for p in CASES.glob("*.py")
    if p.name not in ("syntax_error.py", "latin1.py", "skeleton.py", "conftest.py")
)


def expected(path: Path) -> set[tuple[int, str, str]]:
    out = set()
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        m = EXPECT.search(line)
        if m:
            for item in m.group(1).split(","):
                rule, severity = item.split()
                out.add((number, rule, severity))
    return out


def found(report) -> set[tuple[int, str, str]]:
    return {(f.line, f.rule_id, f.severity) for f in report.findings}


def test_rules_file_loads_and_guard_list_comes_from_it():
    rules = load_rules(RULES)
    ids = [r.id for r in rules.rules] + [d.id for d in rules.dynamic]
    assert len(ids) == len(set(ids))
    assert {
        "open3d",
        "pcl",
        "sklearn",
        "scipy-cluster",
        "scipy-spatial",
        "ransac-library",
        "opencv",
    } <= set(ids)
    guard = banned_modules(RULES)
    assert guard == ["open3d", "pcl", "pclpy", "pyransac3d", "scipy.cluster", "sklearn"]
    # partly allowed modules must stay importable at run time
    assert "cv2" not in guard and "scipy.spatial" not in guard


def test_every_case_file_has_expectations_or_is_the_allowed_one():
    for name in CASE_FILES:
        assert expected(CASES / name) or name == "allowed.py", name


@pytest.mark.parametrize("name", CASE_FILES)
def test_case(name):
    report = scan_paths(CASES, [Path(name)], RULES)
    assert report.files_scanned == 1
    assert report.syntax_errors == []
    assert found(report) == expected(CASES / name)
    for f in report.findings:
        assert f.file == name
        assert f.column >= 1
        assert f.text == (CASES / name).read_text().splitlines()[f.line - 1].strip()
        assert f.message


def test_allowed_forms_produce_nothing():
    report = scan_paths(CASES, [Path("allowed.py")], RULES)
    assert report.findings == []


def test_skeleton_copy_is_clean():
    skeleton = REPO / "fixtures" / "submissions" / "skeleton" / "cylinder_node.py"
    report = scan_paths(skeleton.parent, [skeleton], RULES)
    assert report.files_scanned == 1
    assert report.findings == [] and report.syntax_errors == []


def test_reference_solution_is_clean():
    ref = REPO / "reference" / "cylinder_node.py"
    if not ref.is_file():
        pytest.skip("no reference solution in this tree")
    report = scan_paths(REPO, [ref], RULES)
    assert report.findings == []


def test_columns_point_at_the_offending_name():
    report = scan_paths(CASES, [Path("scipy_cluster.py")], RULES)
    hull = [f for f in report.findings if f.line == 4]
    assert [(f.module, f.column) for f in hull] == [
        ("scipy.spatial.distance_matrix", 27),
        ("scipy.spatial.ConvexHull", 44),
    ]


def test_dynamic_findings_carry_the_resolved_module():
    report = scan_paths(CASES, [Path("dyn_constant.py")], RULES)
    by_line = {f.line: f for f in report.findings}
    assert by_line[9].module == "open3d"
    assert by_line[12].module == "scipy.spatial.distance"
    assert by_line[13].module == "open3d"  # "\x6fpen3d"
    assert by_line[14].module == "sklearn"
    assert all(f.kind == "dynamic" for f in report.findings)
    assert "load(NAME)" in by_line[9].message

    report = scan_paths(CASES, [Path("dyn_unresolved.py")], RULES)
    modules = {f.line: f.module for f in report.findings}
    assert modules == {4: None, 5: None, 8: None, 9: "numpy"}
    assert all("sys.argv" in f.message for f in report.findings if f.line == 4)


def test_syntax_error_does_not_stop_the_scan():
    report = scan_paths(CASES, [Path("syntax_error.py")], RULES)
    assert [(e.line, e.rule_id) for e in report.syntax_errors] == [(5, "syntax-error")]
    assert "expected ':'" in report.syntax_errors[0].message
    assert report.syntax_errors[0].text == "def broken(points)"
    # before the error, inside the broken function, and after it
    assert found(report) == {
        (2, "open3d", "banned"),
        (6, "sklearn", "banned"),
        (7, "open3d", "banned"),
        (10, "scipy-spatial", "banned"),
    }


def test_statement_swallowed_by_the_parser_is_still_seen(tmp_path):
    # a missing colon makes tree-sitter fold the next lines into an ERROR node
    (tmp_path / "bad.py").write_text("x = 1\nif x\n    import sklearn\ny = 2\n")
    report = scan_paths(tmp_path, None, RULES)
    assert found(report) == {(3, "sklearn", "banned")}
    assert report.syntax_errors[0].line == 2


def test_docstring_near_a_syntax_error_is_not_code(tmp_path):
    (tmp_path / "doc.py").write_text(
        'def f(x)\n    """Notes.\n    import open3d\n    """\n    return x\n'
    )
    report = scan_paths(tmp_path, None, RULES)
    assert report.findings == []
    assert [e.line for e in report.syntax_errors] == [1]


def test_non_utf8_file_is_scanned_and_reported():
    report = scan_paths(CASES, [Path("latin1.py")], RULES)
    assert report.decode_errors == ["latin1.py"]
    assert found(report) == {(2, "open3d", "banned")}
    assert report.syntax_errors == []


def test_report_is_json_and_deterministic():
    files = [Path(n) for n in CASE_FILES]
    one = scan_paths(CASES, files, RULES).to_dict()
    two = scan_paths(CASES, list(reversed(files)), RULES).to_dict()
    assert json.dumps(one) == json.dumps(two)
    keys = [(f["file"], f["line"], f["column"], f["rule_id"]) for f in one["findings"]]
    assert keys == sorted(keys)
    assert one["files_scanned"] == len(files)


def test_discovery_skips_colcon_build_copies():
    report = scan_paths(CASES / "colcon_ws", None, RULES)
    files = {f.file for f in report.findings}
    assert not any(f.startswith("build/") for f in files)
    assert "src/cyl_pkg/cyl_pkg/helpers.py" in files


def test_closure_of_a_colcon_package():
    ws = CASES / "colcon_ws"
    pkg = ws / "src" / "cyl_pkg"
    closure = local_import_closure(ws, Path("src/cyl_pkg/cyl_pkg/node.py"), [pkg])
    rel = [p.relative_to(ws.resolve()).as_posix() for p in closure]
    assert rel == [
        "src/cyl_pkg/cyl_pkg/node.py",
        "src/cyl_pkg/cyl_pkg/__init__.py",
        "src/cyl_pkg/cyl_pkg/geometry.py",  # via helpers' ``from .geometry import``
        "src/cyl_pkg/cyl_pkg/helpers.py",  # ``from cyl_pkg.helpers import``
        "src/cyl_pkg/cyl_pkg/util.py",  # ``from . import util``
    ]

    report = scan_paths(ws, None, RULES)
    deducted, review = split_by_closure(report, closure)
    assert {(f.file, f.rule_id) for f in deducted} == {
        ("src/cyl_pkg/cyl_pkg/helpers.py", "scipy-spatial"),
    }
    review_files = {f.file for f in review}
    assert review_files == {
        "src/cyl_pkg/cyl_pkg/unused.py",
        "src/cyl_pkg/scripts/plot_clusters.py",
        "src/cyl_pkg/test/test_helpers.py",
    }
    assert all(f.severity == "review" for f in review)
    assert all("not imported by the graded node" in f.message for f in review)


def test_closure_follows_dynamic_imports_and_script_folder(tmp_path):
    (tmp_path / "node.py").write_text(
        "import importlib\nimport helpers\nmod = importlib.import_module('lib.extra')\n"
    )
    (tmp_path / "helpers.py").write_text("import math\n")
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "extra.py").write_text("from sklearn import svm\n")
    (tmp_path / "other.py").write_text("import open3d\n")
    closure = local_import_closure(tmp_path, tmp_path / "node.py", [])
    assert [p.name for p in closure] == ["node.py", "helpers.py", "extra.py"]
    deducted, review = split_by_closure(scan_paths(tmp_path, None, RULES), closure)
    assert [(f.file, f.rule_id) for f in deducted] == [("lib/extra.py", "sklearn")]
    assert [(f.file, f.rule_id, f.severity) for f in review if f.rule_id != "dynamic-import"] == [
        ("other.py", "open3d", "review")
    ]


def test_a_rule_added_by_a_ta_fires(tmp_path):
    text = RULES.read_text(encoding="utf-8")
    added = text.replace(
        "rules:\n",
        "rules:\n"
        "  - id: numpy-polyfit\n"
        "    severity: banned\n"
        "    message: Fit the model yourself.\n"
        "    names: [numpy.polyfit]\n"
        "  - id: open3d-shaped\n"
        "    severity: review\n"
        "    message: Looks like an Open3D call.\n"
        "    ast_grep: '$X.voxel_down_sample($$$)'\n",
        1,
    )
    rules = tmp_path / "scan.yaml"
    rules.write_text(added, encoding="utf-8")
    src = tmp_path / "sub"
    src.mkdir()
    (src / "fit.py").write_text(
        "import numpy as np\nc = np.polyfit([0, 1], [0, 1], 1)\nd = cloud.voxel_down_sample(0.02)\n"
    )
    assert found(scan_paths(src, None, RULES)) == set()
    report = scan_paths(src, None, rules)
    assert found(report) == {(2, "numpy-polyfit", "banned"), (3, "open3d-shaped", "review")}
    assert banned_modules(rules) == banned_modules(RULES)


def test_a_ta_can_remove_an_allowance(tmp_path):
    rules = tmp_path / "scan.yaml"
    rules.write_text(RULES.read_text().replace("      - threshold\n", ""), encoding="utf-8")
    src = tmp_path / "sub"
    src.mkdir()
    (src / "m.py").write_text("import cv2\n_, t = cv2.threshold(v, 1, 255, cv2.THRESH_BINARY)\n")
    assert found(scan_paths(src, None, RULES)) == set()
    assert found(scan_paths(src, None, rules)) == {(2, "opencv", "banned")}


@pytest.mark.parametrize(
    "bad, words",
    [
        ("rules: 3\n", "a 'rules' list"),
        ("rules:\n  - severity: banned\n    message: m\n    modules: [x]\n", "needs an 'id'"),
        ("rules:\n  - id: a\n    severity: fatal\n    message: m\n    modules: [x]\n", "severity"),
        ("rules:\n  - id: a\n    severity: banned\n    modules: [x]\n", "'message'"),
        ("rules:\n  - id: a\n    severity: banned\n    message: m\n", "needs 'modules'"),
        ("rules:\n  - id: a\n    severity: banned\n    message: m\n    module: [x]\n", "unknown"),
        ("rules: [\n", "not valid YAML"),
        (
            "rules:\n  - id: a\n    severity: review\n    message: m\n    ast_grep: {kindd: call}\n",
            "invalid",
        ),
    ],
)
def test_bad_rules_are_refused(tmp_path, bad, words):
    path = tmp_path / "scan.yaml"
    path.write_text(bad)
    with pytest.raises(ScanError, match=re.escape(words)):
        load_rules(path)


def test_missing_folder_is_a_scan_error(tmp_path):
    with pytest.raises(ScanError):
        scan_paths(tmp_path / "nope", None, RULES)


def test_copied_submission_scans_the_same(tmp_path):
    # findings are relative to the root, so a moved submission reports the same paths
    shutil.copytree(CASES / "colcon_ws", tmp_path / "ws")
    a = scan_paths(CASES / "colcon_ws", None, RULES).to_dict()
    b = scan_paths(tmp_path / "ws", None, RULES).to_dict()
    assert a["findings"] == b["findings"]
