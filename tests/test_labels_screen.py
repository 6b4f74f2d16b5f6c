"""The screened label_points labels every point exactly as the float64 implementation did."""

from __future__ import annotations

import numpy as np
import pytest

from grader.recordings import labels, scenes
from grader.recordings.cloud import decode_cloud
from grader.recordings.labels import label_points, label_points_dense
from grader.recordings.pointindex import finite_rows
from grader.recordings.reader import read_clouds
from grader.recordings.truth import Cylinder, Plane, TruthFrame, load_truth
from grader.resources import recordings_dir

FLOOR = Plane("floor", [0.0, -1.0, 0.0, 0.30])
WALL = Plane("wall", [0.0, 0.0, -1.0, 2.0])
TILTED = Plane("table", [0.1, -0.99, 0.05, 0.10])
CYLS = [
    Cylinder("red", [0.0, 0.10, 1.0], [0.0, -1.0, 0.0], 0.055, 0.40, 100),
    Cylinder("pink", [0.12, 0.10, 1.02], [0.05, -1.0, 0.02], 0.055, 0.40, 100),
    Cylinder("blue", [-0.5, 0.0, 3.0], [0.0, -1.0, 0.0], 0.055, 0.40, 100),
]


def _label_points_float64(xyz, frame, plane_tol=0.03, cylinder_tol=0.02, noise_per_z2=0.005):
    """label_points as it was before the float32 screen, verbatim: the labels to keep."""
    p = np.asarray(xyz)
    p = (p if p.dtype in (np.float32, np.float64) else p.astype(np.float64)).reshape(-1, 3)
    n = len(p)
    plane_index = np.full(n, -1, dtype=np.int16)
    cylinder_index = np.full(n, -1, dtype=np.int16)
    finite = finite_rows(p)
    if not finite.any():
        return plane_index, cylinder_index
    idx = np.flatnonzero(finite)
    q = p[idx].astype(np.float64)
    grow = noise_per_z2 * q[:, 2] * q[:, 2]
    best = np.full(len(q), np.inf)
    best_cyl = np.full(len(q), -1, dtype=np.int16)
    ctol = cylinder_tol + grow
    for k, cyl in enumerate(frame.cylinders):
        axis = np.asarray(cyl.axis, dtype=np.float64)
        norm = np.linalg.norm(axis)
        if norm == 0:
            continue
        axis = axis / norm
        center = np.asarray(cyl.center, dtype=np.float64)
        reach = cyl.height / 2 + cyl.radius + 1e-6
        near = np.flatnonzero(np.abs(q[:, 2] - center[2]) <= reach + 2 * ctol)
        for ax in (0, 1):
            near = near[np.abs(q[near, ax] - center[ax]) <= reach + 2 * ctol[near]]
        if len(near) == 0:
            continue
        v = q[near] - center
        along = v @ axis
        radial = np.sqrt(np.maximum(0.0, np.einsum("ij,ij->i", v, v) - along * along))
        off = np.abs(radial - cyl.radius)
        tol = ctol[near]
        inside = (off <= tol) & (np.abs(along) <= cyl.height / 2 + tol) & (off < best[near])
        best[near[inside]] = off[inside]
        best_cyl[near[inside]] = k
    cylinder_index[idx] = best_cyl
    best = np.full(len(q), np.inf)
    best_plane = np.full(len(q), -1, dtype=np.int16)
    ptol = plane_tol + grow
    for k, pl in enumerate(frame.planes):
        a, b, c, d = (float(x) for x in pl.coeffs)
        norm = float(np.sqrt(a * a + b * b + c * c))
        if norm == 0:
            continue
        n = np.array([a, b, c]) / norm
        dist = np.abs(q @ n + d / norm)
        near = np.flatnonzero(dist <= ptol)
        if len(near) == 0:
            continue
        qn = q[near]
        rng = np.linalg.norm(qn, axis=1)
        unit = qn / np.maximum(rng, 1e-9)[:, None]
        along_ray = dist[near] / np.maximum(np.abs(unit @ n), 1e-3)
        inside = along_ray < best[near]
        best[near[inside]] = along_ray[inside]
        best_plane[near[inside]] = k
    best_plane[best_cyl >= 0] = -1
    plane_index[idx] = best_plane
    return plane_index, cylinder_index


@pytest.fixture
def screened(monkeypatch):
    """label_points with its dense fallback disabled: the screen must decide."""

    def no_dense(*a, **k):
        raise AssertionError("the dense path ran")

    monkeypatch.setattr(labels, "label_points_dense", no_dense)
    return label_points


def _same(got, want):
    assert got[0].dtype == want[0].dtype == np.int16
    assert got[1].dtype == want[1].dtype == np.int16
    assert np.array_equal(got[0], want[0]), np.flatnonzero(got[0] != want[0])[:10]
    assert np.array_equal(got[1], want[1]), np.flatnonzero(got[1] != want[1])[:10]


