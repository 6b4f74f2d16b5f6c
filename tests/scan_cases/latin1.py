# Commentaire écrit en Latin-1: café
import open3d
from scipy.spatial import cKDTree
name = "été"
