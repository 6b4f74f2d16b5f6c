import open3d
