"""The synthetic OAK-D ray caster: format facts, noise, dropout, colour bands, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from grader.recordings import RecordingError, room, scenes
from grader.recordings.model import OAKD_FRAME


def hsv(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-point HSV (H degrees, S and V in [0, 1]) as OpenCV computes it."""
    x = rgb.astype(float) / 255.0
    mx, mn = x.max(1), x.min(1)
    c = mx - mn
    r, g, b = x.T
    h = np.zeros(len(x))
    m = c > 0
    rr = m & (mx == r)
    gg = m & (mx == g) & ~rr
    bb = m & ~rr & ~gg
    h[rr] = ((g - b)[rr] / c[rr]) % 6
    h[gg] = (b - r)[gg] / c[gg] + 2
    h[bb] = (r - g)[bb] / c[bb] + 4
    s = np.where(mx > 0, c / np.maximum(mx, 1e-12), 0.0)
    return h * 60.0, s, mx


def mean_hsv(rgb: np.ndarray) -> tuple[float, float, float]:
    """Mean HSV of points: circular mean of hue, plain means of S and V."""
    h, s, v = hsv(rgb)
    rad = np.radians(h)
    hm = float(np.degrees(np.arctan2(np.sin(rad).mean(), np.cos(rad).mean())) % 360.0)
    return hm, float(s.mean()), float(v.mean())


def frame0(name: str, seed: int = 1, step: int = 4) -> scenes.Rendered:
    scene = scenes.build_scene(name, seed)
    return scenes.render(scene, scenes.poses(name, 1, seed)[0], 0, seed, step=step)


def test_message_has_the_oakd_layout():
    r = frame0("rgbd_bag_0")
    msg = r.message()
    assert (msg.height, msg.width) == (180, 320)
    assert msg.point_step == 32 and msg.row_step == 32 * 320
    assert msg.frame_id == OAKD_FRAME == "oakd_rgb_camera_optical_frame"
    assert {f.name: f.offset for f in msg.fields} == {"x": 0, "y": 4, "z": 8, "rgb": 16}
    assert msg.is_dense is False and msg.is_bigendian is False
    raw = msg.data.reshape(-1, 32)
    xyz = raw[:, :12].copy().view("<f4").reshape(-1, 3)
    assert np.isnan(xyz[:, 2]).any() and np.isfinite(xyz[:, 2]).mean() > 0.8
    # B, G, R, then an unset alpha byte.
    assert np.array_equal(raw[:, 16], r.rgb[:, 2]) and np.array_equal(raw[:, 18], r.rgb[:, 0])
    assert not raw[:, 19].any()
    # NaN in x, y and z together.
    nan = np.isnan(xyz)
    assert np.array_equal(nan[:, 0], nan[:, 2]) and np.array_equal(nan[:, 1], nan[:, 2])


def test_stamps_are_2hz_from_the_first_stamp():
    frames = scenes.render_recording("stress_far", 1, n=3, step=8)
    stamps = [f.stamp_ns for f in frames]
    assert stamps[0] == 1_765_000_000_500_000_000
    assert np.diff(stamps).tolist() == [500_000_000, 500_000_000]
    assert [f.truth.stamp_ns for f in frames] == stamps


def test_floor_truth_and_organized_projection():
    r = frame0("rgbd_bag_0", step=4)
    floor = next(p for p in r.truth.planes if p.kind == "floor")
    a, b, c, d = floor.coeffs
    assert abs(np.linalg.norm([a, b, c]) - 1) < 1e-5
    assert b < -0.99 and abs(d - 0.30) < 1e-6  # y down: the floor is y ~ +0.30
    # Organized: pixel (u, v) of the decimated grid projects with fx/4, cx/4.
    grid = r.xyz.reshape(r.height, r.width, 3)
    v, u = np.nonzero(np.isfinite(grid[..., 2]))
    p = grid[v, u]
    assert np.allclose(p[:, 0] / p[:, 2] * room.FX / 4 + room.CX / 4, u, atol=1e-3)
    assert np.allclose(p[:, 1] / p[:, 2] * room.FY / 4 + room.CY / 4, v, atol=1e-3)
    # z is quantized to 1 mm, like a uint16 depth image.
    z = p[:, 2].astype(np.float64) * 1000
    assert np.abs(z - np.round(z)).max() < 2e-3


def _wall_residual(name: str) -> tuple[float, float]:
    r = frame0(name, step=2)
    k = next(i for i, p in enumerate(r.truth.planes) if p.kind == "wall")
    m = r.valid() & (r.surface == r.plane_surface[k])
    p = r.xyz[m].astype(np.float64)
    a, b, c, d = r.truth.planes[k].coeffs
    res = p @ np.array([a, b, c]) + d
    return float(np.median(p[:, 2])), float(res.std())


def test_depth_noise_grows_with_z_squared():
    z_near, s_near = _wall_residual("stress_wall")  # wall at ~1.6 m
    z_far, s_far = _wall_residual("stress_far")  # wall at ~4.5 m
    assert z_far > 2.5 * z_near
    for z, s in ((z_near, s_near), (z_far, s_far)):
        model = scenes.NOISE_A + scenes.NOISE_B * z * z
        assert 0.8 * model < s < 1.25 * model, (z, s, model)
    assert s_far > 5 * s_near


