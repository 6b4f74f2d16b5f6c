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

from grader.pages import write_pages
from grader.pictures.camera import fit_camera
from grader.pictures.frames import encode, graded_overlay, run_pictures, truth_overlay
from grader.pictures.overlay import Outline, silhouette
from grader.recordings.decoded import FrameTruth
from grader.recordings.labels import label_points
from grader.recordings.model import OAKD_FRAME, Cloud
from grader.recordings.room import CX, CY, FX, FY
from grader.recordings.scenes import build_scene, poses, render

ROOT = Path(__file__).resolve().parents[1]
SEED = 20261212
STEP = 4  # a 320x180 render: the bundled recordings' size


@pytest.fixture(scope="module")
def frame() -> FrameTruth:
    return _frame()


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


def _stage(topic: str, xyz: np.ndarray):
    from grader.evidence import PublishedCloud

    n = len(xyz)
    return PublishedCloud(topic, OAKD_FRAME, 1, n, 16, 16 * n, 16 * n, [],
                          Cloud(np.ascontiguousarray(xyz, np.float32), None, 1, n, 0, OAKD_FRAME))


def test_plane_tints_land_on_the_plane_pixels_the_node_removed_or_kept(frame):
    """Removed floor washes white, a removed wall goes orange, a floor left in goes amber."""
    from grader.evidence import FrameRun
    from grader.pictures.frames import LEFT_IN, REMOVED, WALL_REMOVED
    from grader.pictures.overlay import draw

    cam = fit_camera(frame.cloud)
    box = (np.array([-3.0, -3.0, 0.1]), np.array([3.0, 3.0, 8.0]))
    xyz = np.asarray(frame.cloud.xyz)
    labels = np.asarray(frame.plane_index)
    kinds = np.array([p.kind for p in frame.truth.planes] + ["none"])[labels]
    with np.errstate(invalid="ignore"):
        inside = np.isfinite(xyz).all(axis=1) & np.all((xyz >= box[0]) & (xyz <= box[1]), axis=1)
    floor, wall = inside & (kinds == "floor"), inside & (kinds == "wall")
    assert floor.sum() > 500 and wall.sum() > 500

    def picture(stage_xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        fr = FrameRun(0, frame.stamp_ns, True, 0.1, clouds=[_stage("pipeline/no_planes", stage_xyz)])
        # 320 wide on a 320x180 cloud: picture pixel i is input point i (no scaling, no JPEG).
        ov = graded_overlay(frame, fr, cam, plane_topic="pipeline/no_planes", candidate_topic=None,
                            box=box, cylinders=None, why=[], max_width=320)
        plain = ov.view.image().reshape(-1, 3).astype(float)
        return np.asarray(draw(ov.view, ov), float).reshape(-1, 3), plain

    def tinted(pic, plain, mask, rgb) -> float:
        # The share of the mask's pixels that are half-way from their colour to the tint's.
        want = (plain[mask] + np.asarray(rgb, float)) / 2
        return float((np.abs(pic[mask] - want).max(axis=1) <= 2).mean())

    pic, plain = picture(xyz[inside & (labels < 0)])  # every plane removed
    assert tinted(pic, plain, floor, REMOVED) > 0.9
    assert tinted(pic, plain, wall, WALL_REMOVED) > 0.9
    pic, plain = picture(xyz[inside])  # nothing removed
    assert tinted(pic, plain, floor, LEFT_IN) > 0.9
    assert tinted(pic, plain, wall, WALL_REMOVED) < 0.05  # a wall left in is no fault


def test_text_from_cached_glyphs_is_pillows_own_text():
    import random
    import string

    from grader.pictures import text

    rng = random.Random(1)
    chars = string.printable[:95] + "…ÅÉéü"
    odd = ["".join(rng.choice(chars) for _ in range(rng.randint(1, 30))) for _ in range(20)]
    for size in (10, 13, 26):
        for line in ["red r5.0cm 1234pt", "you: green", "Åj/y,T;x\\w", "missed the red cylinder…"] + odd:
            ours, theirs = Image.new("RGB", (900, 60)), Image.new("RGB", (900, 60))
            text.draw_text(ImageDraw.Draw(ours), (7, 9), line, (255, 200, 0), size)
            ImageDraw.Draw(theirs).text((7, 9), line, fill=(255, 200, 0), font=text.font(size))
            assert ours.tobytes() == theirs.tobytes(), (size, line)
            assert text.width(line, size) == text.font(size).getlength(line)
    cut = text.fit("Cylinders: missed the red cylinder at x -0.40, z 1.30", 13, 150)
    assert cut.endswith("…") and text.width(cut, 13) <= 150
    assert text.width(cut[:-1] + "d…", 13) > 150 or cut[-2] == " "


def test_a_silhouette_is_its_rims_convex_hull(frame):
    from grader.pictures.overlay import RING, silhouettes

    cam = fit_camera(frame.cloud)
    outs = [Outline((0.3 * k - 0.5, 0.1 * k, 1.0 + 0.4 * k), (0.2 * k, 1.0, 0.1), 0.05 + 0.02 * k,
                    0.2 + 0.1 * k, (255, 0, 0)) for k in range(4)]
    outs.append(Outline((0.0, 0.0, -1.0), (0.0, 1.0, 0.0), 0.05, 0.3, (0, 0, 0)))  # behind
    polys = silhouettes(cam, outs)
    assert polys[-1] == [] and polys[:2] == [silhouette(cam, outs[0]), silhouette(cam, outs[1])]

    def area(p):
        x, y = np.asarray(p).T
        return 0.5 * abs(float(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1))))

    for o, poly in zip(outs[:-1], polys[:-1]):
        # The exact hull of the 2 x RING rim points, by brute force: a point is a hull vertex
        # unless it lies inside a triangle of others; its area is the largest of all fans.
        a = np.asarray(o.axis) / np.linalg.norm(o.axis)
        e1 = np.cross(a, [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(a, e1)
        th = np.linspace(0, 2 * np.pi, RING, endpoint=False)[:, None]
        rim = o.radius * (np.cos(th) * e1 + np.sin(th) * e2)
        pts = np.vstack([np.asarray(o.center) + s * o.height / 2 * a + rim for s in (1, -1)])
        u, v, _ = cam.project(pts)
        c = np.array([u.mean(), v.mean()])
        order = np.argsort(np.arctan2(v - c[1], u - c[0]))
        ring = np.stack([u, v], 1)[order]
        exact = max(area(ring), area(poly))
        assert area(poly) > 0.98 * exact and area(poly) <= exact * 1.000001 + 1e-9
        px = np.stack([u, v], 1)
        path = np.asarray(poly)
        # Every rim point lies inside (or on) the polygon, to a tenth of a pixel.
        edges = np.roll(path, -1, 0) - path
        side = edges[:, 0][:, None] * (px[:, 1][None] - path[:, 1][:, None]) - \
            edges[:, 1][:, None] * (px[:, 0][None] - path[:, 0][:, None])
        sign = np.sign(side.sum())
        dist = side * sign / np.linalg.norm(edges, axis=1)[:, None]
        assert dist.min() > -0.1 * max(1.0, o.radius * cam.fx / o.center[2])


def _frame() -> FrameTruth:
    scene = build_scene("rgbd_bag_2", SEED)
    r = render(scene, poses("rgbd_bag_2", 1, SEED)[0], 0, SEED, step=STEP)
    cloud = Cloud(r.xyz, r.rgb, r.height, r.width, r.stamp_ns, OAKD_FRAME)
    pl, cy = label_points(r.xyz, r.truth)
    return FrameTruth(0, r.stamp_ns, cloud, r.truth, pl, cy)


def picture_hash(ft: FrameTruth | None = None) -> str:
    """SHA-256 of the frame's truth picture (run in a second process by the test below)."""
    import hashlib

    ft = ft or _frame()
    return hashlib.sha256(encode(ft, truth_overlay(ft, ["a flag"]))[0].encode()).hexdigest()


def test_pictures_are_the_same_bytes_in_another_process(frame, tmp_path):
    """Caches (glyphs, labels) and hashing must not make a second run's bytes differ."""
    import os
    import subprocess
    import sys

    # Warm this process's caches with other text first: the bytes must not depend on them.
    encode(frame, truth_overlay(frame, ["another flag, longer than the first one"]), None, 320)
    here = picture_hash(frame)
    code = f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); " \
           "import test_pictures; print(test_pictures.picture_hash())"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                       env={**os.environ, "PYTHONHASHSEED": "12345"}, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip().splitlines()[-1] == here
