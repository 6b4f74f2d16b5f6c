"""Point labels against truth: unit cases and accuracy on noisy generated frames."""

from __future__ import annotations

import numpy as np
import pytest

from grader.recordings import scenes
from grader.recordings.labels import label_points
from grader.recordings.truth import Cylinder, Plane, TruthFrame

FLOOR = Plane("floor", [0.0, -1.0, 0.0, 0.30])
WALL = Plane("wall", [0.0, 0.0, -1.0, 2.0])
CYL = Cylinder("green", [0.0, 0.10, 1.0], [0.0, -1.0, 0.0], 0.055, 0.40, 100)


def test_nan_and_dtype():
    xyz = np.array([[np.nan, np.nan, np.nan], [0.0, 0.30, 1.0], [0.0, 0.0, 1.0]])
    pi, ci = label_points(xyz, TruthFrame(0, [FLOOR], [CYL]))
    assert pi.dtype == np.int16 and ci.dtype == np.int16
    assert pi.tolist() == [-1, 0, -1]
    assert ci.tolist() == [-1, -1, -1]


def test_cylinder_surface_height_and_tolerance():
    frame = TruthFrame(0, [FLOOR], [CYL])
    pts = np.array(
        [
            [0.055, 0.10, 1.0],  # on the side at mid-height
            [0.0, 0.10, 1.0 - 0.055 - 0.015],  # 1.5 cm in front: within 2 cm (+ 0.5 cm at z=1)
            [0.0, 0.10, 1.0 - 0.055 - 0.04],  # 4 cm in front: no
            [0.0, 0.10, 1.0],  # on the axis: inside the cylinder, not on it
            [0.055, -0.09, 1.0],  # near the top rim
            [0.055, -0.20, 1.0],  # 10 cm above the top: no
        ]
    )
    _, ci = label_points(pts, frame)
    assert ci.tolist() == [0, 0, -1, -1, 0, -1]


def test_tolerance_grows_with_z_squared():
    frame = TruthFrame(0, [FLOOR], [])
    near = np.array([[0.0, 0.30 - 0.05, 1.0]])  # 5 cm above the floor at 1 m: tol 3.5 cm
    far = np.array([[0.0, 0.30 - 0.05, 3.0]])  # at 3 m: tol 3 + 4.5 = 7.5 cm
    assert label_points(near, frame)[0].tolist() == [-1]
    assert label_points(far, frame)[0].tolist() == [0]
    assert label_points(far, frame, noise_per_z2=0.0)[0].tolist() == [-1]


def test_cylinder_wins_over_plane_and_the_ray_decides_between_planes():
    frame = TruthFrame(0, [FLOOR, WALL], [CYL])
    foot = np.array([[0.0, 0.29, 1.0 - 0.055]])  # the cylinder's foot, 1 cm above the floor
    pi, ci = label_points(foot, frame)
    assert ci.tolist() == [0] and pi.tolist() == [-1]
    # 2 cm above the floor on the wall at 2 m: near both planes, but along its ray it is on
    # the wall; a floor point 2 cm in front of the wall is on the floor.
    pts = np.array([[0.0, 0.28, 2.0], [0.0, 0.30, 1.98]])
    pi, _ = label_points(pts, frame)
    assert pi.tolist() == [1, 0]


def _others_near(xyz, frame, k, tol):
    """Points within tolerance of a truth plane other than k (ambiguous near a junction)."""
    z2 = xyz[:, 2].astype(float) ** 2
    near = np.zeros(len(xyz), dtype=bool)
    for j, pl in enumerate(frame.planes):
        if j != k:
            a, b, c, d = pl.coeffs
            near |= np.abs(xyz @ np.array([a, b, c]) + d) <= tol + 0.005 * z2
    return near


FRAMES = [(name, 0) for name in scenes.SPECS] + [("rgbd_bag_1", 12), ("rgbd_bag_1", 23)]


@pytest.mark.parametrize(("name", "index"), FRAMES)
def test_labels_match_the_ray_caster(name, index):
    scene = scenes.build_scene(name, 1)
    pose = scenes.poses(name, index + 1, 1)[index]
    r = scenes.render(scene, pose, index, 1, step=3)
    pi, ci = label_points(r.xyz, r.truth)
    valid = r.valid()
    assert (pi[~valid] == -1).all() and (ci[~valid] == -1).all()
    for k, sid in enumerate(r.cylinder_surface):
        m = valid & (r.surface == sid)
        if m.sum() >= 20:
            assert (ci[m] == k).mean() >= 0.98, (name, r.truth.cylinders[k].color)
    for k, sid in enumerate(r.plane_surface):
        m = valid & (r.surface == sid)
        kind = r.truth.planes[k].kind
        acc = (pi[m] == k).mean()
        if kind == "floor":
            assert acc >= 0.98, (name, kind, acc)
        # Near where two planes meet, noise makes a point truly ambiguous; elsewhere 98 %.
        clear = m & ~_others_near(r.xyz.astype(float), r.truth, k, 0.03)
        assert (pi[clear] == k).mean() >= 0.98, (name, kind)


@pytest.fixture(scope="module")
def full_frame():
    # The one full-resolution render of the default suite.
    scene = scenes.build_scene("rgbd_bag_2", 1)
    return scene, scenes.render(scene, scenes.poses("rgbd_bag_2", 1, 1)[0], 0, 1)


def test_visible_points_agree_with_labels_at_full_resolution(full_frame):
    _, r = full_frame
    assert (r.height, r.width) == (720, 1280)
    pi, ci = label_points(r.xyz, r.truth)
    assert len(r.truth.cylinders) == 3
    for k, cyl in enumerate(r.truth.cylinders):
        on = r.valid() & (r.surface == r.cylinder_surface[k])
        assert cyl.visible_points == int(on.sum()) > 3000
        labelled = int((ci == k).sum())
        # Labels add the thin floor ring at the foot; they must not miss the cylinder.
        assert cyl.visible_points * 0.98 <= labelled <= cyl.visible_points * 1.10
        assert (ci[on] == k).mean() >= 0.98


def test_decimated_render_is_every_kth_pixel_of_the_full_one(full_frame):
    scene, full = full_frame
    small = scenes.render(scene, scenes.poses("rgbd_bag_2", 1, 1)[0], 0, 1, step=4)
    dec = full.decimated(4)
    assert (dec.height, dec.width) == (small.height, small.width) == (180, 320)
    assert np.array_equal(dec.xyz, small.xyz, equal_nan=True)
    assert np.array_equal(dec.rgb, small.rgb)
    assert np.array_equal(dec.surface, small.surface)
