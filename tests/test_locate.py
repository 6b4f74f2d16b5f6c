"""Locating the node: candidates, deterministic choice, import names and roots, problems."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

from grader.intake import Located, Workspace, locate, open_submission

NODE = """import rclpy
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
{imports}

class {name}(Node):
    def __init__(self):
        super().__init__('cylinder_processor_node')
        self.sub = self.create_subscription(PointCloud2, '/oakd/points', self.cb, 10)

    def cb(self, msg):
        pass
"""
PIPELINE = """import numpy as np

class CylinderPipeline:
    def box_filter(self, pts, colors):
        return pts, colors

    def downsample(self, pts, colors):
        return pts, colors
"""


def node(name: str = "CylinderProcessorNode", imports: str = "") -> str:
    return NODE.format(name=name, imports=imports)


def ws_from(tmp_path: Path, files: dict[str, str | bytes]) -> Workspace:
    src = tmp_path / "sub.zip"
    with zipfile.ZipFile(src, "w") as z:
        for n, data in files.items():
            z.writestr(n, data)
    return open_submission(src, tmp_path / "out")


def chosen(loc: Located) -> list[str]:
    return [c["file"] for c in loc.candidates if c["chosen"]]


def test_skeleton_single_file(tmp_path: Path) -> None:
    ws = ws_from(tmp_path, {"cylinder_node.py": PIPELINE + node()})
    loc = locate(ws)
    assert loc.graded_file == "cylinder_node.py"
    assert loc.module_name == "cylinder_node"
    assert loc.node_class == "CylinderProcessorNode"
    assert loc.pipeline_class == "CylinderPipeline"
    assert loc.pipeline_file == "cylinder_node.py"
    assert loc.import_roots == [ws.root]
    assert loc.nothing_gradable is None
    assert "only such file" in loc.reason


def test_colcon_workspace_imports_its_own_package(tmp_path: Path) -> None:
    ws = ws_from(
        tmp_path,
        {
            "ws/src/my_pkg/package.xml": "<package><name>my_pkg</name></package>",
            "ws/src/my_pkg/setup.py": "package_name = 'my_pkg'\n",
            "ws/src/my_pkg/my_pkg/__init__.py": "",
            "ws/src/my_pkg/my_pkg/pipeline.py": PIPELINE.replace("import numpy as np\n", ""),
            "ws/src/my_pkg/my_pkg/cylinder_node.py": node(
                imports="from my_pkg.pipeline import CylinderPipeline"
            ),
            "ws/src/my_pkg/test/test_flake8.py": "def test_flake8():\n    pass\n",
        },
    )
    loc = locate(ws)
    assert loc.graded_file == "src/my_pkg/my_pkg/cylinder_node.py"
    assert loc.module_name == "my_pkg.cylinder_node"
    assert loc.pipeline_file == "src/my_pkg/my_pkg/pipeline.py"
    assert loc.pipeline_class == "CylinderPipeline"
    assert loc.import_roots[0] == ws.root / "src" / "my_pkg"
    assert all(p.is_absolute() for p in loc.import_roots)
    code = (
        "import sys, importlib.util\n"
        f"sys.path[:0] = {[str(p) for p in loc.import_roots]!r}\n"
        "from my_pkg.pipeline import CylinderPipeline\n"
        "assert CylinderPipeline().box_filter(1, 2) == (1, 2)\n"
        f"assert importlib.util.find_spec({loc.module_name!r}) is not None\n"
        "print('ok')\n"
    )
    out = subprocess.run(
        [sys.executable, "-I", "-c", code], capture_output=True, text=True, cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_ros_package_without_init_py_still_imports_by_package_name(tmp_path: Path) -> None:
    ws = ws_from(
        tmp_path,
        {
            "cyl_pkg/package.xml": "<package><name>cyl_pkg</name></package>",
            "cyl_pkg/cyl_pkg/node.py": node(
                imports="from cyl_pkg.pipeline import CylinderPipeline"
            ),
            "cyl_pkg/cyl_pkg/pipeline.py": PIPELINE,
            "README.md": "r",
        },
    )
    loc = locate(ws)
    assert loc.module_name == "cyl_pkg.node"
    assert loc.import_roots[0] == ws.root / "cyl_pkg"
    assert loc.pipeline_file == "cyl_pkg/cyl_pkg/pipeline.py"


def test_relative_import_of_the_pipeline(tmp_path: Path) -> None:
    ws = ws_from(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/algo.py": PIPELINE,
            "pkg/node.py": node(imports="from .algo import CylinderPipeline"),
        },
    )
    loc = locate(ws)
    assert loc.module_name == "pkg.node"
    assert loc.pipeline_file == "pkg/algo.py"
    assert loc.import_roots[0] == ws.root


def test_two_nodes_prefer_the_one_with_the_pipeline(tmp_path: Path) -> None:
    files = {
        "a_node.py": node(),  # shorter and first alphabetically, but no pipeline
        "src/detector_node.py": node(imports="from pipeline import CylinderPipeline"),
        "src/pipeline.py": PIPELINE,
    }
    loc = locate(ws_from(tmp_path, files))
    assert loc.graded_file == "src/detector_node.py"
    assert "also defines or imports the pipeline" in loc.reason
    by_file = {c["file"]: c for c in loc.candidates}
    assert by_file["a_node.py"]["chosen"] is False
    assert "also defines or imports the pipeline" in by_file["a_node.py"]["why"]
    assert by_file["src/detector_node.py"]["chosen"] is True
    assert loc.import_roots[0] == loc.import_roots[0].parent / "src"


def test_two_equal_nodes_shortest_path_then_alphabetical(tmp_path: Path) -> None:
    loc = locate(
        ws_from(
            tmp_path, {"old/cylinder_node.py": node(), "b_node.py": node(), "a_node.py": node()}
        )
    )
    assert loc.graded_file == "a_node.py"
    assert "first alphabetically" in loc.reason
    assert len([c for c in loc.candidates if c["kind"] == "node"]) == 3
    assert chosen(loc) == ["a_node.py"]
    (tmp_path / "again").mkdir()
    again = locate(
        ws_from(
            tmp_path / "again",
            {"b_node.py": node(), "a_node.py": node(), "old/cylinder_node.py": node()},
        )
    )
    assert again.graded_file == loc.graded_file


def test_entry_point_breaks_the_tie(tmp_path: Path) -> None:
    loc = locate(
        ws_from(
            tmp_path,
            {
                "pkg/setup.py": "from setuptools import setup\nsetup(entry_points={'console_scripts': "
                "['run = pkg.zz_node:main']})\n",
                "pkg/pkg/__init__.py": "",
                "pkg/pkg/aa_node.py": node(),
                "pkg/pkg/zz_node.py": node(),
            },
        )
    )
    assert loc.graded_file == "pkg/zz_node.py"  # the single top folder pkg/ was unwrapped
    assert loc.module_name == "pkg.zz_node"
    assert "console_scripts" in loc.reason


def test_aliases_and_inherited_node(tmp_path: Path) -> None:
    loc = locate(
        ws_from(
            tmp_path,
            {
                "base.py": "import rclpy.node as rn\nclass Base(rn.Node):\n    pass\n",
                "det.py": "from base import Base\nfrom sensor_msgs.msg import PointCloud2 as PC2\n"
                "class Det(Base):\n    def __init__(self):\n"
                "        self.create_subscription(PC2, 't', self.cb, 10)\n",
            },
        )
    )
    assert loc.graded_file == "det.py"
    assert loc.node_class == "Det"
    base = next(c for c in loc.candidates if c["file"] == "base.py")
    assert "no subscription" in base["why"]


def test_syntax_error_and_bad_encoding_are_problems_not_crashes(tmp_path: Path) -> None:
    loc = locate(
        ws_from(
            tmp_path,
            {
                "good_node.py": node(),
                "broken_node.py": node() + "\ndef oops(:\n",
                "latin.py": "x = 1\ny = 'caf\xe9'\n".encode("latin-1"),
            },
        )
    )
    assert loc.graded_file == "good_node.py"
    by_file = {c["file"]: c for c in loc.candidates}
    broken = by_file["broken_node.py"]
    assert broken["kind"] == "unparseable" and not broken["chosen"]
    line = node().count("\n") + 2
    assert broken["problems"] == [f"broken_node.py:{line}: syntax error: invalid syntax"]
    assert by_file["latin.py"]["problems"][0].startswith("latin.py:2: not UTF-8 text")


def test_only_a_broken_node_says_so(tmp_path: Path) -> None:
    loc = locate(ws_from(tmp_path, {"cylinder_node.py": node() + "\n  bad indent\n"}))
    assert loc.graded_file is None
    assert loc.nothing_gradable is not None
    assert loc.nothing_gradable.startswith(
        "no Python file defines a ROS 2 Node that subscribes to a PointCloud2; "
        "found 1 .py file: cylinder_node.py."
    )
    assert (
        "cylinder_node.py mentions Node and PointCloud2 but could not be parsed"
        in loc.nothing_gradable
    )


def test_module_level_pipeline_functions_and_a_node(tmp_path: Path) -> None:
    funcs = (
        "def box_filter(pts, colors):\n    return pts, colors\n\n"
        "def find_plane_ransac(pts):\n    return None\n\n"
    )
    loc = locate(ws_from(tmp_path, {"node.py": funcs + node()}))
    assert loc.graded_file == "node.py"
    assert loc.pipeline_class is None
    assert loc.pipeline_file == "node.py"
    assert loc.pipeline_functions == ["box_filter", "find_plane_ransac"]


def test_pipeline_functions_imported_from_another_file(tmp_path: Path) -> None:
    loc = locate(
        ws_from(
            tmp_path,
            {
                "steps.py": "def downsample(p, c):\n    return p, c\n",
                "node.py": node(imports="from steps import downsample"),
            },
        )
    )
    assert loc.pipeline_file == "steps.py"
    assert loc.pipeline_functions == ["downsample"]


def test_subscription_of_unrecognised_type_is_a_weak_fallback(tmp_path: Path) -> None:
    src = node().replace("create_subscription(PointCloud2,", "create_subscription(self.msg_type,")
    loc = locate(ws_from(tmp_path, {"node.py": src}))
    assert loc.graded_file == "node.py"
    assert "not recognised as PointCloud2" in loc.reason


def test_nothing_gradable_lists_what_was_found(tmp_path: Path) -> None:
    loc = locate(
        ws_from(
            tmp_path,
            {
                "pipeline.py": PIPELINE,
                "helper.py": "x = 1\n",
                "viz.py": "from rclpy.node import Node\nclass Viz(Node):\n    pass\n",
            },
        )
    )
    assert loc.graded_file is None and loc.node_class is None
    assert loc.nothing_gradable == (
        "no Python file defines a ROS 2 Node that subscribes to a PointCloud2; found 3 .py "
        "files: helper.py, pipeline.py, viz.py. CylinderPipeline in pipeline.py looks like the "
        "pipeline, but no node runs it; Viz in viz.py is a Node but creates no subscription."
    )
    assert loc.pipeline_file == "pipeline.py"


def test_no_python_files(tmp_path: Path) -> None:
    loc = locate(ws_from(tmp_path, {"README.md": "r", "bag.mcap": "x"}))
    assert loc.nothing_gradable == (
        "the submission contains no Python files (kept 1 files: README.md; skipped bag.mcap "
        "(ROS bag file (the grader supplies the recordings)))."
    )


def test_non_ascii_module_file(tmp_path: Path) -> None:
    loc = locate(ws_from(tmp_path, {"nœud.py": node()}))
    assert loc.graded_file == "nœud.py"
    assert loc.module_name == "nœud"
