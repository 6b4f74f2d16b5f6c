"""The index-based structures the checks use agree with the set operations they replace."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from grader.checks.common import row_keys
from grader.geometry import held, sorted_unique
from grader.recordings.decoded import FrameTruth, RecordingTruth
from grader.recordings.labels import label_points
from grader.recordings.model import Cloud
from grader.recordings.parsedcache import load_parsed, save_parsed
from grader.recordings.pointindex import PointIndex
from grader.recordings.truth import Cylinder, Plane, Truth, TruthFrame
from grader.spill import is_mapped

FLOOR = Plane("floor", [0.0, -1.0, 0.0, 0.30])
WALL = Plane("wall", [0.0, 0.0, -1.0, 2.0])
TILTED = Plane("table", [0.1, -0.99, 0.05, 0.10])
CYLS = [
    Cylinder("red", [0.0, 0.10, 1.0], [0.0, -1.0, 0.0], 0.055, 0.40, 100),
    # Close beside the first (a point can be in reach of both) and tilted.
    Cylinder("pink", [0.12, 0.10, 1.02], [0.05, -1.0, 0.02], 0.055, 0.40, 100),
    Cylinder("blue", [-0.5, 0.0, 3.0], [0.0, -1.0, 0.0], 0.055, 0.40, 100),
]


def _tricky_cloud(rng: np.random.Generator) -> np.ndarray:
    """An organized-cloud-like (N, 3) float32 array with every case a row match can get wrong.

    NaN rows, rows with a single NaN, exact duplicate rows at different indices, +0.0 and -0.0
    (different bits, equal floats), and rows one ulp apart.
    """
    xyz = rng.normal(0.0, 1.0, (4000, 3)).astype(np.float32)
    xyz[rng.random(len(xyz)) < 0.2] = np.nan
    xyz[::97, 1] = np.nan
    xyz[100:110] = xyz[200:210]  # duplicates
    xyz[300] = [0.0, 0.5, 1.0]
    xyz[301] = [-0.0, 0.5, 1.0]
    xyz[302] = xyz[303]
    xyz[302, 2] = np.nextafter(xyz[303, 2], np.float32(np.inf))
    return xyz


def _finite(xyz: np.ndarray) -> np.ndarray:
    return xyz[np.isfinite(xyz).all(axis=1)]


def _queries(xyz: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    fin = np.flatnonzero(np.isfinite(xyz).all(axis=1))
    foreign = rng.normal(5.0, 1.0, (50, 3)).astype(np.float32)
    return {
        "in order": xyz[fin[fin % 3 == 0]],
        "shuffled with foreign rows": rng.permutation(
            np.concatenate([xyz[rng.choice(fin, 800, replace=False)], foreign])
        ),
        "one copy of a duplicate": xyz[[205, 300]],
        "minus zero only": xyz[[301]],
        "one ulp off": xyz[[302]],
        "repeated rows": xyz[[205, 205, 205, 40]],
        "float64": xyz[fin[:500]].astype(np.float64),
        "empty": np.zeros((0, 3), np.float32),
    }


def test_lookup_agrees_with_isin_over_row_keys():
    rng = np.random.default_rng(7)
    xyz = _tricky_cloud(rng)
    pts = _finite(xyz)
    ix = PointIndex.build(xyz)
    assert np.array_equal(ix.xyz[ix.rows], pts)
    for name, q in _queries(xyz, rng).items():
        q = _finite(q)
        for hint in (None, ix.rows[::3]):
            m = ix.lookup(q, hint)
            # The old semantics: which published rows are input rows, and which input rows
            # (every copy of a duplicate) the published cloud holds.
            assert np.array_equal(m.found, np.isin(row_keys(q), row_keys(pts))), name
            assert np.array_equal(m.selected(), np.isin(row_keys(pts), row_keys(q))), name
            got = m.index[m.found]
            assert np.array_equal(
                xyz[got].view(np.uint32), np.asarray(q, np.float32)[m.found].view(np.uint32)
            ), name


def test_lookup_never_passes_a_key_collision():
    """A foreign row with an input row's key (a forced collision) is not an input row."""
    rng = np.random.default_rng(3)
    xyz = rng.normal(0.0, 1.0, (50, 3)).astype(np.float32)
    ix = PointIndex.build(xyz)
    forged = PointIndex(ix.keys.copy(), ix.first.copy(), ix.group, ix.rows, xyz.copy())
    forged.xyz[forged.first[0]] += 1.0  # the key stays, the bits change
    m = forged.lookup(xyz[[ix.first[0]]])
    assert not m.found.any()


