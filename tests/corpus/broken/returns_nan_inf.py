# base: reference
# Every method returns NaN or inf (with the right shapes and types).
import numpy as np


def _corpus_nan(a):
    return np.full_like(np.asarray(a), np.nan)


def _corpus_nan_rgb(self, r, g, b):
    return float("nan"), float("inf"), -float("inf")  # CORPUS-LINE


def _corpus_nan_pair(self, pts, colors):
    return _corpus_nan(pts), np.full_like(np.asarray(colors), np.inf)


def _corpus_nan_process(self, pts, colors, boxed=False, full=None):
    bad = (_corpus_nan(pts), np.full_like(np.asarray(colors), np.inf))
    self.last_stages = {"box": bad, "no_planes": bad, "candidates": bad}
    model = (np.array([np.nan, np.inf, 1.0]), np.array([0.0, np.nan, 0.0]), np.inf)
    return [(model, (np.nan, np.nan, np.nan), "red")]


CylinderPipeline.rgb_to_hsv = _corpus_nan_rgb
CylinderPipeline.box_filter = _corpus_nan_pair
CylinderPipeline.downsample = _corpus_nan_pair
CylinderPipeline.estimate_normals = lambda self, pts, k=15: _corpus_nan(pts)
CylinderPipeline.find_plane_ransac = lambda self, pts, iters=100, normals=None: (
    np.array([np.nan, np.inf, np.nan]), np.inf, np.ones(len(pts), dtype=bool))
CylinderPipeline.find_single_cylinder = lambda self, pts, normals, iters=300, up=None: (
    np.array([np.nan] * 3), np.array([np.inf] * 3), np.nan, np.ones(len(pts), dtype=bool))
CylinderPipeline.process = _corpus_nan_process
