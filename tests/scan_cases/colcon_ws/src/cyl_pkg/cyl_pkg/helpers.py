import numpy as np
from scipy.spatial import distance

from .geometry import fit_plane


def cluster_points(pts):
    return distance.cdist(pts, pts) < 0.1, fit_plane(pts)
