import numpy as np


def cluster(points):
    from sklearn.neighbors import NearestNeighbors  # expect: sklearn banned
    return NearestNeighbors(n_neighbors=5).fit(points)


try:
    import pcl  # expect: pcl banned
except ImportError:
    pcl = None

if True:
    import pclpy  # expect: pcl banned
