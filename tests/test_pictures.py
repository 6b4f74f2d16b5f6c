"""Frame pictures: fitted intrinsics, projection onto the right pixels, determinism, the pages."""

from __future__ import annotations

import ast
import base64
import io
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageDraw
from report_cases import build

from grader.evidence import FrameTruth
from grader.pages import write_pages
from grader.pictures.camera import fit_camera
from grader.pictures.frames import encode, graded_overlay, run_pictures, truth_overlay
from grader.pictures.overlay import Outline, silhouette
from grader.recordings.labels import label_points
from grader.recordings.model import OAKD_FRAME, Cloud
from grader.recordings.scenes import CX, CY, FX, FY, build_scene, poses, render

ROOT = Path(__file__).resolve().parents[1]
SEED = 20261212
STEP = 4  # a 320x180 render: the bundled recordings' size


@pytest.fixture(scope="module")
def frame() -> FrameTruth:
    scene = build_scene("rgbd_bag_2", SEED)
    r = render(scene, poses("rgbd_bag_2", 1, SEED)[0], 0, SEED, step=STEP)
    cloud = Cloud(r.xyz, r.rgb, r.height, r.width, r.stamp_ns, OAKD_FRAME)
    pl, cy = label_points(r.xyz, r.truth)
    return FrameTruth(0, r.stamp_ns, cloud, r.truth, pl, cy)


def image(uri: str) -> Image.Image:
    return Image.open(io.BytesIO(base64.b64decode(uri.split(",", 1)[1])))


def test_intrinsics_are_fitted_from_the_pixel_grid(frame):
    cam = fit_camera(frame.cloud)
    assert cam.organized
    # Pixel i of a step-k render is full-resolution pixel i*k.
    assert cam.fx == pytest.approx(FX / STEP, rel=1e-3) and cam.fy == pytest.approx(FY / STEP, rel=1e-3)
    assert cam.cx == pytest.approx(CX / STEP, abs=0.5) and cam.cy == pytest.approx(CY / STEP, abs=0.5)


def test_a_true_cylinder_is_outlined_over_its_own_pixels(frame):
    cam = fit_camera(frame.cloud)
    w, h = frame.cloud.width, frame.cloud.height
    labels = np.asarray(frame.cylinder_index).reshape(h, w)
    for j, cy in enumerate(frame.truth.cylinders):
        poly = silhouette(cam, Outline(tuple(cy.center), tuple(cy.axis), cy.radius, cy.height,
                                       (255, 0, 0)))
        mask = Image.new("1", (w, h), 0)
        ImageDraw.Draw(mask).polygon(poly, fill=1, outline=1)
        inside = np.asarray(mask, bool)
        own = labels == j
        assert own.sum() > 50
        assert inside[own].mean() > 0.95, (cy.color, inside[own].mean())
        assert inside.sum() < 3 * own.sum() + 200  # tight: not a box around the whole frame


def test_pictures_are_deterministic_and_small(frame):
    a = encode(frame, truth_overlay(frame, ["a flag"]))
    b = encode(frame, truth_overlay(frame, ["a flag"]))
    assert a == b
    uri, w, h, n = a
    assert (w, h) == (640, 360) and 5_000 < n < 80_000
    assert image(uri).format == "JPEG"


def test_an_unorganized_cloud_is_pictured_and_says_so():
    results, context = build("fail_cylinders")
    ft = context["truths"]["rgbd_bag_0"].frames[0]
    assert ft.cloud.height == 1
    cam = fit_camera(ft.cloud)
    assert not cam.organized
    ov = graded_overlay(ft, None, cam, plane_topic=None, candidate_topic=None,
                        box=(np.array([-1.0, -0.6, 0.2]), np.array([1.0, 0.6, 2.0])),
                        cylinders=None, why=[])
    uri, w, h, _ = encode(ft, ov, cam)
    assert "not an organized cloud" in ov.note
    px = np.asarray(image(uri).convert("RGB"), float)
    assert px.std() > 10  # the points were drawn, not an empty frame


