# fmt: off
# ruff: noqa
"""Module-level helpers and a pipeline class with every return style."""

import numpy as np


class PipelineConfig:
    def __init__(self):
        self.floor_dist = 0.02
        self.box_min = np.array([-1.0, -0.6, 0.2])


class Plane:
    def __init__(self, normal, d):
        self.normal = normal
        self.d = d

    def __repr__(self):
        return f"Plane({self.d})"


class CylinderPipeline:
    def __init__(self, cfg):
        self.cfg = cfg

    def box_filter(self, pts, colors):
        m = pts[:, 2] > 0.5
        return pts[m], colors[m]

    def downsample(self, pts):
        return pts[::2]

    def find_plane_ransac(self, pts, iters=100):
        return None

    def stats(self, pts):
        return {"n": len(pts), "mean": pts.mean(axis=0), "ok": np.bool_(True), 3: "three"}

    def fit(self, pts):
        return Plane(np.array([0.0, 1.0, 0.0]), np.float32(0.5))

    def broken(self, pts):
        return pts[10**9]

    def noisy(self, n):
        return np.random.default_rng().random(n), np.random.random(n)


def rgb_to_hsv(r, g, b):
    return 120.0, 1.0, 1.0
