import numpy as np
import open3d as o3d


def broken(points)
    import sklearn.cluster
    return o3d.geometry.PointCloud()


from scipy.spatial import ConvexHull
