# Student-like: plain import of a banned library.
import numpy as np
import open3d  # expect: open3d banned

cloud = open3d.geometry.PointCloud()  # expect: open3d banned
