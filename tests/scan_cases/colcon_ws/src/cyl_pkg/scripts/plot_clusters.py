from sklearn.cluster import DBSCAN
import open3d as o3d

o3d.visualization.draw_geometries([])
