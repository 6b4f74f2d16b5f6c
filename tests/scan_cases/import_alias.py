import open3d as o3d  # expect: open3d banned


def voxel(points, size):
    pcd = o3d.geometry.PointCloud()  # expect: open3d banned
    return pcd.voxel_down_sample(size)
