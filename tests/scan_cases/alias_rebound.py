import scipy.spatial

S = scipy.spatial
dm = S.distance_matrix([[0, 0]], [[1, 1]])  # expect: scipy-spatial banned
top = __import__("scipy.spatial")  # expect: dynamic-import review
tree = top.spatial.cKDTree([[0, 0]])
hull = top.spatial.ConvexHull([[0, 0]])  # expect: scipy-spatial banned