def test_held_and_sorted_unique_agree_with_numpy():
    rng = np.random.default_rng(11)
    for n in (0, 1, 50, 5000):
        a = rng.integers(-(2**40), 2**40, n) // (2**30)
        t = sorted_unique(a)
        assert np.array_equal(t, np.unique(a))
        for v in (a[: n // 2], rng.integers(-(2**12), 2**12, 300), np.zeros(0, np.int64)):
            assert np.array_equal(held(t, v), np.isin(t, v))


def _label_points_before(xyz, frame, plane_tol=0.03, cylinder_tol=0.02, noise_per_z2=0.005):
    """label_points as it was before its near-point prefilter (the semantics to keep)."""
    p = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    n = len(p)
    plane_index = np.full(n, -1, dtype=np.int16)
    cylinder_index = np.full(n, -1, dtype=np.int16)
    finite = np.isfinite(p).all(axis=1)
    if not finite.any():
        return plane_index, cylinder_index
    idx = np.flatnonzero(finite)
    q = p[idx]
    grow = noise_per_z2 * q[:, 2] * q[:, 2]
    best = np.full(len(q), np.inf)
    best_cyl = np.full(len(q), -1, dtype=np.int16)
    for k, cyl in enumerate(frame.cylinders):
        axis = np.asarray(cyl.axis, dtype=np.float64)
        axis = axis / np.linalg.norm(axis)
        v = q - np.asarray(cyl.center, dtype=np.float64)
        along = v @ axis
        radial = np.sqrt(np.maximum(0.0, np.einsum("ij,ij->i", v, v) - along * along))
        off = np.abs(radial - cyl.radius)
        tol = cylinder_tol + grow
        inside = (off <= tol) & (np.abs(along) <= cyl.height / 2 + tol) & (off < best)
        best = np.where(inside, off, best)
        best_cyl[inside] = k
    cylinder_index[idx] = best_cyl
    rng = np.linalg.norm(q, axis=1)
    unit = q / np.maximum(rng, 1e-9)[:, None]
    best = np.full(len(q), np.inf)
    best_plane = np.full(len(q), -1, dtype=np.int16)
    for k, pl in enumerate(frame.planes):
        a, b, c, d = (float(x) for x in pl.coeffs)
        nrm = float(np.sqrt(a * a + b * b + c * c))
        nv = np.array([a, b, c]) / nrm
        dist = np.abs(q @ nv + d / nrm)
        along_ray = dist / np.maximum(np.abs(unit @ nv), 1e-3)
        inside = (dist <= plane_tol + grow) & (along_ray < best)
        best = np.where(inside, along_ray, best)
        best_plane[inside] = k
    best_plane[best_cyl >= 0] = -1
    plane_index[idx] = best_plane
    return plane_index, cylinder_index


def test_label_prefilter_keeps_every_label():
    """Points crowded at the cylinders' rims and tolerance shells, and where planes meet."""
    rng = np.random.default_rng(5)
    frame = TruthFrame(0, [FLOOR, WALL, TILTED], CYLS)
    parts = []
    for cyl in CYLS:
        c = np.asarray(cyl.center)
        ang = rng.uniform(0, 2 * np.pi, 20000)
        r = cyl.radius + rng.uniform(-0.06, 0.06, len(ang))
        h = rng.uniform(-cyl.height / 2 - 0.06, cyl.height / 2 + 0.06, len(ang))
        parts.append(c + np.stack([r * np.cos(ang), -h, r * np.sin(ang)], axis=1))
    parts.append(rng.uniform([-1.5, -0.5, 0.2], [1.5, 0.5, 4.0], (30000, 3)))
    parts.append(np.stack([rng.uniform(-1, 1, 5000), np.full(5000, 0.30), np.full(5000, 2.0)],
                          axis=1) + rng.normal(0, 0.02, (5000, 3)))
    xyz = np.concatenate(parts)
    xyz[::50] = np.nan
    for pts in (xyz, xyz.astype(np.float32)):
        for tols in ((0.03, 0.02, 0.005), (0.01, 0.005, 0.0), (0.08, 0.06, 0.02)):
            want = _label_points_before(pts, frame, *tols)
            got = label_points(pts, frame, *tols)
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1]), tols
    assert (want[1] >= 0).sum() > 1000  # the fixture does put points on the cylinders