def _shells(rng: np.random.Generator, frame: TruthFrame, k2: float) -> np.ndarray:
    """Points crowded on every tolerance boundary: rims, radial shells, plane shells, seams."""
    parts = []
    for cyl in frame.cylinders:
        c, a = np.asarray(cyl.center), np.asarray(cyl.axis) / np.linalg.norm(cyl.axis)
        u = np.cross(a, [1.0, 0, 0])
        u /= np.linalg.norm(u)
        w = np.cross(a, u)
        m = 40000
        ang = rng.uniform(0, 2 * np.pi, m)
        h = rng.uniform(-cyl.height / 2 - 0.1, cyl.height / 2 + 0.1, m)
        z = c[2]
        tol = 0.02 + k2 * z * z
        # Radii on (and a hair either side of) r ± tol, and spread across the band.
        # A hair: float32 rounding (1e-7) for the screen, float64 rounding (1e-15) for the
        # column-wise float64 test.
        hair = rng.normal(0, 1, m) * rng.choice([1e-7, 1e-15], m)
        edge = cyl.radius + rng.choice([-1.0, 1.0], m) * tol * (1 + hair)
        r = np.where(rng.random(m) < 0.5, edge, cyl.radius + rng.uniform(-2, 2, m) * tol)
        parts.append(c + r[:, None] * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * w)
                     + h[:, None] * a)
    for pl in frame.planes:
        nv = np.asarray(pl.coeffs[:3]) / np.linalg.norm(pl.coeffs[:3])
        m = 40000
        p0 = rng.uniform([-1.5, -0.6, 0.3], [1.5, 0.6, 4.5], (m, 3))
        p0 -= (p0 @ nv + pl.coeffs[3])[:, None] * nv  # onto the plane
        tol = 0.03 + k2 * p0[:, 2] ** 2
        hair = rng.normal(0, 1, m) * rng.choice([1e-7, 1e-15], m)
        off = rng.choice([-1.0, 1.0], m) * tol * (1 + hair)
        parts.append(p0 + off[:, None] * nv)
    parts.append(rng.uniform([-1.5, -0.6, 0.2], [1.5, 0.6, 5.0], (40000, 3)))
    xyz = np.concatenate(parts)
    xyz[::53] = np.nan
    xyz[::89, 1] = np.nan
    return xyz


@pytest.mark.parametrize("tols", [(0.03, 0.02, 0.005), (0.01, 0.005, 0.0), (0.08, 0.06, 0.02)])
def test_boundary_shells_label_as_before(screened, tols):
    rng = np.random.default_rng(11)
    frame = TruthFrame(0, [FLOOR, WALL, TILTED], CYLS)
    xyz = _shells(rng, frame, tols[2])
    for pts in (xyz, xyz.astype(np.float32)):
        want = _label_points_float64(pts, frame, *tols)
        _same(screened(pts, frame, *tols), want)
        _same(label_points_dense(pts, frame, *tols), want)
    # The fixture really does sit on both sides of the boundaries.
    assert (want[1] >= 0).sum() > 5000 and (want[0] >= 0).sum() > 5000
    assert ((want[1] < 0) & (want[0] < 0)).sum() > 5000


def test_bundled_frames_label_as_before(screened):
    for name in ("rgbd_bag_1", "rgbd_bag_2", "stress_table", "stress_close_pair"):
        by = load_truth(recordings_dir() / f"{name}.truth.json").by_stamp()
        for i, msg in enumerate(read_clouds(recordings_dir() / name)):
            if i % 4:
                continue
            xyz, tf = decode_cloud(msg).xyz, by[msg.stamp_ns]
            _same(screened(xyz, tf), _label_points_float64(xyz, tf))


def _full(name: str, index: int):
    scene = scenes.build_scene(name, 1)
    return scenes.render(scene, scenes.poses(name, index + 1, 1)[index], index, 1)


def test_a_full_resolution_frame_labels_as_before(screened):
    r = _full("rgbd_bag_2", 0)
    assert (r.height, r.width) == (720, 1280)
    want = _label_points_float64(r.xyz, r.truth)
    _same(screened(r.xyz, r.truth), want)
    assert all((want[1] == k).any() for k in range(len(r.truth.cylinders)))


@pytest.mark.slow
@pytest.mark.parametrize(("name", "index"), [("rgbd_bag_1", 12), ("rgbd_bag_1", 23),
                                             ("stress_close_pair", 0), ("stress_far", 1)])
def test_more_full_resolution_frames_label_as_before(screened, name, index):
    r = _full(name, index)
    _same(screened(r.xyz, r.truth), _label_points_float64(r.xyz, r.truth))


def test_clouds_the_screen_cannot_bound_take_the_dense_path():
    frame = TruthFrame(0, [FLOOR, WALL], CYLS[:2])
    rng = np.random.default_rng(3)
    base = _shells(rng, frame, 0.005)
    for bad in (np.inf, -np.inf, 3e7):
        xyz = base.copy()
        xyz[7] = [0.0, bad, 1.0]
        _same(label_points(xyz, frame), _label_points_float64(xyz, frame))
    nan = np.full((10, 3), np.nan, dtype=np.float32)
    assert (label_points(nan, frame)[0] == -1).all()
    empty = np.zeros((0, 3), dtype=np.float32)
    assert len(label_points(empty, frame)[0]) == 0
    assert (label_points(base, TruthFrame(0, [], []))[1] == -1).all()
