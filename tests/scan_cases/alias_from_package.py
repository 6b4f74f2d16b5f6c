from scipy import spatial

d = spatial.distance.cdist([[0, 0]], [[1, 1]])  # expect: scipy-spatial banned
tree = spatial.cKDTree([[0, 0]])