def test_frames_that_lost_points_come_first_worst_first():
    results, context = build("fail_cylinders")
    pics = run_pictures(results, context["evidence"], context["truths"],
                        timing=context["timing_recording"])
    lost = pics["lost"]
    frames = context["truths"]["rgbd_bag_0"].frames
    assert len(lost) == len(frames) and not pics["rest"]
    assert [p["lost"] for p in lost] == sorted((p["lost"] for p in lost), reverse=True)
    assert all("missed the green cylinder" in p["why"][0] for p in lost)
    # The cylinder check's lost points are shared out over its frames.
    cyl = next(t for t in results["tests"] if t["extra_data"].get("check") == "cylinder_f1")
    total = sum(p["lost"] for p in lost)
    assert total >= float(cyl["max_score"]) - float(cyl["score"]) - 1e-6
    again = run_pictures(results, context["evidence"], context["truths"],
                         timing=context["timing_recording"])
    assert again == pics
    ref, ref_ctx = build("reference")
    good = run_pictures(ref, ref_ctx["evidence"], ref_ctx["truths"],
                        timing=ref_ctx["timing_recording"])
    assert not good["lost"] and len(good["rest"]) == len(frames)


def test_report_and_sheet_picture_the_frames(tmp_path):
    results, context = build("fail_cylinders")
    path = write_pages(results, context, tmp_path)
    html = path.read_text(encoding="utf-8")
    first = html.split('id="summary"', 1)[0]
    assert 'id="cost"' in first and first.count("<img ") == 1  # the worst frame, on top
    frames = html.split('<section id="frames">', 1)[1].split("</section>", 1)[0]
    assert frames.count("<img ") == 3
    assert 'href="#frame-rgbd_bag_0-' in html.split('id="cat-cylinder_detection"', 1)[1]
    assert path.stat().st_size < 6_000_000
    sheet = (tmp_path / "checkoff.html").read_text(encoding="utf-8")
    q = re.search(r'<div class="question check" id="q-failed_frame">(.*?)<div class="ta">', sheet,
                  re.S)
    assert q and "<img " in q.group(1) and "rgbd_bag_0 frame" in q.group(1)


def test_report_never_imports_checkoff():
    for py in (ROOT / "grader" / "report").glob("*.py"):
        tree = ast.parse(py.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not any(n.startswith(("grader.checkoff", "grader.pages")) for n in names), py


@pytest.mark.slow
def test_a_fifty_frame_grade_that_loses_every_frame_stays_small(tmp_path):
    """The skeleton on 50 frames: one picture per frame that lost points, worst first, < 6 MB."""
    import copy
    import json

    import yaml
    from graderun import SKELETON, grader, small_rubric

    from grader.recordings.truth import Truth, save_truth
    from grader.recordings.writer import write_rosbag2

    scene = build_scene("rgbd_bag_1", SEED)
    frames = [render(scene, p, i, SEED, step=STEP)
              for i, p in enumerate(poses("rgbd_bag_1", 50, SEED))]
    bags = tmp_path / "bags"
    write_rosbag2(bags / "fifty", (f.message(index=i) for i, f in enumerate(frames)))
    save_truth(Truth([copy.deepcopy(f.truth) for f in frames]), bags / "fifty.truth.json")
    rubric = small_rubric(tmp_path)
    doc = yaml.safe_load(rubric.read_text())
    doc["recordings"], doc["hidden_recordings"], doc["timing"] = ["fifty"], [], {}
    rubric.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp_path / "out"
    p = grader("run", str(SKELETON), "--out", str(out), "--rubric", str(rubric), "--bags", str(bags))
    assert p.returncode == 0, p.stderr[-2000:]
    report = out / "report.html"
    assert report.stat().st_size < 6_000_000, report.stat().st_size
    pics = json.loads((out / "report-data.json").read_text())["pictures"]
    assert len(pics["lost"]) == 50 and not pics["rest"]
    assert [p["lost"] for p in pics["lost"]] == sorted((p["lost"] for p in pics["lost"]),
                                                       reverse=True)
    html = report.read_text(encoding="utf-8")
    assert html.count('<img src="data:image/jpeg;base64,') == 51  # the worst once more, on top


def test_a_box_read_off_odd_code_still_pictures_the_planes():
    """A student's 20 km box would make a dense cell array of 1e14 cells: hashed instead, same."""
    from grader.pictures.frames import _occupied

    rng = np.random.default_rng(3)
    stage = rng.uniform(-1, 2, (3000, 3)).astype(np.float32)
    pts = rng.uniform(-0.9, 1.9, (20000, 3)).astype(np.float32)
    box = (np.array([-1.0, -1.0, -1.0]), np.array([2.0, 2.0, 2.0]))
    huge = (np.array([-1e4] * 3), np.array([1e4] * 3))
    dense = _occupied(stage, pts, box)
    assert 0 < dense.sum() < len(pts)
    assert np.array_equal(dense, _occupied(stage, pts, huge))
