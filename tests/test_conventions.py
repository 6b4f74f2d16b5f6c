"""Reading the return conventions of find_plane_ransac, find_single_cylinder and rgb_to_hsv."""

from __future__ import annotations

import numpy as np
import pytest

from grader.checks.conventions import (
    hsv_agreement,
    hsv_triples,
    read_cylinder_return,
    read_plane_return,
)
from grader.checks.cylinders import PROBE_CENTER, PROBE_RADIUS, cylinder_probe_input
from grader.checks.planes import plane_probe_input

PTS, FLOOR = plane_probe_input(5)
N = len(PTS)
UP = np.array([0.0, 1.0, 0.0])


def _plane(value):
    r = read_plane_return(value, PTS, FLOOR)
    return r, r.against(UP, -0.30, FLOOR)


@pytest.mark.parametrize(
    ("value", "convention"),
    [
        ((np.array([0.0, 1.0, 0.0]), -0.30, FLOOR), "(normal, d, mask)"),
        ((np.array([0.0, -2.0, 0.0]), 0.60, FLOOR), "(normal, d, mask)"),  # unnormalized, flipped
        ((np.array([0.0, 1.0, 0.0, -0.30]), FLOOR), "(model(4,), mask)"),
        (([0.0, 1.0, 0.0, -0.30], FLOOR.tolist()), "(model(4,), mask)"),
        ((PTS[~FLOOR], FLOOR), "(points_without_plane, mask)"),
        ((FLOOR,), "(mask)"),
        (FLOOR, "bare mask"),
        (np.flatnonzero(FLOOR), "bare indices"),
        (
            {"normal": [0.0, 1.0, 0.0], "d": -0.30, "inliers": np.flatnonzero(FLOOR)},
            "dict (normal, d, indices)",
        ),
        (((np.array([0.0, 1.0, 0.0]), -0.30), FLOOR), "(normal, d, mask)"),
        ((0.0, 1.0, 0.0, -0.30), "(model(4,))"),
    ],
)
def test_plane_conventions_read_the_floor(value, convention) -> None:
    r, cmp = _plane(value)
    assert r.readable and r.found
    assert r.convention == convention
    assert cmp["angle_error_deg"] < 1.0
    assert cmp.get("d_error", 0.0) < 0.01


def test_plane_mask_of_points_kept_is_inverted() -> None:
    r, cmp = _plane((np.array([0.0, 1.0, 0.0]), -0.30, ~FLOOR))
    assert any("inverted" in n for n in r.notes)
    assert cmp["inlier_recall"] == pytest.approx(1.0)


def test_plane_from_mask_only_is_fitted() -> None:
    r, cmp = _plane(FLOOR.astype(np.uint8))
    assert r.convention == "bare mask"
    assert cmp["angle_error_deg"] < 1.0 and cmp["d_error"] < 0.005
    assert any("fitted" in n for n in r.notes)


def test_plane_wall_found_instead_shows_the_angle() -> None:
    wall = np.abs(PTS[:, 2] - 1.9) < 0.02
    _r, cmp = _plane((np.array([0.0, 0.0, 1.0]), -1.9, wall))
    assert cmp["angle_error_deg"] == pytest.approx(90.0)


@pytest.mark.parametrize("value", [None, (None, None), (False, None)])
def test_plane_none_on_failure(value) -> None:
    r = read_plane_return(value, PTS, FLOOR)
    assert r.readable and r.found is False


def test_plane_unreadable_object() -> None:
    r = read_plane_return({"__object__": "PlaneModel", "repr": "<PlaneModel>"}, PTS, FLOOR)
    assert not r.readable and "unreadable" in r.convention


CPTS, CNRM = cylinder_probe_input(5)
CN = len(CPTS)
CENTER = np.array(PROBE_CENTER)
ON = np.abs(np.hypot(CPTS[:, 0] - CENTER[0], CPTS[:, 2] - CENTER[2]) - PROBE_RADIUS) < 0.01
AXIS = np.array([0.0, 1.0, 0.0])


@pytest.mark.parametrize(
    ("value", "convention"),
    [
        ((CENTER, AXIS, 0.055, ON), "(center, axis, radius, mask)"),
        ((AXIS, CENTER, 0.055, ON), "(axis, center, radius, mask)"),
        (((CENTER, AXIS, 0.055), ON), "(center, axis, radius, mask)"),
        ((True, ON, AXIS), "(found, axis, mask)"),
        (
            {
                "center": CENTER.tolist(),
                "axis": AXIS.tolist(),
                "radius": 0.055,
                "inliers": np.flatnonzero(ON),
            },
            "dict (center, axis, radius, indices)",
        ),
        ((CENTER, AXIS, 0.055, np.flatnonzero(ON)), "(center, axis, radius, indices)"),
        ((np.concatenate([CENTER, AXIS, [0.055]]), ON), "(model(7,), mask)"),
    ],
)
def test_cylinder_conventions(value, convention) -> None:
    r = read_cylinder_return(value, CPTS)
    assert r.readable and r.found, r
    assert r.convention == convention
    cmp = r.against(CENTER, PROBE_RADIUS)
    assert cmp["center_error_xz"] < 0.005
    assert abs(cmp.get("radius_error", 0.0)) < 0.005


