import numpy as np
import scipy.spatial as sp

pts = np.random.rand(10, 3)
tree = sp.cKDTree(pts)
hull = sp.ConvexHull(pts)  # expect: scipy-spatial banned
