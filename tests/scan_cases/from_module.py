from open3d import geometry  # expect: open3d banned

pcd = geometry.PointCloud()  # expect: open3d banned
