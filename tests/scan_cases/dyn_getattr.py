import cv2
import scipy.spatial as sp
import numpy as np

km = getattr(cv2, "kmeans")  # expect: opencv banned
hull = getattr(sp, "Convex" + "Hull")  # expect: scipy-spatial banned
tree = getattr(sp, "cKDTree")
fn = getattr(cv2, np.random.choice(["a", "b"]))  # expect: dynamic-getattr review
norm = getattr(np.linalg, "norm")
