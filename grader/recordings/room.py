"""The room synthetic scenes are built of: the camera, surface colours, primitives, builders."""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field

import numpy as np

# The camera is 0.30 m above the floor; the world frame is the optical frame of the camera at
# its nominal pose (x right, y down, z forward), so the floor is the plane y = +0.30.
CAMERA_HEIGHT = 0.30
FLOOR_Y = CAMERA_HEIGHT
RADIUS = 0.055
HEIGHT = 0.40
WIDTH, HEIGHT_PX = 1280, 720
FX = FY = 930.0  # about a 69 degree horizontal field of view, the OAK-D RGB camera at 720p
CX, CY = 640.0, 360.0

# Shading: multiplicative only, so hue and saturation survive and only V changes.
LIGHT = np.array([-0.35, -0.8, -0.5]) / np.linalg.norm([-0.35, -0.8, -0.5])
AMBIENT, DIFFUSE = 0.8, 0.25

# Mean HSV bands of the cylinders (H degrees, S, V). Red, green and blue are the measured
# ranges of the real bags. Pink is ours: the real red is a washed-out magenta-ish red
# (H 335-342), so a pink that is "close but distinct" sits just below it in hue (more
# magenta), is more saturated and brighter: H 318-328, S 0.32-0.42, V 0.78-0.90. Its band
# is 7 degrees and 0.09 of saturation away from red's, so mean HSV separates them while a
# loose "hue above 300 is red" rule does not.
HSV_BANDS: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "red": ((335.0, 342.0), (0.17, 0.23), (0.65, 0.82)),
    "green": ((91.0, 100.0), (0.17, 0.25), (0.53, 0.63)),
    "blue": ((210.0, 221.0), (0.48, 0.70), (0.39, 0.44)),
    "pink": ((318.0, 328.0), (0.32, 0.42), (0.78, 0.90)),
}

# Albedos of the room, as HSV (H degrees).
FLOOR_HSV = (32.0, 0.10, 0.70)
WALL_HSV = (40.0, 0.08, 0.86)
CEILING_HSV = (0.0, 0.0, 0.92)
TABLE_HSV = (28.0, 0.35, 0.55)


def _hsv_rgb(h: float, s: float, v: float) -> np.ndarray:
    return np.array(colorsys.hsv_to_rgb((h % 360.0) / 360.0, s, v))


@dataclass
class PlanePrim:
    """A plane n·p + d = 0 in the world frame, optionally bounded to a rectangle."""

    kind: str  # truth kind: floor, ceiling, wall, table
    normal: tuple[float, float, float]
    d: float
    albedo: np.ndarray
    center: tuple[float, float, float] | None = None
    e1: tuple[float, float, float] | None = None
    e2: tuple[float, float, float] | None = None
    half: tuple[float, float] | None = None