def test_parsed_cache_keeps_the_point_index_once_made(tmp_path: Path):
    from grader.geometry import frame_index

    rng = np.random.default_rng(9)
    xyz = _tricky_cloud(rng)
    tf = TruthFrame(123, [FLOOR], CYLS[:1])
    pi, ci = label_points(xyz, tf)
    cloud = Cloud(xyz, None, 1, len(xyz), 123, "oak")
    rec = RecordingTruth("r", str(tmp_path / "bag"), [FrameTruth(0, 123, cloud, tf, pi, ci)])
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("x")
    save_parsed(rec, bag, "/t", None, tmp_path / "parsed")
    want = PointIndex.build(xyz)
    q = xyz[[205, 301, 40]]
    # The first grade makes the index on its first search; the second reads it back.
    made: dict[str, int] = {}
    for grade in range(2):
        back = load_parsed("r", bag, "/t", Truth([tf]), None, tmp_path / "parsed")
        assert back is not None
        fr = back.frames[0]
        assert fr.point_index is None  # nothing is made before a check asks
        assert np.array_equal(fr.plane_index, pi) and np.array_equal(fr.cylinder_index, ci)
        ix = frame_index(fr)
        assert not ix.made
        assert np.array_equal(ix.lookup(q).index, want.lookup(q).index)
        assert ix.made
        for f, a in want.arrays().items():
            assert np.array_equal(ix.arrays()[f], a), f
            # Made by the first grade and kept in the derived cache, then held as the cache's
            # mapping (not the heap) by both; the second grade reads it and makes nothing.
            assert is_mapped(ix.arrays()[f]), (grade, f)
            kept = fr.store._path(f"index-{f}")
            if grade == 0:
                made[f] = kept.stat().st_mtime_ns
            else:
                assert kept.stat().st_mtime_ns == made[f], f


def _build_before(xyz: np.ndarray) -> dict[str, np.ndarray]:
    """PointIndex.build as it was (one argsort of the keys): the arrays to keep."""
    xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    rows = np.flatnonzero(np.isfinite(xyz).all(axis=1)).astype(np.int32)
    k = row_keys(xyz[rows])
    order = np.argsort(k, kind="stable")  # stable: duplicates' first row is the earliest
    ks = k[order]
    new = np.ones(len(ks), dtype=bool)
    new[1:] = ks[1:] != ks[:-1]
    group = np.empty(len(k), dtype=np.int32)
    group[order] = np.cumsum(new) - 1
    return {"keys": ks[new], "first": rows[order[new]], "group": group, "rows": rows}


def test_build_agrees_with_one_argsort():
    rng = np.random.default_rng(21)
    clouds = [_tricky_cloud(rng), np.zeros((0, 3), np.float32), np.full((5, 3), np.nan),
              np.ones((7, 3), np.float32)]
    big = rng.normal(0, 2, (300_000, 3)).astype(np.float32)
    big[rng.random(len(big)) < 0.1] = np.nan
    big[1000:1500] = big[50_000:50_500]
    clouds.append(big)
    for xyz in clouds:
        got = PointIndex.build(xyz).arrays()
        for f, want in _build_before(xyz).items():
            assert got[f].dtype == want.dtype, f
            assert np.array_equal(got[f], want), f


