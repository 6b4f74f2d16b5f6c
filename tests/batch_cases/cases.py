"""Small batch submissions built from the skeleton and the reference by text edits."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
SKELETON = ROOT / "fixtures" / "submissions" / "skeleton" / "cylinder_node.py"
REFERENCE = ROOT / "reference" / "cylinder_node.py"
CALLBACK_LINE = "frame_id = msg.header.frame_id"


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, f"edit anchor {old!r} is missing"
    return text.replace(old, new, 1)


def sources() -> dict[str, str]:
    """Source of each case by name."""
    ref = REFERENCE.read_text("utf-8")
    skel = SKELETON.read_text("utf-8")
    return {
        "good": ref,
        "renamed": _edit(ref, "import math\n", "import math  # my version\n").replace(
            "raw_data", "buf"),
        "failing": skel,
        "crashing": _edit(ref, CALLBACK_LINE,
                          f"{CALLBACK_LINE}\n        raise RuntimeError('forgot to set self.best')"),
        "hanging": _edit(ref, CALLBACK_LINE,
                         f"{CALLBACK_LINE}\n        import time\n        while True:\n"
                         "            time.sleep(0.05)"),
        "banned": _edit(ref, "import math\n",
                        "import math\ntry:\n    import open3d\nexcept ImportError:\n"
                        "    open3d = None\n"),
        "syntax": skel.replace("def rgb_to_hsv(self, r, g, b):", "def rgb_to_hsv(self, r, g, b)"),
    }


def _colcon_zip(code: str) -> bytes:
    buf = io.BytesIO()
    files = {"ws/src/cyl_pkg/package.xml": "<package><name>cyl_pkg</name></package>\n",
             "ws/src/cyl_pkg/setup.py": "from setuptools import setup\nsetup(name='cyl_pkg')\n",
             "ws/src/cyl_pkg/cyl_pkg/__init__.py": "",
             "ws/src/cyl_pkg/cyl_pkg/cylinder_node.py": code}
    with zipfile.ZipFile(buf, "w") as zf:
        for name, text in files.items():
            # A fixed time: the same zip written twice has the same bytes (and hash), even when
            # a second turns between the two.
            zf.writestr(zipfile.ZipInfo(name, date_time=(2024, 9, 1, 12, 0, 0)), text)
    return buf.getvalue()


# Canvas bulk-download entries: (file name, case or raw bytes). Ids are made up.
def canvas_entries(which: list[str] | None = None) -> list[tuple[str, bytes]]:
    """The entries of a Canvas download, optionally only some students' (by case name)."""
    src = {k: v.encode() for k, v in sources().items()}
    table = [
        ("good", "alvarezana_1001_5001_cylinder_node.py", src["good"]),
        ("renamed", "bakerben_1002_5002_cylinder_node-1.py", src["renamed"]),
        ("failing", "chenchloe_1003_5003_cylinder_node.py", src["failing"]),
        ("crashing", "davisdan_1004_5004_cylinder_node.py", src["crashing"]),
        ("hanging", "evanseve_late_1005_5005_cylinder_node.py", src["hanging"]),
        ("banned", "foxfinn_1006_5006_cylinder_node.py", src["banned"]),
        ("zip", "garciagia_1007_5007_my_ws.zip", _colcon_zip(sources()["good"])),
        ("multi", "hillhana_1008_5008_cylinder_node.py", src["good"]),
        ("multi", "hillhana_1008_5008_README.txt", b"my notes\n"),
        ("syntax", "ivanovivan_1009_5009_cylinder_node.py", src["syntax"]),
    ]
    return [(name, data) for case, name, data in table if which is None or case in which]


def write_canvas_zip(path: Path, which: list[str] | None = None) -> Path:
    """Write a Canvas-style bulk-download zip."""
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in canvas_entries(which):
            zf.writestr(name, data)
    return path


def write_canvas_folder(folder: Path, which: list[str] | None = None) -> Path:
    """Write the same entries as files in a folder (an unzipped download)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in canvas_entries(which):
        (folder / name).write_bytes(data)
    return folder


ROSTER = """Student,ID,SIS User ID,SIS Login ID,Section
Points Possible,,,,
"Alvarez, Ana",1001,S1001,aalvarez,Lab 1
"Baker, Ben",1002,S1002,bbaker,Lab 1
"Chen, Chloe",1003,S1003,cchen,Lab 2
"Davis, Dan",1004,S1004,ddavis,Lab 2
"Evans, Eve",1005,S1005,eevans,Lab 1
"Fox, Finn",1006,S1006,ffox,Lab 2
"Garcia, Gia",1007,S1007,ggarcia,Lab 1
"Hill, Hana",1008,S1008,hhill,Lab 2
"Ivanov, Ivan",1009,S1009,iivanov,Lab 1
"""


def write_roster(path: Path) -> Path:
    path.write_text(ROSTER, encoding="utf-8")
    return path


def small_rubric(path: Path, callback_seconds: int = 120, timing: bool = False) -> Path:
    """The bundled rubric on one small recording (and no full-resolution timing), for speed."""
    doc = yaml.safe_load((ROOT / "rubrics" / "assignment1.yaml").read_text("utf-8"))
    doc["recordings"] = ["rgbd_bag_0"]
    if not timing:
        doc["timing"] = {}
    doc["scan_rules"] = str(ROOT / "rubrics" / "assignment1" / "scan.yaml")
    doc["questions"] = str(ROOT / "rubrics" / "assignment1" / "questions.yaml")
    doc["limits"].update(submission_seconds=callback_seconds, callback_seconds=callback_seconds,
                         max_restarts=1)
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path
