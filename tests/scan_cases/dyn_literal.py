import importlib

o3d = importlib.import_module("open3d")  # expect: open3d banned
pcd = o3d.geometry.PointCloud()  # expect: open3d banned