def test_key_order_puts_tied_high_bits_in_key_order():
    from grader.recordings.pointindex import _key_order

    rng = np.random.default_rng(4)
    for n in (1, 2, 17, 5000):
        # Few distinct high parts: nearly every key ties another in the high bits.
        high = rng.integers(0, 4, n).astype(np.uint64) << np.uint64(40)
        k = high | rng.integers(0, 2**40, n).astype(np.uint64)
        k[: n // 3] = k[n // 3 : 2 * (n // 3)]  # and exact duplicates
        assert np.array_equal(_key_order(k), np.argsort(k, kind="stable")), n


# -- shortcuts the checks take on the box's rows -------------------------------------------------


def _near_bounds_cloud(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """float32 points on, one ulp inside and one ulp outside each face, plus NaN and inf."""
    pts = rng.uniform(-2.5, 2.5, (20000, 3)).astype(np.float32)
    k = 0
    for ax in range(3):
        for bound in (lo[ax], hi[ax]):
            b32 = np.float32(bound)
            for v in (b32, np.nextafter(b32, np.float32(np.inf)),
                      np.nextafter(b32, np.float32(-np.inf))):
                pts[k:k + 50, ax] = v
                k += 50
    pts[k:k + 40] = np.nan
    pts[k + 40:k + 60, 1] = np.inf
    return pts


def test_in_box_float32_agrees_with_float64_comparison():
    from grader.geometry import in_box

    rng = np.random.default_rng(3)
    # Bounds that float32 cannot hold exactly (0.2, 0.6, 1.1 ...) and one it can (1.0).
    lo, hi = np.array([-1.0, -0.6, 0.2]), np.array([1.1, 0.6, 2.0])
    pts = _near_bounds_cloud(rng, lo, hi)
    p64 = pts.astype(np.float64)
    want = np.all((p64 >= lo) & (p64 <= hi), axis=1)
    assert np.array_equal(in_box(pts, lo, hi), want)
    assert np.array_equal(in_box(p64, lo, hi), want)
    assert 0 < want.sum() < len(pts)


def test_input_box_rows_are_the_finite_rows_inside_the_box():
    from grader.geometry import finite_input, input_box, input_in_box

    rng = np.random.default_rng(4)
    lo, hi = np.array([-1.0, -0.6, 0.2]), np.array([1.0, 0.6, 2.0])
    xyz = _near_bounds_cloud(rng, lo, hi)
    ft = FrameTruth(0, 0, Cloud(xyz, None, 1, len(xyz), 0, "cam"), None)
    box = input_box(ft, lo, hi)
    fin = np.isfinite(xyz).all(axis=1)
    want = np.flatnonzero(fin & np.all((xyz.astype(np.float64) >= lo)
                                       & (xyz.astype(np.float64) <= hi), axis=1))
    assert np.array_equal(box.rows, want)
    assert np.array_equal(box.xyz, xyz[want])
    # The finite-aligned mask the box stage's slow path compares against.
    mask = input_in_box(ft, lo, hi)
    assert np.array_equal(finite_input(ft)[mask], xyz[want])


def test_box_stage_copy_skips_the_search_and_is_exact():
    rng = np.random.default_rng(5)
    xyz = _tricky_cloud(rng)
    ix = PointIndex.build(xyz)
    rows = ix.rows[::3]
    m = ix.lookup(xyz[rows], rows, xyz[rows])
    assert m.copy_of_hint and m.found.all()
    assert np.array_equal(m.index, rows)
    slow = ix.lookup(xyz[rows])
    # Lazily found key positions equal the searched ones; the selection is the same.
    assert np.array_equal(m.keypos, slow.keypos)
    assert np.array_equal(m.selected(), slow.selected())
    # One bit changed: not a copy any more, and the search finds the rest.
    q = xyz[rows].copy()
    q[5, 0] = np.nextafter(q[5, 0], np.float32(np.inf))
    m2 = ix.lookup(q, rows, xyz[rows])
    assert not m2.copy_of_hint and m2.found.sum() >= len(rows) - 1


def test_voxel_occupancy_dense_and_keyed_agree_with_sorted_keys(monkeypatch):
    from grader.checks import preprocessing as P
    from grader.geometry import cell_keys, in_sorted

    rng = np.random.default_rng(6)
    src = rng.uniform([-1, -0.6, 0.2], [1, 0.6, 2.0], (30000, 3))
    q = np.vstack([src[::7] + rng.normal(0, 0.01, (len(src[::7]), 3)),
                   rng.uniform(-5, 5, (500, 3)), [[1e9, 0, 0], [-1e9, 0, 0]]])
    for v in (0.01, 0.02, 0.05):
        for origin in (np.zeros(3), src.min(axis=0), np.full(3, v / 2)):
            keys = sorted_unique(cell_keys(np.floor((src - origin) / v)))
            want = in_sorted(keys, cell_keys(np.floor((q - origin) / v)))
            for dense in (P.DENSE_CELLS, 0):  # 0: the sorted-keys fallback
                monkeypatch.setattr(P, "DENSE_CELLS", dense)
                occ = P._Occupied(P._columns(src), origin, v)
                assert occ.count == len(keys)
                assert np.array_equal(occ.holds(P._columns(q)), want)


def test_assignment_loaded_alone_is_scipys():
    from scipy.optimize import linear_sum_assignment as scipy_lsa

    from grader.checks.matching import linear_sum_assignment

    rng = np.random.default_rng(7)
    for shape in ((1, 1), (3, 5), (6, 4), (8, 8)):
        cost = np.round(rng.random(shape), 1)  # ties on purpose
        got, want = linear_sum_assignment(cost), scipy_lsa(cost)
        assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))


