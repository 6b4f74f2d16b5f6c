"""A seeded, vectorized ray caster of OAK-D-like organized clouds with their truth."""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np

from grader.recordings import RecordingError
from grader.recordings.cloud import encode_cloud
from grader.recordings.model import OAKD_FRAME, CloudMessage
from grader.recordings.room import (
    AMBIENT,
    CX,
    CY,
    DIFFUSE,
    FLOOR_Y,
    FX,
    FY,
    HEIGHT_PX,
    LIGHT,
    WIDTH,
    BoxPrim,
    CylinderPrim,
    PlanePrim,
    Scene,
    ceiling_plane,
    cylinder,
    floor_plane,
    wall_x,
    wall_z,
)
from grader.recordings.truth import Cylinder, Plane, TruthFrame

try:
    from grader.recordings import stress as _hidden
except ImportError:  # the student edition is built without the hidden stress scenes
    _hidden = None

FIRST_STAMP_NS = 1_765_000_000_500_000_000
PERIOD_NS = 500_000_000  # the course throttles the cloud to 2 Hz

# Depth model: sigma along the ray = NOISE_A + NOISE_B * z^2 (metres), like a stereo camera
# whose disparity error is constant; depth is then quantized to 1 mm (a uint16 depth image).
NOISE_A = 0.001
NOISE_B = 0.0025
MIN_DEPTH, MAX_DEPTH = 0.20, 6.0
DROPOUT = 0.02  # everywhere
GRAZING_COS = 0.2  # below this |cos(incidence)| dropout rises linearly ...
GRAZING_DROPOUT = 0.5  # ... to this at a tangent ray
EDGE_DROPOUT = 0.5  # at a depth discontinuity (stereo matching fails there)

# The render's colour noise, and what a ray that hits nothing in range sees.
COLOR_NOISE = 2.5  # per-pixel sigma, in 8-bit units
BACKGROUND_RGB = (0.18, 0.18, 0.2)  # nothing within range: a dark far room

MIN_PLANE_POINTS = 1000  # full-resolution points for a plane to count as visible


