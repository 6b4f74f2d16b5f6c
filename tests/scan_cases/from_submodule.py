from open3d.geometry import PointCloud  # expect: open3d banned

pcd = PointCloud()
