import numpy as np
import pyransac3d as pyrsc  # expect: ransac-library banned
from skimage.measure import ransac  # expect: ransac-library banned
import skimage.measure as measure
from skimage.measure import LineModelND

plane = pyrsc.Plane()  # expect: ransac-library banned
model, inliers = measure.ransac(np.zeros((5, 3)), LineModelND, 2, 0.1)  # expect: ransac-library banned
