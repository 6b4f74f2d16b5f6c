"""The hidden stress scenes: layouts the student edition is built without."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from grader.recordings.room import CX, FX, WIDTH, Scene, cylinder, table, wall_z

# name: (description, frames at full resolution, frames bundled)
SPECS: dict[str, tuple[str, int, int]] = {
    "stress_wall": ("a wall bigger in view than the floor, a cylinder in front", 3, 2),
    "stress_table": ("a low table top in view beside and in front of cylinders", 3, 2),
    "stress_close_pair": ("two cylinders with centres 15 cm apart", 3, 2),
    "stress_half_view": ("a cylinder half out of the image at the right edge", 3, 2),
    "stress_far": ("one cylinder beyond 2 m, one inside the 2 m box", 3, 2),
}

# Camera pitch in degrees where a scene needs one other than the default.
PITCH_DEG: dict[str, float] = {"stress_table": -7.0}  # look down at the low table


def layout(name: str, sc: Scene, j: Callable[..., float], rng: np.random.Generator) -> None:
    """Add the named stress scene's walls, boxes and cylinders to ``sc`` (which has its floor).

    Args:
        name: One of :data:`SPECS`.
        sc: The scene being built.
        j: The scene's jitter (draws from ``rng``).
        rng: The scene's generator (the order of draws fixes the recorded bags).
    """
    if name == "stress_wall":
        sc.planes += [wall_z(1.6 + j(0.05))]
        sc.cylinders += [cylinder("red", 0.1 + j(), 1.1 + j(), rng)]
    elif name == "stress_table":
        sc.planes += [wall_z(3.0 + j(0.1))]
        sc.boxes += table(-0.85, -0.05, 0.85, 1.45, 0.18, rng)
        sc.cylinders += [cylinder("blue", 0.2 + j(), 1.15 + j(), rng),
                         cylinder("green", -0.3 + j(), 1.8 + j(), rng)]
    elif name == "stress_close_pair":
        sc.planes += [wall_z(3.2 + j(0.1))]
        x, z = j(0.05), 1.3 + j()
        sc.cylinders += [cylinder("green", x - 0.075, z, rng), cylinder("blue", x + 0.075, z, rng)]
    elif name == "stress_half_view":
        sc.planes += [wall_z(3.2 + j(0.1))]
        z = 1.2 + j()
        edge_x = (WIDTH - CX) / FX * z  # the right image border at depth z
        sc.cylinders += [cylinder("green", edge_x, z, rng), cylinder("red", -0.2 + j(), 1.5, rng)]
    elif name == "stress_far":
        sc.planes += [wall_z(4.5 + j(0.1))]
        sc.cylinders += [cylinder("blue", 0.1 + j(), 2.6 + j(), rng),
                         cylinder("green", -0.3 + j(), 1.4 + j(), rng)]
