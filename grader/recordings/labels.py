"""Which truth plane or cylinder each point of a cloud lies on, with depth-scaled tolerances."""

from __future__ import annotations

import numpy as np

from grader.recordings.pointindex import finite_rows
from grader.recordings.truth import TruthFrame

# label_points' tolerances (plane, cylinder, growth per z²): the parsed cache's labels use these.
LABEL_DEFAULTS = (0.03, 0.02, 0.005)

# Past this coordinate size the float32 screen's error bound is not worth trusting: such clouds
# (never a camera's) take the dense float64 path.
_SCREEN_MAX = 1e6


def label_points(
    xyz: np.ndarray,
    frame: TruthFrame,
    plane_tol: float = LABEL_DEFAULTS[0],
    cylinder_tol: float = LABEL_DEFAULTS[1],
    noise_per_z2: float = LABEL_DEFAULTS[2],
) -> tuple[np.ndarray, np.ndarray]:
    """Label points by the truth surface they lie on.

    A point is on a plane when its distance to it is within ``plane_tol + noise_per_z2·z²``
    (when several qualify, the one nearest along the point's ray from the camera wins), and on a cylinder when its distance from
    the axis is within ``radius ± (cylinder_tol + noise_per_z2·z²)`` and its position along
    the axis is within the height, with the same slack (the nearest surface wins). A point on
    a cylinder gets no plane label: the floor ring at a cylinder's foot counts as cylinder.
    The z² growth follows the depth noise of a stereo camera (``noise_per_z2`` is about twice
    the generator's sigma coefficient, so ~98 % of noisy surface points stay inside).

    Every decision is the float64 test above. A float32 screen over the whole cloud (with an
    error bound) settles the points that are clearly in or out; only the points it cannot
    settle, and the points a choice between surfaces needs, are computed in float64 (the same
    expressions, so the labels do not depend on which path a point took).

    Args:
        xyz: (N, 3) points in the frame's camera frame; NaN rows allowed.
        frame: The truth of that frame.
        plane_tol: Plane distance tolerance at z = 0, metres.
        cylinder_tol: Radial and axial tolerance at z = 0, metres.
        noise_per_z2: Growth of both tolerances per square metre of depth.

    Returns:
        ``(plane_index, cylinder_index)``: int16 arrays of length N indexing ``frame.planes``
        and ``frame.cylinders``, -1 for none (and for NaN points).
    """
    p = np.asarray(xyz)
    p = (p if p.dtype in (np.float32, np.float64) else p.astype(np.float64)).reshape(-1, 3)
    n = len(p)
    plane_index = np.full(n, -1, dtype=np.int16)
    cylinder_index = np.full(n, -1, dtype=np.int16)
    if n == 0 or not (frame.planes or frame.cylinders):
        return plane_index, cylinder_index
    # The screen runs in float32 on contiguous columns (half the memory traffic of float64).
    cols = np.ascontiguousarray(p.T, dtype=np.float32)
    big = max(float(np.fmax.reduce(cols, axis=None)), -float(np.fmin.reduce(cols, axis=None)))
    if not big <= _SCREEN_MAX:  # also NaN-only or inf coordinates
        return label_points_dense(p, frame, plane_tol, cylinder_tol, noise_per_z2)
    eps = float(np.finfo(np.float32).eps)
    x32, y32, z32 = cols
    kzz = np.float32(noise_per_z2) * z32
    kzz *= z32
    on_cyl = _cylinders(p, frame, x32, y32, z32, kzz, big, eps,
                        cylinder_tol, noise_per_z2, cylinder_index)
    _planes(p, frame, cols, kzz, big, eps, plane_tol, noise_per_z2, on_cyl, plane_index)
    return plane_index, cylinder_index


