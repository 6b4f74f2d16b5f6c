import scipy

tri = scipy.spatial.Delaunay([[0, 0], [1, 0], [0, 1]])  # expect: scipy-spatial banned
tree = scipy.spatial.cKDTree([[0, 0]])
rot = scipy.spatial.transform.Rotation.from_euler("x", 90, degrees=True)