def test_report_colour_rows_pick_the_points_the_whole_cloud_test_picks():
    from grader.report.render import _near_axis

    rng = np.random.default_rng(8)
    xyz = rng.uniform([-1.5, -0.8, 0.2], [1.5, 0.8, 3.0], (60000, 3)).astype(np.float32)
    xyz[rng.random(len(xyz)) < 0.1] = np.nan
    xyz[::131, 1] = np.inf
    ft = FrameTruth(0, 0, Cloud(xyz, None, 1, len(xyz), 0, "cam"), None)
    lo, hi = np.array([-1.0, -0.6, 0.2]), np.array([1.0, 0.6, 2.0])
    for x, z, r in ((0.1, 1.0, 0.065), (-0.9, 1.9, 0.2), (1.2, 0.5, 0.1), (0.0, 5.0, 0.1)):
        fin = np.isfinite(xyz).all(axis=1)
        p = xyz[fin]
        sel = (p[:, 0] - x) ** 2 + (p[:, 2] - z) ** 2 <= r * r
        sel &= (p[:, 1] >= lo[1]) & (p[:, 1] <= hi[1])
        assert np.array_equal(_near_axis(ft, x, z, r, lo[1], hi[1]), np.flatnonzero(fin)[sel])


def test_voxel_occupancy_and_box_rows_read_back_from_the_derived_store(tmp_path: Path):
    from grader.checks import preprocessing as P
    from grader.geometry import input_box
    from grader.recordings.derivedcache import FrameStore

    rng = np.random.default_rng(9)
    xyz = rng.uniform([-1.5, -0.8, 0.0], [1.5, 0.8, 3.0], (50000, 3)).astype(np.float32)
    xyz[::11] = np.nan
    lo, hi = np.array([-1.0, -0.6, 0.2]), np.array([1.0, 0.6, 2.0])
    q = xyz[np.isfinite(xyz).all(axis=1)][::5].astype(np.float64)

    def frame():
        return FrameTruth(0, 0, Cloud(xyz, None, 1, len(xyz), 0, "cam"), None,
                          store=FrameStore(tmp_path / "derived", 0))

    fits = []
    for _ in range(2):  # made and stored, then read back
        ft = frame()
        box = input_box(ft, lo, hi)
        fits.append([P._voxel_fit(q, box.xyz, v, {}, ft.store, (*lo, *hi)) for v in (0.02, 0.05)])
        assert np.array_equal(box.rows, np.flatnonzero(
            np.isfinite(xyz).all(axis=1) & np.all((xyz >= lo) & (xyz <= hi), axis=1)))
    assert fits[0] == fits[1] == [P._voxel_fit(q, input_box(frame(), lo, hi).xyz, v)
                                  for v in (0.02, 0.05)]
    assert len(list((tmp_path / "derived").glob("0-voxel-*"))) == 2 * 3 * 3
    # A damaged array is made again, never trusted.
    for f in (tmp_path / "derived").glob("0-voxel-*.head.npy"):
        np.save(f, np.array([1, 2], dtype=np.int64))
    assert [P._voxel_fit(q, input_box(frame(), lo, hi).xyz, v, {}, frame().store, (*lo, *hi))
            for v in (0.02, 0.05)] == fits[0]