def test_dropout_is_higher_at_grazing_floor_than_near():
    r = frame0("rgbd_bag_0", step=2)
    grid_s = r.surface.reshape(r.height, r.width)
    nan = ~r.valid().reshape(r.height, r.width)
    floor = grid_s == r.plane_surface[0]
    near = floor.copy()
    near[: int(r.height * 0.8)] = False  # bottom rows: floor within ~1 m
    far = floor.copy()
    far[int(r.height * 0.62) :] = False  # rows just below the horizon: floor at 3+ m
    base = nan[near].mean()
    assert 0.01 < base < 0.06
    assert nan[far].mean() > 2 * base


def test_nothing_hit_or_too_far_is_nan():
    r = frame0("stress_far", step=4)
    assert (~r.valid()[r.surface < 0]).all()
    z = r.xyz[r.valid(), 2]
    assert z.max() <= scenes.MAX_DEPTH and z.min() >= scenes.MIN_DEPTH


def test_colour_is_shifted_against_geometry():
    # Colour comes from a shifted image, so some cylinder points wear the wall's colour.
    r = frame0("stress_wall", step=2)
    cyl = r.valid() & (r.surface == r.cylinder_surface[0])
    h, s, v = hsv(r.rgb[cyl])
    wall_like = (s < 0.12) & (v > 0.8)
    assert 0.002 < wall_like.mean() < 0.15


@pytest.mark.parametrize(
    "name",
    [
        "rgbd_bag_0",
        "rgbd_bag_1",
        "rgbd_bag_2",
        "stress_table",
        "stress_close_pair",
        "stress_half_view",
        "stress_far",
    ],
)
def test_mean_hsv_of_each_cylinder_is_in_its_band(name):
    step = 2
    r = frame0(name, step=step)
    checked = 0
    for k, cyl in enumerate(r.truth.cylinders):
        if cyl.visible_points * step * step < 4000:
            continue  # slivers behind another cylinder: colour is mostly the neighbours'
        m = r.valid() & (r.surface == r.cylinder_surface[k])
        h, s, v = mean_hsv(r.rgb[m])
        (h0, h1), (s0, s1), (v0, v1) = room.HSV_BANDS[cyl.color]
        assert h0 <= h <= h1 and s0 <= s <= s1 and v0 <= v <= v1, (cyl.color, h, s, v)
        if cyl.color == "pink":
            (rh0, rh1), (rs0, rs1), _ = room.HSV_BANDS["red"]
            assert not (rh0 <= h <= rh1) and not (rs0 <= s <= rs1)
        checked += 1
    assert checked >= 1


def test_pink_band_does_not_overlap_red():
    (ph0, ph1), (ps0, ps1), _ = room.HSV_BANDS["pink"]
    (rh0, rh1), (rs0, rs1), _ = room.HSV_BANDS["red"]
    assert ph1 < rh0 and ps0 > rs1


def test_rgbd_bag_1_moves_and_has_several_colours():
    ps = scenes.poses("rgbd_bag_1", scenes.SPECS["rgbd_bag_1"].frames_full, 1)
    assert len(ps) >= 20
    travel = np.linalg.norm(np.subtract(ps[-1].position, ps[0].position))
    assert travel > 0.5
    scene = scenes.build_scene("rgbd_bag_1", 1)
    colours = [c.color for c in scene.cylinders]
    assert len(colours) >= 4 and {"red", "green", "blue"} <= set(colours)


def test_stress_scene_geometry():
    pair = scenes.build_scene("stress_close_pair", 1).cylinders
    assert abs(np.hypot(pair[0].x - pair[1].x, pair[0].z - pair[1].z) - 0.15) < 1e-9
    far = sorted(c.z for c in scenes.build_scene("stress_far", 1).cylinders)
    assert far[0] < 2.0 - 0.2 and far[1] - room.RADIUS > 2.0
    r = frame0("stress_wall", step=4)
    counts = {
        p.kind: int((r.valid() & (r.surface == s)).sum())
        for p, s in zip(r.truth.planes, r.plane_surface)
    }
    assert counts["wall"] > counts["floor"]
    t = frame0("stress_table", step=4)
    table = [p for p in t.truth.planes if p.kind == "table"]
    assert table and 0 < table[0].coeffs[3] < 0.3  # a horizontal plane below the camera
    half = frame0("stress_half_view", step=4)
    grid = half.surface.reshape(half.height, half.width)
    edge_cyl = half.cylinder_surface[0]
    assert (grid[:, -1] == edge_cyl).any()  # touches the right border


def test_same_seed_same_frame_other_seed_differs():
    a, b = frame0("rgbd_bag_2", 5, step=8), frame0("rgbd_bag_2", 5, step=8)
    assert np.array_equal(a.xyz, b.xyz, equal_nan=True) and np.array_equal(a.rgb, b.rgb)
    assert a.truth == b.truth
    c = frame0("rgbd_bag_2", 6, step=8)
    assert not np.array_equal(a.xyz, c.xyz, equal_nan=True)


def test_unknown_scene_and_bad_step_raise():
    with pytest.raises(RecordingError):
        scenes.build_scene("rgbd_bag_9", 1)
    with pytest.raises(RecordingError):
        scenes.render(scenes.build_scene("stress_far", 1), scenes.Pose(), 0, 1, step=0)