def _exact(p: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The finite ones of ``rows`` and their points widened to float64 (exact for float32)."""
    q = p[rows].astype(np.float64)
    keep = finite_rows(q)
    if not keep.all():
        rows, q = rows[keep], q[keep]
    return rows, q


def _cylinders(
    p: np.ndarray, frame: TruthFrame, x32: np.ndarray, y32: np.ndarray, z32: np.ndarray,
    kzz: np.ndarray, big: float, eps: float, cylinder_tol: float, noise_per_z2: float,
    cylinder_index: np.ndarray,
) -> np.ndarray:
    """Label cylinder points into ``cylinder_index``; return the labelled cloud indices."""
    # A point on a cylinder (|along| <= h/2 + tol, radial <= r + tol) is, per coordinate,
    # within (h/2 + tol)·|a_i| + (r + tol)·sqrt(1 - a_i²) = A_i + B_i·tol of the centre, with
    # tol = cylinder_tol + k z²: a box much tighter than the reach sphere's (which the float64
    # test implies). Screen on it in float32, first by depth over the whole cloud.
    cyls = []
    for k, cyl in enumerate(frame.cylinders):
        axis = np.asarray(cyl.axis, dtype=np.float64)
        norm = np.linalg.norm(axis)
        if norm != 0:
            axis = axis / norm
            side = np.sqrt(np.maximum(0.0, 1.0 - axis * axis))
            cyls.append((k, cyl, axis, np.asarray(cyl.center, dtype=np.float64),
                         cyl.height / 2 * np.abs(axis) + cyl.radius * side, np.abs(axis) + side))
    if not cyls:
        return np.zeros(0, dtype=np.intp)
    # |z - cz| - B k z² <= S  <=>  z - B k z² <= cz + S  and  z + B k z² >= cz - S: with the
    # largest B of the frame (a looser screen for the others), two columns serve them all.
    bz = np.float32(max(c[5][2] for c in cyls))
    zlo = z32 - bz * kzz
    zhi = z32 + bz * kzz
    sets = []  # per cylinder: (k, cloud indices inside it, centre, axis)
    for k, cyl, axis, center, aa, bb in cyls:
        margin = 8 * eps * (big + float(np.abs(center).max()) + 2 * noise_per_z2 * big * big
                            + cyl.height + cyl.radius + 2 * cylinder_tol + 1)
        s = aa + bb * cylinder_tol + margin
        cz = float(center[2])
        sz = float(aa[2] + float(bz) * cylinder_tol + margin)
        cand = np.flatnonzero((zlo <= np.float32(cz + sz)) & (zhi >= np.float32(cz - sz)))
        for ax, col in ((0, x32), (1, y32)):
            if len(cand) == 0:
                break
            d = np.abs(col[cand] - np.float32(center[ax])) - np.float32(bb[ax]) * kzz[cand]
            cand = cand[d <= s[ax]]
        if len(cand) == 0:
            continue
        inside = _cylinder_inside(p, cand, cyl, center, axis, cylinder_tol, noise_per_z2)
        if len(inside):
            sets.append((k, inside, center, axis))
    if not sets:
        return np.zeros(0, dtype=np.intp)
    allpts = np.concatenate([s[1] for s in sets])
    if len(sets) == 1:
        cylinder_index[allpts] = sets[0][0]
        return allpts
    for k, inside, _c, _a in sets:
        cylinder_index[inside] = k
    # A point inside several: the nearest surface wins; on a tie the earlier cylinder.
    uniq, counts = np.unique(allpts, return_counts=True)
    multi = uniq[counts > 1]
    if len(multi):
        best = np.full(len(multi), np.inf)
        win = np.full(len(multi), -1, dtype=np.int16)
        for k, inside, center, axis in sets:
            on = np.isin(multi, inside, assume_unique=True)
            if not on.any():
                continue
            cyl = frame.cylinders[k]
            _rows, q = _exact(p, multi[on])
            off, _in = _cylinder_test(q, cyl, center, axis, cylinder_tol, noise_per_z2)
            better = off < best[on]
            idx = np.flatnonzero(on)[better]
            best[idx] = off[better]
            win[idx] = k
        cylinder_index[multi] = win
    return uniq


def _cylinder_test(
    q: np.ndarray, cyl, center: np.ndarray, axis: np.ndarray, cylinder_tol: float,
    noise_per_z2: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The float64 test on (M, 3) points: their distance off the surface and whether inside."""
    grow = noise_per_z2 * q[:, 2] * q[:, 2]
    tol = cylinder_tol + grow
    v = q - center
    along = v @ axis
    radial = np.sqrt(np.maximum(0.0, np.einsum("ij,ij->i", v, v) - along * along))
    off = np.abs(radial - cyl.radius)
    return off, (off <= tol) & (np.abs(along) <= cyl.height / 2 + tol)


def _cylinder_inside(
    p: np.ndarray, cand: np.ndarray, cyl, center: np.ndarray, axis: np.ndarray,
    cylinder_tol: float, noise_per_z2: float,
) -> np.ndarray:
    """The cloud indices among ``cand`` inside the cylinder's tolerance (the float64 test).

    Column-wise float64 arithmetic settles the points clearly in or out (it differs from the
    test's matrix products by rounding only, far below the margins); the rest get the test.
    """
    xs, ys, zs = (p[cand, ax].astype(np.float64) for ax in range(3))
    vx, vy, vz = xs - center[0], ys - center[1], zs - center[2]
    along = vx * axis[0] + vy * axis[1] + vz * axis[2]
    v2 = vx * vx + vy * vy + vz * vz
    r2 = v2 - along * along
    tol = cylinder_tol + noise_per_z2 * zs * zs
    r = float(cyl.radius)
    hi2 = (r + tol) ** 2
    lo = r - tol
    lo2 = np.where(lo > 0, lo * lo, -np.inf)
    v2max = float(np.fmax.reduce(v2)) if len(v2) else 0.0
    tmax = float(np.fmax.reduce(tol)) if len(tol) else 0.0
    d2 = 1e-12 * (1 + v2max + (r + tmax) ** 2)
    da = 1e-12 * (1 + np.sqrt(v2max) + cyl.height / 2 + tmax)
    ha = cyl.height / 2 + tol
    absal = np.abs(along)
    sure = (r2 <= hi2 - d2) & (r2 >= lo2 + d2) & (absal <= ha - da)
    maybe = (r2 <= hi2 + d2) & ((r2 >= lo2 - d2) | ~np.isfinite(r2)) & (absal <= ha + da)
    # Non-finite rows (cannot pass the screen, but never trust it for them) get the test.
    maybe |= ~np.isfinite(v2)
    unsure = np.flatnonzero(maybe & ~sure)
    inside = sure
    if len(unsure):
        rows, q = _exact(p, cand[unsure])
        _off, ok = _cylinder_test(q, cyl, center, axis, cylinder_tol, noise_per_z2)
        inside[unsure] = False
        inside[np.searchsorted(cand, rows[ok])] = True
    return cand[inside]


def _planes(
    p: np.ndarray, frame: TruthFrame, cols: np.ndarray, kzz: np.ndarray, big: float,
    eps: float, plane_tol: float, noise_per_z2: float, on_cyl: np.ndarray,
    plane_index: np.ndarray,
) -> None:
    """Label plane points into ``plane_index`` (never a point already on a cylinder)."""
    n = len(p)
    planes = []  # (k, unit normal, d / norm)
    for k, pl in enumerate(frame.planes):
        a, b, c, d = (float(x) for x in pl.coeffs)
        norm = float(np.sqrt(a * a + b * b + c * c))
        if norm != 0:
            planes.append((k, np.array([a, b, c]) / norm, d / norm))
    if not planes:
        return
    members = []  # per plane: bool over the cloud, "within its tolerance"
    f = np.empty(n, dtype=np.float32)
    tmp = np.empty(n, dtype=np.float32)
    for _k, nv, dn in planes:
        margin = 8 * eps * (3 * big + abs(dn) + noise_per_z2 * big * big + plane_tol + 1)
        # Screen r = |n·p + d| - k z² against plane_tol, in float32, into reused buffers.
        np.multiply(cols[0], np.float32(nv[0]), out=f)
        np.multiply(cols[1], np.float32(nv[1]), out=tmp)
        np.add(f, tmp, out=f)
        np.multiply(cols[2], np.float32(nv[2]), out=tmp)
        np.add(f, tmp, out=f)
        np.add(f, np.float32(dn), out=f)
        np.abs(f, out=f)
        np.subtract(f, kzz, out=f)
        inn = f <= plane_tol - margin
        unsure = np.flatnonzero((f <= plane_tol + margin) ^ inn)
        if len(unsure):
            rows, q = _exact(p, unsure)
            dist = np.abs(q @ nv + dn)
            ptol = plane_tol + noise_per_z2 * q[:, 2] * q[:, 2]
            inn[unsure] = False
            inn[rows[dist <= ptol]] = True
        members.append(inn)
    # Where planes meet (floor and wall), a noisy point can be near both. Depth noise moves a
    # point along its ray, so the plane it came from is the one nearest along the ray: a wall
    # point just above the floor is far from the floor along its (nearly level) ray.
    count = np.zeros(n, dtype=np.uint8)
    label = np.full(n, -1, dtype=np.int16)
    for (k, _nv, _dn), inn in zip(planes, members):
        count += inn
        # Arithmetic, not a boolean-mask store (several times slower on a mixed mask): right
        # for the points on one plane; the rest are chosen below.
        label += np.multiply(inn.view(np.int8), k + 1, dtype=np.int16)
    plane_index[:] = label
    multi = np.flatnonzero(count > 1)
    if len(multi):
        rows, q = _exact(p, multi)
        rng = np.linalg.norm(q, axis=1)
        unit = q / np.maximum(rng, 1e-9)[:, None]
        ray = np.empty((len(planes), len(rows)))
        for j, ((_k, nv, dn), inn) in enumerate(zip(planes, members)):
            # Row by row the same values as on the plane's points alone (no gathers).
            ray[j] = np.abs(q @ nv + dn) / np.maximum(np.abs(unit @ nv), 1e-3)
            ray[j, ~inn[rows]] = np.inf
        # The nearest along the ray wins; on a tie the earlier plane (np.argmin's first).
        plane_index[rows] = np.array([k for k, _nv, _dn in planes], dtype=np.int16)[
            np.argmin(ray, axis=0)]
    plane_index[on_cyl] = -1


def label_points_dense(
    xyz: np.ndarray,
    frame: TruthFrame,
    plane_tol: float = LABEL_DEFAULTS[0],
    cylinder_tol: float = LABEL_DEFAULTS[1],
    noise_per_z2: float = LABEL_DEFAULTS[2],
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`label_points` computed in float64 for every finite point (no screen).

    The path for clouds the float32 screen cannot bound (coordinates past ``_SCREEN_MAX`` or
    infinite), and the reference :func:`label_points` is tested against.

    Args:
        xyz: (N, 3) points; NaN rows allowed.
        frame: The truth of that frame.
        plane_tol: As for :func:`label_points`.
        cylinder_tol: As for :func:`label_points`.
        noise_per_z2: As for :func:`label_points`.

    Returns:
        As for :func:`label_points`.
    """
    p = np.asarray(xyz)
    p = (p if p.dtype in (np.float32, np.float64) else p.astype(np.float64)).reshape(-1, 3)
    n = len(p)
    plane_index = np.full(n, -1, dtype=np.int16)
    cylinder_index = np.full(n, -1, dtype=np.int16)
    finite = finite_rows(p)
    if not finite.any():
        return plane_index, cylinder_index
    idx = np.flatnonzero(finite)
    q = p[idx].astype(np.float64)  # the finite rows only: float32 widens exactly
    grow = noise_per_z2 * q[:, 2] * q[:, 2]

    best_cyl = _dense_cylinders(q, frame, cylinder_tol + grow)
    cylinder_index[idx] = best_cyl
    best_plane = _dense_planes(q, frame, plane_tol + grow)
    best_plane[best_cyl >= 0] = -1
    plane_index[idx] = best_plane
    return plane_index, cylinder_index


def _dense_cylinders(q: np.ndarray, frame: TruthFrame, ctol: np.ndarray) -> np.ndarray:
    """Per point of ``q`` (float64), the cylinder whose surface it is nearest within its
    tolerance ``ctol`` (-1: none)."""
    best = np.full(len(q), np.inf)
    best_cyl = np.full(len(q), -1, dtype=np.int16)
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
    return best_cyl


def _dense_planes(q: np.ndarray, frame: TruthFrame, ptol: np.ndarray) -> np.ndarray:
    """Per point of ``q`` (float64), the plane within its tolerance ``ptol`` that its camera
    ray meets first (-1: none)."""
    best = np.full(len(q), np.inf)
    best_plane = np.full(len(q), -1, dtype=np.int16)
    for k, pl in enumerate(frame.planes):
        a, b, c, d = (float(x) for x in pl.coeffs)
        norm = float(np.sqrt(a * a + b * b + c * c))
        if norm == 0:
            continue
        nv = np.array([a, b, c]) / norm
        dist = np.abs(q @ nv + d / norm)
        near = np.flatnonzero(dist <= ptol)
        if len(near) == 0:
            continue
        qn = q[near]
        rng = np.linalg.norm(qn, axis=1)
        unit = qn / np.maximum(rng, 1e-9)[:, None]
        along_ray = dist[near] / np.maximum(np.abs(unit @ nv), 1e-3)
        inside = along_ray < best[near]
        best[near[inside]] = along_ray[inside]
        best_plane[near[inside]] = k
    return best_plane
