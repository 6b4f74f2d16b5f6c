"""Which truth plane or cylinder each point of a cloud lies on, with depth-scaled tolerances."""

from __future__ import annotations

import numpy as np

from grader.recordings.pointindex import finite_rows
from grader.recordings.truth import TruthFrame

# label_points' tolerances (plane, cylinder, growth per z²): the parsed cache's labels use these.
LABEL_DEFAULTS = (0.03, 0.02, 0.005)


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
    finite = finite_rows(p)
    if not finite.any():
        return plane_index, cylinder_index
    idx = np.flatnonzero(finite)
    q = p[idx].astype(np.float64)  # the finite rows only: float32 widens exactly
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
        # Only points within reach can be on it: |p - c| <= hypot(h/2 + tol, r + tol), which
        # is at most h/2 + r + 2 tol, and |z - cz| <= |p - c|. The exact test below runs on
        # those alone (with a margin, so rounding never drops a point the test would keep).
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

    # Where planes meet (floor and wall), a noisy point can be near both. Depth noise moves a
    # point along its ray, so the plane it came from is the one nearest along the ray: a wall
    # point just above the floor is far from the floor along its (nearly level) ray.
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
        # The ray test only for points within the distance (the rest cannot be inside).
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