def test_cylinder_none_and_not_found() -> None:
    assert read_cylinder_return(None, CPTS).found is False
    r = read_cylinder_return((False, np.zeros(CN, bool), AXIS), CPTS)
    assert r.found is False and r.readable


def test_hsv_triples_shapes() -> None:
    want = np.array([[10.0, 0.5, 0.25], [200.0, 0.1, 0.9]])
    assert np.allclose(hsv_triples([(10, 0.5, 0.25), [200, 0.1, 0.9]], 2), want)
    assert np.allclose(
        hsv_triples([np.array([10, 0.5, 0.25]), {"h": 200, "s": 0.1, "v": 0.9}], 2), want
    )
    assert np.allclose(hsv_triples(want.T.copy(), 2), want)
    assert np.allclose(hsv_triples((want[:, 0], want[:, 1], want[:, 2]), 2), want)
    bad = hsv_triples([(1, 2), None], 2)
    assert np.isnan(bad).all()


@pytest.mark.parametrize(
    ("scale_h", "scale_sv", "name"),
    [
        (1.0, 1.0, "skeleton"),
        (1 / 360, 1.0, "[0, 1]"),
        (0.5, 1.0, "OpenCV"),
        (1.0, 255.0, "[0, 255]"),
        (0.5, 255.0, "OpenCV 8-bit"),
    ],
)
def test_hsv_conventions_are_told_apart(scale_h, scale_sv, name) -> None:
    rng = np.random.default_rng(0)
    truth = np.column_stack(
        [rng.uniform(0, 360, 300), rng.uniform(0.05, 1, 300), rng.uniform(0.05, 1, 300)]
    )
    student = truth * [scale_h, scale_sv, scale_sv]
    best = hsv_agreement(student, truth, 0.5, 0.005)[0]
    assert best.fraction == 1.0
    assert name in best.convention


def test_hsv_hue_is_circular() -> None:
    truth = np.array([[359.9, 0.5, 0.5]])
    assert hsv_agreement(np.array([[0.1, 0.5, 0.5]]), truth, 0.5, 0.005)[0].fraction == 1.0
    assert hsv_agreement(np.array([[-0.1, 0.5, 0.5]]), truth, 0.5, 0.005)[0].fraction == 1.0


def test_integer_normal_is_not_an_index_list() -> None:
    r, cmp = _plane((np.array([0, 1, 0]), -0.30, FLOOR))
    assert r.convention == "(normal, d, mask)"
    assert cmp["angle_error_deg"] == pytest.approx(0.0)


# -- NumPy scalars and 0-d arrays where numbers were meant: read as numbers, never as missing --
# As the parent decodes a worker's value: NumPy scalars arrive as floats, 0-d arrays as 0-d
# arrays of their dtype (a .npy of shape ()), so both are tried.

def _zero_d(x: float) -> np.ndarray:
    return np.array(x, dtype=np.float32)


@pytest.mark.parametrize("num", [np.float32, _zero_d, lambda x: np.array([x], np.float64)])
def test_plane_d_as_numpy_scalar_or_0d_array(num) -> None:
    r, cmp = _plane((np.array([0.0, 1.0, 0.0], np.float32), num(-0.30), FLOOR))
    assert r.readable and r.found and r.convention == "(normal, d, mask)"
    assert cmp["angle_error_deg"] < 0.5 and abs(cmp["d_error"]) < 0.005


def test_plane_normal_as_a_tuple_of_0d_arrays() -> None:
    normal = tuple(_zero_d(c) for c in (0.0, 1.0, 0.0))
    r, cmp = _plane((normal, _zero_d(-0.30), FLOOR))
    assert r.readable and r.found and r.convention == "(normal, d, mask)"
    assert cmp["angle_error_deg"] < 0.5


@pytest.mark.parametrize("num", [np.float32, _zero_d])
def test_cylinder_radius_as_numpy_scalar_or_0d_array(num) -> None:
    r = read_cylinder_return((CENTER.astype(np.float32), AXIS, num(0.055), ON), CPTS)
    assert r.readable and r.found and r.convention == "(center, axis, radius, mask)"
    assert abs(r.against(CENTER, PROBE_RADIUS)["radius_error"]) < 0.001
    keyed = read_cylinder_return({"center": tuple(_zero_d(c) for c in CENTER),
                                  "axis": AXIS, "radius": num(0.055)}, CPTS)
    assert keyed.readable and abs(keyed.against(CENTER, PROBE_RADIUS)["radius_error"]) < 0.001


def test_hsv_triples_of_numpy_scalars_and_0d_arrays_per_call() -> None:
    want = np.array([[10.0, 0.5, 0.25], [200.0, 0.125, 0.875]])
    scalars = [tuple(np.float32(x) for x in row) for row in want]
    zero_d = [tuple(_zero_d(x) for x in row) for row in want]
    as_dict = [{"h": _zero_d(r[0]), "s": np.float32(r[1]), "v": _zero_d(r[2])} for r in want]
    for value in (scalars, zero_d, as_dict, [np.asarray(r, np.float32) for r in want]):
        got = hsv_triples(value, 2)
        assert got is not None and np.isfinite(got).all(), value
        assert np.allclose(got, want, atol=1e-6)
    # A vectorized return of three 0-d arrays per column is one colour, not N: not read as N.
    assert hsv_triples(tuple(_zero_d(x) for x in want[0]), 2) is None
