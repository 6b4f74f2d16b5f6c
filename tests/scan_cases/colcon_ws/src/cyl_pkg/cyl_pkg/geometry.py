import numpy as np


def fit_plane(pts):
    return np.linalg.svd(pts - pts.mean(axis=0))[2][-1]
