from scipy.cluster.vq import kmeans  # expect: scipy-cluster banned
from scipy.cluster import hierarchy  # expect: scipy-cluster banned
import scipy.spatial.distance  # expect: scipy-spatial banned
from scipy.spatial import distance_matrix, ConvexHull  # expect: scipy-spatial banned
