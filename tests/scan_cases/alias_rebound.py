import scipy.spatial

S = scipy.spatial
dm = S.distance_matrix([[0, 0]], [[1, 1]])  # expect: scipy-spatial banned
