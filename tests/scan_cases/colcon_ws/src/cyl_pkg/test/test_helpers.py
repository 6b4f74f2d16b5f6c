from cyl_pkg.helpers import cluster_points
import open3d