def test_box_first_match_agrees_with_a_whole_cloud_search():
    """Rows searched among the box's rows, the rest among the whole cloud: the same answer.

    Includes float64 rows just inside a face whose float32 rounding (the bits compared) is an
    input row just outside it, rows exactly on faces, and input rows outside the box.
    """
    from grader.checks.common import BoxMatch, input_match
    from grader.evidence import PublishedCloud
    from grader.geometry import input_box, input_in_box

    rng = np.random.default_rng(17)
    xyz = _tricky_cloud(rng)
    # x faces a hair inside float32 values: -1.0 and 0.9 (as float32) are just outside.
    lo = np.array([-1.0 + 1e-12, -0.8, -1.2])
    hi = np.array([float(np.float32(0.9)) - 1e-12, 1.1, 0.7])
    c = float(np.float32(0.1))
    xyz[3000] = [-1.0, c, c]
    xyz[3001] = [np.float32(0.9), c, c]
    xyz[3002] = [c, np.nextafter(np.float32(-0.8), np.float32(0)), c]  # one ulp inside a face
    xyz[3003] = [c, c, np.nextafter(np.float32(0.7), np.float32(1))]  # one ulp past a face
    ft = FrameTruth(0, 1, Cloud(xyz, None, 1, len(xyz), 1, "oak"), None)
    box = input_box(ft, lo, hi)
    assert not np.isin([3000, 3001, 3003], box.rows).any() and 3002 in box.rows
    whole = PointIndex.build(xyz)
    expect = input_in_box(ft, lo, hi)
    queries = dict(_queries(xyz, rng))
    queries["box rows, shuffled, some dropped"] = rng.permutation(box.xyz)[: len(box.rows) - 7]
    queries["box rows and one outside"] = np.concatenate([box.xyz, xyz[[3001]]])
    queries["inside in float64, outside in float32"] = np.array(
        [[lo[0], c, c], [hi[0], c, c], [c, -0.8, c], [c, c, 0.7]])
    queries["box rows"] = box.xyz.copy()
    for name, q in queries.items():
        q = _finite(q)
        pc = PublishedCloud("/t", "oak", 1, len(q), 12, 12 * len(q), 12 * len(q), [],
                            Cloud(q, None, 1, len(q), 1, "oak"))
        m = input_match(ft, pc, box)
        w = whole.lookup(q)
        assert np.array_equal(m.found, w.found), name
        assert np.array_equal(m.selected(), w.selected()), name
        if isinstance(m, BoxMatch):
            assert np.array_equal(m.index, w.index), name
            sel = w.selected()
            assert m.box_hits() == (int((sel & expect).sum()), int((sel & ~expect).sum())), name
        else:  # a copy names each row itself, where a search names a duplicate's first copy
            assert m.copy_of_hint and name == "box rows", name
            assert np.array_equal(m.index, box.rows), name
    # The first two are input rows outside the box, though inside it in float64.
    assert whole.lookup(queries["inside in float64, outside in float32"]).found[:2].all()