@dataclass
class BoxPrim:
    """An axis-aligned box (lo, hi corners in world); its top face is the ``top_kind`` plane."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    albedo: np.ndarray
    top_kind: str | None = None


@dataclass
class CylinderPrim:
    """A vertical cylinder standing on the floor at world (x, z)."""

    color: str
    x: float
    z: float
    albedo: np.ndarray
    radius: float = RADIUS
    height: float = HEIGHT


@dataclass
class Scene:
    """Primitives in the world frame (the nominal camera's optical frame)."""

    name: str
    planes: list[PlanePrim] = field(default_factory=list)
    boxes: list[BoxPrim] = field(default_factory=list)
    cylinders: list[CylinderPrim] = field(default_factory=list)

    def surfaces(self) -> list[tuple[str, int]]:
        """List the surface ids: ``(kind, primitive index)``; kind "plane", "box_top",
        "box_side" or "cylinder"."""
        out: list[tuple[str, int]] = [("plane", i) for i in range(len(self.planes))]
        for i in range(len(self.boxes)):
            out += [("box_top", i), ("box_side", i)]
        out += [("cylinder", i) for i in range(len(self.cylinders))]
        return out


def floor_plane() -> PlanePrim:
    return PlanePrim("floor", (0.0, -1.0, 0.0), FLOOR_Y, _hsv_rgb(*FLOOR_HSV))


def ceiling_plane(height: float) -> PlanePrim:
    # height above the floor
    return PlanePrim("ceiling", (0.0, 1.0, 0.0), height - FLOOR_Y, _hsv_rgb(*CEILING_HSV))


def wall_z(z: float, x0: float = -20.0, x1: float = 20.0, top: float = 2.5) -> PlanePrim:
    """A wall facing the camera at world depth z, spanning x0..x1, from the floor to ``top``."""
    return PlanePrim(
        "wall", (0.0, 0.0, -1.0), z, _hsv_rgb(*WALL_HSV),
        center=((x0 + x1) / 2, FLOOR_Y - top / 2, z), e1=(1.0, 0.0, 0.0), e2=(0.0, 1.0, 0.0),
        half=((x1 - x0) / 2, top / 2),
    )


def wall_x(x: float, z0: float = -20.0, z1: float = 20.0, top: float = 2.5) -> PlanePrim:
    """A side wall at world x, spanning z0..z1."""
    h, s, v = WALL_HSV
    return PlanePrim(
        "wall", (1.0, 0.0, 0.0), -x, _hsv_rgb(h + 8.0, s, v * 0.95),
        center=(x, FLOOR_Y - top / 2, (z0 + z1) / 2), e1=(0.0, 0.0, 1.0), e2=(0.0, 1.0, 0.0),
        half=((z1 - z0) / 2, top / 2),
    )


def table(x0: float, x1: float, z0: float, z1: float, top: float, rng: np.random.Generator,
           thickness: float = 0.03, leg: float = 0.03) -> list[BoxPrim]:
    alb = _hsv_rgb(TABLE_HSV[0] + rng.uniform(-3, 3), TABLE_HSV[1], TABLE_HSV[2])
    y_top = FLOOR_Y - top
    boxes = [BoxPrim((x0, y_top, z0), (x1, y_top + thickness, z1), alb, top_kind="table")]
    legs = alb * 0.6
    for lx in (x0 + 0.02, x1 - 0.02 - leg):
        for lz in (z0 + 0.02, z1 - 0.02 - leg):
            boxes.append(BoxPrim((lx, y_top + thickness, lz), (lx + leg, FLOOR_Y, lz + leg), legs))
    return boxes


def mean_shade(x: float, z: float, cam: tuple[float, float] = (0.0, 0.0)) -> float:
    """Mean Lambert shade of the side of a cylinder at (x, z) seen from ``cam`` (x, z).

    Points of the visible half are uniform in image column, that is in sin of the angle from
    the line of sight, which is how they weigh in a mean over the cloud.
    """
    view = np.array([cam[0] - x, cam[1] - z])
    base = math.atan2(view[1], view[0])
    t = np.linspace(-0.999, 0.999, 401)
    ang = base + np.arcsin(t)
    lam = np.maximum(0.0, LIGHT[0] * np.cos(ang) + LIGHT[2] * np.sin(ang))
    return float(np.mean(AMBIENT + DIFFUSE * lam))


# Where in each band (fractions of H, S and V width) a cylinder's albedo is drawn. The colour
# misalignment gives ~5 % of a cylinder's points the colour of the floor or wall (hue ~35,
# bright, unsaturated), which pulls red's mean hue up toward 360, green's down and blue's V
# up, and a moving camera sees other sides lit differently; the windows are set so the mean
# lands inside the band anyway (checked over seeds 1-7 and both ends of every recording).
_DRAW: dict[str, tuple[tuple[float, float], ...]] = {
    "red": ((0.05, 0.3), (0.35, 0.65), (0.3, 0.6)),
    "green": ((0.45, 0.75), (0.3, 0.6), (0.3, 0.55)),
    "blue": ((0.3, 0.6), (0.6, 0.85), (0.1, 0.4)),
    "pink": ((0.3, 0.6), (0.3, 0.6), (0.3, 0.6)),
}


def cylinder(color: str, x: float, z: float, rng: np.random.Generator,
             cam: tuple[float, float] = (0.0, 0.0)) -> CylinderPrim:
    """A cylinder whose mean shaded HSV (seen from ``cam``) falls inside its band.

    The albedo is drawn from a window of the band (:data:`_DRAW`); V is divided by the mean
    shade so the mean V of its points lands at the drawn value.
    """
    bands = HSV_BANDS[color]
    h, s, v = (
        a + (b - a) * rng.uniform(lo, hi) for (a, b), (lo, hi) in zip(bands, _DRAW[color])
    )
    v = min(1.0, v / mean_shade(x, z, cam))
    return CylinderPrim(color, x, z, _hsv_rgb(h, s, v))