@dataclass
class Pose:
    """A camera pose: position in the world and yaw (about y), pitch (about x), roll (about z)."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0

    def rotation(self) -> np.ndarray:
        """Return the camera-to-world rotation."""
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        cr, sr = math.cos(self.roll), math.sin(self.roll)
        ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
        rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
        return ry @ rx @ rz


@dataclass
class Rendered:
    """One rendered frame, organized (rows of ``width`` points), with per-point surface ids.

    ``surface`` indexes :meth:`Scene.surfaces` (-1: nothing hit); it is set for invalid
    (NaN) points too. ``truth`` has the planes and cylinders of this frame.
    """

    xyz: np.ndarray  # (h*w, 3) float32, NaN where invalid
    rgb: np.ndarray  # (h*w, 3) uint8
    surface: np.ndarray  # (h*w,) int16
    height: int
    width: int
    stamp_ns: int
    truth: TruthFrame
    plane_surface: list[int]  # surface id of each truth plane
    cylinder_surface: list[int]  # surface id of each truth cylinder
    step: int = 1

    def valid(self) -> np.ndarray:
        """Boolean mask of points with finite xyz."""
        return np.isfinite(self.xyz[:, 2])

    def decimated(self, k: int) -> Rendered:
        """Return every k-th point of every k-th row, still organized; truth is unchanged.

        The result is what a camera with intrinsics fx/k, fy/k, cx/k, cy/k would see, so its
        ``truth.cylinders[*].visible_points`` still counts this render's resolution.
        """
        if k == 1:
            return self
        keep = (slice(None, None, k), slice(None, None, k))

        def grid(a: np.ndarray) -> np.ndarray:
            return a.reshape(self.height, self.width, *a.shape[1:])[keep]

        xyz = grid(self.xyz)
        h, w = xyz.shape[:2]
        return Rendered(
            xyz=np.ascontiguousarray(xyz.reshape(-1, 3)),
            rgb=np.ascontiguousarray(grid(self.rgb).reshape(-1, 3)),
            surface=np.ascontiguousarray(grid(self.surface).reshape(-1)),
            height=h,
            width=w,
            stamp_ns=self.stamp_ns,
            truth=self.truth,
            plane_surface=self.plane_surface,
            cylinder_surface=self.cylinder_surface,
            step=self.step * k,
        )

    def message(self, index: int = 0) -> CloudMessage:
        """Encode as an OAK-D ``PointCloud2`` (point_step 32, rgb at 16, NaN kept)."""
        return encode_cloud(
            self.xyz,
            self.rgb,
            height=self.height,
            width=self.width,
            stamp_ns=self.stamp_ns,
            frame_id=OAKD_FRAME,
            is_dense=False,
            index=index,
        )


def stamp_ns(index: int) -> int:
    """Return the header stamp of frame ``index`` (2 Hz from 1765000000.5 s)."""
    return FIRST_STAMP_NS + index * PERIOD_NS


# ---------------------------------------------------------------------------------------------
# Ray casting. Rays are (Dx, Dy, Dz) in the world with camera-z = 1, so the ray parameter s is
# the camera depth z of the hit.


def _rays(us: np.ndarray, vs: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, ...]:
    xc = (us - CX) / FX
    yc = (vs - CY) / FY
    d = [rot[i, 0] * xc + rot[i, 1] * yc + rot[i, 2] for i in range(3)]
    return tuple(d)


def _hit_plane(p: PlanePrim, o: np.ndarray, d: tuple[np.ndarray, ...]) -> np.ndarray:
    n = p.normal
    denom = n[0] * d[0] + n[1] * d[1] + n[2] * d[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -(n[0] * o[0] + n[1] * o[1] + n[2] * o[2] + p.d) / denom
    s = np.where(np.isfinite(s) & (s > 1e-6), s, np.inf)
    if p.center is not None:
        with np.errstate(invalid="ignore"):
            rel = [o[i] + s * d[i] - p.center[i] for i in range(3)]
            a = rel[0] * p.e1[0] + rel[1] * p.e1[1] + rel[2] * p.e1[2]
            b = rel[0] * p.e2[0] + rel[1] * p.e2[1] + rel[2] * p.e2[2]
            inside = (np.abs(a) <= p.half[0]) & (np.abs(b) <= p.half[1])
        s = np.where(inside, s, np.inf)
    return s


def _hit_box(b: BoxPrim, o: np.ndarray, d: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """Return (s, entry axis) of the slab test."""
    tmin = np.full(d[0].shape, -np.inf)
    tmax = np.full(d[0].shape, np.inf)
    axis = np.zeros(d[0].shape, dtype=np.int8)
    with np.errstate(divide="ignore", invalid="ignore"):
        for i in range(3):
            t1 = (b.lo[i] - o[i]) / d[i]
            t2 = (b.hi[i] - o[i]) / d[i]
            near = np.fmin(t1, t2)
            far = np.fmax(t1, t2)
            better = near > tmin
            axis = np.where(better, i, axis)
            tmin = np.where(better, near, tmin)
            tmax = np.fmin(tmax, far)
    hit = (tmax >= tmin) & (tmin > 1e-6)
    return np.where(hit, tmin, np.inf), axis


def _hit_cylinder(c: CylinderPrim, o: np.ndarray, d: tuple[np.ndarray, ...]) -> np.ndarray:
    ox, oz = o[0] - c.x, o[2] - c.z
    a = d[0] * d[0] + d[2] * d[2]
    b = d[0] * ox + d[2] * oz
    cc = ox * ox + oz * oz - c.radius * c.radius
    disc = b * b - a * cc
    with np.errstate(invalid="ignore", divide="ignore"):
        s = (-b - np.sqrt(disc)) / a
        y = o[1] + s * d[1]
        side = (disc >= 0) & (s > 1e-6) & (y >= FLOOR_Y - c.height) & (y <= FLOOR_Y)
        s = np.where(side, s, np.inf)
        # The top cap: only seen from above 0.40 m, which no preset pose is, but kept so a
        # higher camera never looks into an open tube.
        st = (FLOOR_Y - c.height - o[1]) / d[1]
        cx = ox + st * d[0]
        cz = oz + st * d[2]
        cap = (st > 1e-6) & (cx * cx + cz * cz <= c.radius * c.radius)
    return np.fmin(s, np.where(cap, st, np.inf))


def cast(
    scene: Scene, pose: Pose, us: np.ndarray, vs: np.ndarray, *, normals: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, tuple[np.ndarray, ...]]:
    """Cast one ray per pixel (u, v) (any shape, float pixel coordinates of the 1280x720 image).

    Args:
        scene: What to hit.
        pose: The camera.
        us: Pixel columns.
        vs: Pixel rows.
        normals: Also return the world normals at the hits (toward the camera).

    Returns:
        ``(depth, surface, normal, rays)``: camera depth z (inf: nothing hit), surface id
        (-1: none), (3, ...) world normals or None, and the world rays.
    """
    rot = pose.rotation()
    o = np.asarray(pose.position, dtype=float)
    d = _rays(us, vs, rot)
    hits: list[np.ndarray] = []
    box_axes = []
    for p in scene.planes:
        hits.append(_hit_plane(p, o, d))
    for b in scene.boxes:
        s, axis = _hit_box(b, o, d)
        top = (axis == 1) & (d[1] > 0)  # entering through the lower-y (upper) face
        hits.append(np.where(top, s, np.inf))
        hits.append(np.where(top, np.inf, s))
        box_axes.append(axis)
    for c in scene.cylinders:
        hits.append(_hit_cylinder(c, o, d))
    if not hits:
        depth = np.full(us.shape, np.inf)
        return depth, np.full(us.shape, -1, np.int16), None, d
    stack = np.stack(hits)
    sid = np.argmin(stack, axis=0)
    depth = np.take_along_axis(stack, sid[None], axis=0)[0]
    surface = np.where(np.isfinite(depth), sid, -1).astype(np.int16)
    if not normals:
        return depth, surface, None, d
    normal = np.zeros((3, *us.shape))
    kinds = scene.surfaces()
    for k, (kind, i) in enumerate(kinds):
        m = surface == k
        if not m.any():
            continue
        if kind == "plane":
            n = np.asarray(scene.planes[i].normal, dtype=float)
            for j in range(3):
                normal[j][m] = n[j]
        elif kind in ("box_top", "box_side"):
            ax = box_axes[i][m]
            for j in range(3):
                normal[j][m] = np.where(ax == j, -np.sign(d[j][m]), 0.0)
        else:
            c = scene.cylinders[i]
            dep = depth[m]
            px = o[0] + dep * d[0][m] - c.x
            py = o[1] + dep * d[1][m]
            pz = o[2] + dep * d[2][m] - c.z
            cap = py < FLOOR_Y - c.height + 1e-6
            normal[0][m] = np.where(cap, 0.0, px / c.radius)
            normal[1][m] = np.where(cap, -1.0, 0.0)
            normal[2][m] = np.where(cap, 0.0, pz / c.radius)
    # Planes face the camera whichever way they were declared.
    dot = normal[0] * d[0] + normal[1] * d[1] + normal[2] * d[2]
    normal *= np.where(dot > 0, -1.0, 1.0)
    return depth, surface, normal, d


def _albedos(scene: Scene) -> np.ndarray:
    rows = []
    for kind, i in scene.surfaces():
        if kind == "plane":
            rows.append(scene.planes[i].albedo)
        elif kind in ("box_top", "box_side"):
            rows.append(scene.boxes[i].albedo * (1.0 if kind == "box_top" else 0.8))
        else:
            rows.append(scene.cylinders[i].albedo)
    rows.append(np.array(BACKGROUND_RGB))  # index -1
    return np.array(rows)


def _shade(scene: Scene, pose: Pose, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """Colour in [0, 1] (3, ...) of the noise-free image at (u, v)."""
    _depth, surface, normal, _d = cast(scene, pose, us, vs)
    return _shade_hits(scene, surface, normal)


def _shade_hits(scene: Scene, surface: np.ndarray, normal: np.ndarray) -> np.ndarray:
    alb = _albedos(scene)[surface]  # -1 takes the background row
    lam = np.maximum(0.0, LIGHT[0] * normal[0] + LIGHT[1] * normal[1] + LIGHT[2] * normal[2])
    shade = np.where(surface >= 0, AMBIENT + DIFFUSE * lam, 1.0)
    return np.moveaxis(alb, -1, 0) * shade


def _edges(depth: np.ndarray, nbs: list[np.ndarray]) -> np.ndarray:
    edge = np.zeros(depth.shape, dtype=bool)
    fin = np.isfinite(depth)
    for nb in nbs:
        nfin = np.isfinite(nb)
        with np.errstate(invalid="ignore"):
            jump = np.abs(depth - nb) > 0.02 + 0.03 * depth
        edge |= fin & ((nfin & jump) | ~nfin)
    return edge


def render(
    scene: Scene,
    pose: Pose,
    index: int,
    seed: int,
    *,
    step: int = 1,
) -> Rendered:
    """Render frame ``index`` of a scene as the OAK-D would publish it.

    Every random draw is made per full-resolution pixel from a generator seeded by (seed,
    scene name, index), so ``step=k`` gives exactly every k-th pixel of the ``step=1``
    render, and frame ``index`` is the same whatever else is rendered.

    Args:
        scene: The scene.
        pose: The camera pose of this frame.
        index: Frame number (sets the stamp and the noise).
        seed: The recording seed.
        step: Render every ``step``-th pixel in each direction (1 = 1280x720).

    Returns:
        The frame. ``truth.cylinders[*].visible_points`` counts valid points of this render
        (of the full-resolution frame only when ``step == 1``).

    Raises:
        RecordingError: ``step`` is not a positive integer.
    """
    if step < 1:
        raise RecordingError(f"render: step must be >= 1, not {step}")
    rng = np.random.default_rng([seed, zlib.crc32(scene.name.encode()), index])
    sx, sy = rng.integers(1, 5, size=2) * rng.choice([-1, 1], size=2)
    z_noise = rng.standard_normal((HEIGHT_PX, WIDTH), dtype=np.float32)
    drop_u = rng.random((HEIGHT_PX, WIDTH), dtype=np.float32)
    c_noise = rng.standard_normal((3, HEIGHT_PX, WIDTH), dtype=np.float32)

    vi = np.arange(0, HEIGHT_PX, step)
    ui = np.arange(0, WIDTH, step)
    vv, uu = np.meshgrid(vi, ui, indexing="ij")
    us, vs = uu.astype(float), vv.astype(float)
    depth, surface, normal, d = cast(scene, pose, us, vs)

    dropped = drop_u[vv, uu] < _dropout(scene, pose, depth, normal, d, uu, vv, step)

    with np.errstate(invalid="ignore"):
        sigma = NOISE_A + NOISE_B * depth * depth
        z = depth + sigma * z_noise[vv, uu]
        z = np.round(z * 1000.0) / 1000.0  # a uint16 depth image in mm
        ok = np.isfinite(z) & (z >= MIN_DEPTH) & (z <= MAX_DEPTH) & ~dropped
    z = np.where(ok, z, np.nan)
    xyz = np.stack([(us - CX) / FX * z, (vs - CY) / FY * z, z], axis=-1).astype(np.float32)

    rgb = _colour(scene, pose, surface, normal, uu, vv, (int(sx), int(sy)), c_noise, step)

    h, w = vv.shape
    flat_surface = surface.reshape(-1)
    valid = ok.reshape(-1)
    truth, plane_sids, cyl_sids = _truth(scene, pose, index, flat_surface, valid, step)
    return Rendered(
        xyz=xyz.reshape(-1, 3),
        rgb=rgb,
        surface=flat_surface,
        height=h,
        width=w,
        stamp_ns=stamp_ns(index),
        truth=truth,
        plane_surface=plane_sids,
        cylinder_surface=cyl_sids,
        step=step,
    )


def _dropout(scene: Scene, pose: Pose, depth: np.ndarray, normal: np.ndarray, d: np.ndarray,
             uu: np.ndarray, vv: np.ndarray, step: int) -> np.ndarray:
    """Per pixel, the chance the sensor returns no depth: a base rate, more at grazing
    incidence and at depth discontinuities (judged against the full-resolution neighbours)."""
    if step == 1:
        pad = np.pad(depth, 1, mode="edge")
        nbs = [pad[1:-1, :-2], pad[1:-1, 2:], pad[:-2, 1:-1], pad[2:, 1:-1]]
    else:
        nbs = []
        for du, dv in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            nu = np.clip(uu + du, 0, WIDTH - 1).astype(float)
            nv = np.clip(vv + dv, 0, HEIGHT_PX - 1).astype(float)
            nbs.append(cast(scene, pose, nu, nv, normals=False)[0])
    edge = _edges(depth, nbs)
    # Grazing incidence: |cos| between the normal and the ray.
    dn = np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    cos = np.abs(normal[0] * d[0] + normal[1] * d[1] + normal[2] * d[2]) / dn
    return (
        DROPOUT
        + GRAZING_DROPOUT * np.clip((GRAZING_COS - cos) / GRAZING_COS, 0.0, 1.0)
        + EDGE_DROPOUT * edge
    )


def _colour(scene: Scene, pose: Pose, surface: np.ndarray, normal: np.ndarray, uu: np.ndarray,
            vv: np.ndarray, shift: tuple[int, int], c_noise: np.ndarray,
            step: int) -> np.ndarray:
    """The (N, 3) uint8 colours, from the image shifted by ``shift``: registration and sync
    are imperfect."""
    sx, sy = shift
    cu = np.clip(uu + sx, 0, WIDTH - 1)
    cv = np.clip(vv + sy, 0, HEIGHT_PX - 1)
    if step == 1:
        col = _shade_hits(scene, surface, normal)[:, cv, cu]
    else:
        col = _shade(scene, pose, cu.astype(float), cv.astype(float))
    col = col * 255.0 + COLOR_NOISE * c_noise[:, cv, cu]
    rgb = np.clip(np.round(col), 0, 255).astype(np.uint8)
    return np.moveaxis(rgb, 0, -1).reshape(-1, 3)


def _r(v: float) -> float:
    # Rounded so the JSON is short and identical across platforms' last-bit differences.
    return round(float(v), 6) + 0.0


def _truth(
    scene: Scene, pose: Pose, index: int, surface: np.ndarray, valid: np.ndarray, step: int
) -> tuple[TruthFrame, list[int], list[int]]:
    rot = pose.rotation()
    t = np.asarray(pose.position, dtype=float)
    counts = np.bincount(surface[valid].astype(np.int64) + 1, minlength=len(scene.surfaces()) + 1)
    counts = counts[1:]
    kinds = scene.surfaces()
    planes: list[Plane] = []
    plane_sids: list[int] = []
    for k, (kind, i) in enumerate(kinds):
        if kind == "plane":
            prim = scene.planes[i]
            n_w, d_w, pkind = np.asarray(prim.normal, float), prim.d, prim.kind
        elif kind == "box_top" and scene.boxes[i].top_kind:
            b = scene.boxes[i]
            n_w, d_w, pkind = np.array([0.0, -1.0, 0.0]), b.lo[1], b.top_kind
        else:
            continue
        if counts[k] * step * step < MIN_PLANE_POINTS:
            continue
        n_c = rot.T @ n_w
        d_c = float(n_w @ t + d_w)
        if d_c < 0:  # the normal points to the camera's side
            n_c, d_c = -n_c, -d_c
        planes.append(Plane(pkind, [_r(n_c[0]), _r(n_c[1]), _r(n_c[2]), _r(d_c)]))
        plane_sids.append(k)
    cylinders: list[Cylinder] = []
    cyl_sids: list[int] = []
    for k, (kind, i) in enumerate(kinds):
        if kind != "cylinder" or counts[k] == 0:
            continue
        c = scene.cylinders[i]
        centre_w = np.array([c.x, FLOOR_Y - c.height / 2, c.z])
        centre = rot.T @ (centre_w - t)
        axis = rot.T @ np.array([0.0, -1.0, 0.0])  # up
        cylinders.append(
            Cylinder(
                color=c.color,
                center=[_r(v) for v in centre],
                axis=[_r(v) for v in axis],
                radius=c.radius,
                height=c.height,
                visible_points=int(counts[k]),
            )
        )
        cyl_sids.append(k)
    return TruthFrame(stamp_ns(index), planes, cylinders), plane_sids, cyl_sids


# ---------------------------------------------------------------------------------------------
# The recordings.


@dataclass(frozen=True)
class Spec:
    """A named recording: scene builder, camera path, frame counts (full and bundled)."""

    name: str
    description: str
    frames_full: int
    frames_bundled: int


SPECS: dict[str, Spec] = {
    s.name: s
    for s in (
        Spec("rgbd_bag_0", "one green cylinder about 1.2 m ahead", 10, 4),
        Spec("rgbd_bag_1", "camera moving around five red, green and blue cylinders", 24, 8),
        Spec("rgbd_bag_2", "three cylinders: red, pink and blue", 10, 4),
    )
}

if _hidden is not None:
    SPECS.update({n: Spec(n, *v) for n, v in _hidden.SPECS.items()})


def _jit(rng: np.random.Generator, a: float = 0.02) -> float:
    return float(rng.uniform(-a, a))


def build_scene(name: str, seed: int) -> Scene:
    """Build the named scene (layout jittered by a few cm by the seed).

    Args:
        name: One of :data:`SPECS`.
        seed: The recording seed.

    Returns:
        The scene.

    Raises:
        RecordingError: Unknown name.
    """
    if name not in SPECS:
        raise RecordingError(f"unknown synthetic recording {name!r}; one of {', '.join(SPECS)}")
    rng = np.random.default_rng([seed, zlib.crc32(name.encode()), 1_000_000])
    sc = Scene(name, planes=[floor_plane()])
    j = lambda a=0.02: _jit(rng, a)  # noqa: E731
    if name == "rgbd_bag_0":
        sc.planes += [wall_z(3.4 + j(0.1))]
        sc.cylinders += [cylinder("green", 0.05 + j(), 1.2 + j(), rng)]
    elif name == "rgbd_bag_1":
        sc.planes += [wall_z(4.2 + j(0.1), x0=-1.6), wall_x(-1.6), ceiling_plane(2.0)]
        mid = (0.0, 0.6)  # the camera's mean position, for the colour calibration
        for color, x, z in (("red", -0.45, 1.5), ("green", 0.35, 1.2), ("blue", 0.05, 2.1),
                            ("red", 0.95, 2.3), ("green", -0.85, 2.6)):
            sc.cylinders.append(cylinder(color, x + j(), z + j(), rng, cam=mid))
    elif name == "rgbd_bag_2":
        sc.planes += [wall_z(3.0 + j(0.1), x1=1.3), wall_x(1.3)]
        for color, x, z in (("red", -0.4, 1.5), ("pink", 0.05, 1.25), ("blue", 0.45, 1.7)):
            sc.cylinders.append(cylinder(color, x + j(), z + j(), rng))
    elif _hidden is not None and name in _hidden.SPECS:
        _hidden.layout(name, sc, j, rng)
    return sc


def poses(name: str, n: int, seed: int) -> list[Pose]:
    """Return the camera poses of the first ``n`` frames of a recording.

    Frame i's pose does not depend on n. Static recordings jitter by a few mm and a fraction
    of a degree (a robot standing still, a camera on a compliant mount); rgbd_bag_1 drives
    forward about 0.07 m per frame while swaying and turning by up to about 20 degrees.

    Args:
        name: One of :data:`SPECS`.
        n: Number of frames.
        seed: The recording seed.

    Returns:
        The poses.
    """
    rng = np.random.default_rng([seed, zlib.crc32(name.encode()), 2_000_000])
    base_pitch = math.radians(-2.0 + rng.uniform(-0.5, 0.5))
    base_roll = math.radians(rng.uniform(-1.0, 1.0))
    if _hidden is not None and name in _hidden.PITCH_DEG:
        base_pitch = math.radians(_hidden.PITCH_DEG[name])
    out = []
    for i in range(n):
        t = i * PERIOD_NS / 1e9
        if name == "rgbd_bag_1":
            pos = (0.35 * math.sin(0.35 * t), 0.0, 0.07 * t)
            yaw = 0.35 * math.sin(0.3 * t)
            pitch = base_pitch + math.radians(0.8) * math.sin(1.1 * t)
            roll = base_roll + math.radians(1.0) * math.sin(0.7 * t)
        else:
            pos = (rng.normal(0, 0.002), 0.0, rng.normal(0, 0.002))
            yaw = math.radians(rng.normal(0, 0.2))
            pitch = base_pitch + math.radians(rng.normal(0, 0.15))
            roll = base_roll + math.radians(rng.normal(0, 0.15))
        out.append(Pose(pos, yaw, pitch, roll))
    return out


def render_recording(
    name: str, seed: int, n: int | None = None, step: int = 1
) -> list[Rendered]:
    """Render the first ``n`` frames of a recording (default: its full frame count).

    Args:
        name: One of :data:`SPECS`.
        seed: The recording seed.
        n: Number of frames.
        step: Pixel step (see :func:`render`).

    Returns:
        The frames, in order.
    """
    scene = build_scene(name, seed)
    n = SPECS[name].frames_full if n is None else n
    return [render(scene, p, i, seed, step=step) for i, p in enumerate(poses(name, n, seed))]
