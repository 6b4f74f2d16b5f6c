"""Readings of real code: skeleton helpers in a sibling module the node imports."""

from __future__ import annotations

import json
from pathlib import Path

from batch_cases.cases import small_rubric
from graderun import REFERENCE, grader, results

from grader.intake.locate import locate
from grader.intake.workspace import open_submission

# A module-level helper as real packages write it: one (N, 3) array of 0-255 values in,
# (N, 3) out with H in degrees and S, V in [0, 1].
PIPELINE_PY = '''"""Colour helpers of the package."""
import numpy as np


def rgb_to_hsv(rgb):
    rgb = np.asarray(rgb, dtype=float) / 255.0
    r, g, b = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    mx, mn = rgb.max(axis=1), rgb.min(axis=1)
    df = mx - mn
    safe = np.where(df > 0, df, 1.0)
    h = np.where(mx == r, (60 * (g - b) / safe + 360) % 360,
                 np.where(mx == g, (60 * (b - r) / safe + 120) % 360,
                          (60 * (r - g) / safe + 240) % 360))
    h = np.where(df > 0, h, 0.0)
    s = np.where(mx > 0, df / np.where(mx > 0, mx, 1.0), 0.0)
    return np.stack([h, s, mx], axis=1)
'''


def _package(root: Path) -> Path:
    """The reference, its colour conversion moved into ``pipeline.py`` beside the node."""
    text = REFERENCE.read_text("utf-8")
    text = text.replace("    def rgb_to_hsv(self, r, g, b):", "    def _hsv_one(self, r, g, b):")
    old = "        h, s, v = self.rgb_to_hsv(float(rgb[0]), float(rgb[1]), float(rgb[2]))"
    assert old in text
    text = text.replace(old, "        h, s, v = rgb_to_hsv(np.array([rgb], dtype=float) * 255.0)[0]")
    text = text.replace("import numpy as np\n", "import numpy as np\n\nfrom .pipeline import rgb_to_hsv\n",
                        1)
    pkg = root / "cylinder_pkg" / "cylinder_pkg"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("", "utf-8")
    (pkg / "cylinder_processor_node.py").write_text(text, "utf-8")
    (pkg / "pipeline.py").write_text(PIPELINE_PY, "utf-8")
    return root / "cylinder_pkg"


def test_locate_names_the_sibling_module_that_defines_helpers(tmp_path: Path) -> None:
    ws = open_submission(_package(tmp_path / "sub"), tmp_path / "ws")
    loc = locate(ws)
    assert loc.module_name == "cylinder_pkg.cylinder_processor_node"
    mods = {m: (f, fs) for m, f, fs in loc.helper_modules}
    assert "cylinder_pkg.pipeline" in mods
    assert mods["cylinder_pkg.pipeline"][1] == ["rgb_to_hsv"]


def test_module_level_rgb_to_hsv_of_0_255_arrays_in_a_sibling_module(tmp_path: Path) -> None:
    sub = _package(tmp_path / "sub")
    rubric = small_rubric(tmp_path / "small.yaml")
    out = tmp_path / "out"
    p = grader("run", str(sub), "--out", str(out), "--rubric", str(rubric), "--quick")
    assert p.returncode == 0, p.stderr
    doc = results(out)
    test = next(t for t in doc["tests"] if "rgb_to_hsv" in t["tags"])
    assert test["score"] == test["max_score"] == 1.0, test["output"]
    assert "found as the module function of cylinder_pkg.pipeline" in test["output"]
    assert "one (N, 3) array of 0–255 values" in test["output"]
    assert not [r for r in doc["extra_data"].get("review", []) if "rgb_to_hsv" in json.dumps(r)]
    helpers = doc["extra_data"]["located"]["helper_modules"]
    assert {"module": "cylinder_pkg.pipeline", "file": "cylinder_pkg/pipeline.py",
            "functions": ["rgb_to_hsv"]} in helpers
    rec = doc["extra_data"]["recordings"]["rgbd_bag_0"]
    assert (rec["width"], rec["height"], rec["frames"]) == (320, 180, 4)
    html = (out / "report.html").read_text("utf-8")
    assert "cylinder_pkg.pipeline" in html and "rgbd_bag_0 (320x180, 4 frames)" in html


# A real package's helper: one 0-255 triple in (shape (3,), a ValueError otherwise), (h, s, v)
# out as NumPy float32 scalars, H in degrees.
TRIPLE_PY = '''"""Colour helpers of the package."""
import numpy as np


def rgb_to_hsv(rgb):
    """One colour: rgb of shape (3,) in 0-255 -> (h in degrees, s, v) in [0, 1]."""
    rgb = np.asarray(rgb, dtype=np.float32)
    if rgb.shape != (3,):
        raise ValueError(f"expected one rgb triple of shape (3,), got {rgb.shape}")
    r, g, b = rgb / np.float32(255.0)
    mx, mn = max(r, g, b), min(r, g, b)
    df = mx - mn
    if df == 0:
        h = np.float32(0.0)
    elif mx == r:
        h = (np.float32(60.0) * ((g - b) / df) + np.float32(360.0)) % np.float32(360.0)
    elif mx == g:
        h = np.float32(60.0) * ((b - r) / df) + np.float32(120.0)
    else:
        h = np.float32(60.0) * ((r - g) / df) + np.float32(240.0)
    s = np.float32(0.0) if mx == 0 else df / mx
    return np.float32(h), np.float32(s), np.float32(mx)
'''


def test_module_level_rgb_to_hsv_of_one_0_255_triple_returning_float32(tmp_path: Path) -> None:
    sub = _package(tmp_path / "sub")
    (sub / "cylinder_pkg" / "pipeline.py").write_text(TRIPLE_PY, "utf-8")
    node = sub / "cylinder_pkg" / "cylinder_processor_node.py"
    text = node.read_text("utf-8")
    old = "        h, s, v = rgb_to_hsv(np.array([rgb], dtype=float) * 255.0)[0]"
    node.write_text(text.replace(old, "        h, s, v = rgb_to_hsv(np.asarray(rgb[:3], dtype=float) * 255.0)"),
                    "utf-8")
    rubric = small_rubric(tmp_path / "small.yaml")
    out = tmp_path / "out"
    p = grader("run", str(sub), "--out", str(out), "--rubric", str(rubric), "--quick")
    assert p.returncode == 0, p.stderr
    doc = results(out)
    test = next(t for t in doc["tests"] if "rgb_to_hsv" in t["tags"])
    assert test["score"] == test["max_score"] == 1.0, test["output"]
    assert "found as the module function of cylinder_pkg.pipeline" in test["output"]
    assert "one colour per call as one (3,) array of 0–255 values" in test["output"]
    assert "degrees, S and V in [0, 1]" in test["output"]
    assert not [r for r in doc["extra_data"].get("review", []) if "rgb_to_hsv" in json.dumps(r)]
    # The report says how it was read: called one (3,) 0-255 array a colour, found where.
    html = (out / "report.html").read_text("utf-8")
    check = html.split('id="check-rgb_to_hsv"', 1)[1].split('<div class="check"', 1)[0]
    assert "How the grader read your values" in check
    assert ("rgb_to_hsv return value: degrees, S and V in [0, 1] (the skeleton&#39;s) (called one "
            "colour per call as one (3,) array of 0–255 values") in check
    assert "cylinder_pkg.pipeline" in check
