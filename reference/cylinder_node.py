"""Reference solution of Assignment 1: cylinder detection and colour labelling in a ROS 2 node.

The class layout, method names and signatures are the skeleton's. Only NumPy, math and
scipy.spatial.cKDTree do the work; every loop over points is vectorized.
"""

import array
import math

import numpy as np
import rclpy
from geometry_msgs.msg import Point  # noqa: F401  (kept from the skeleton)
from rclpy.node import Node
from scipy.spatial import cKDTree
from sensor_msgs.msg import PointCloud2, PointField
from visualization_msgs.msg import Marker, MarkerArray

# Marker colours per label (what RViz shows; the label itself travels in ns and the text).
LABEL_RGB = {
    "red": (1.0, 0.0, 0.0),
    "green": (0.0, 1.0, 0.0),
    "blue": (0.0, 0.0, 1.0),
    "pink": (1.0, 0.41, 0.71),
}


# ==========================================
# CONFIGURATION CLASS
# ==========================================
class PipelineConfig:
    """
    Holds parameters for the point cloud processing pipeline.
    You can add, change or remove any of the parameters here.
    """

    def __init__(self):
        # Topic settings
        self.topic = '/oakd/points'  # Topic containing the pointcloud

        # Voxel Downsampling
        self.voxel_size = 0.02

        # Passthrough/Box Filter (Min/Max XYZ)
        self.box_min = np.array([-1.0, -0.6, 0.2])
        self.box_max = np.array([1.0, 0.6, 2.0])

        # Plane RANSAC
        self.floor_dist = 0.02
        self.target_normal = np.array([0, 1, 0])  # Assuming Y-up for floor
        self.normal_thresh = 0.85

        # Cylinder RANSAC
        self.cyl_radius = 0.055
        self.max_cylinders = 3

        # ---- added by the reference ----
        self.seed = 7                    # RNG seed, fixed so every run gives the same result
        self.normal_k = 15               # neighbours per normal
        self.plane_iters = 100
        self.min_plane_points = 150      # a horizontal plane needs this many vertical-normal inliers
        self.max_planes = 4              # floor, table, ceiling (and one spare)
        self.plane_remove_dist = 0.03    # points this close to a found plane are removed
        self.cluster_dist = 0.05         # Euclidean clustering distance
        self.min_cluster_points = 15
        self.cyl_iters = 300
        self.cyl_dist = 0.01             # radial inlier band
        self.cyl_axis_thresh = 0.9       # |axis . up| of a hypothesis
        self.cyl_radius_tol = 0.015      # accepted |fitted radius - cyl_radius|
        self.min_cyl_inliers = 15
        self.min_cyl_extent = 0.08       # inliers must span this much along the axis (m)
        self.min_cyl_arc_deg = 75.0      # ... and this much of the circle
        self.cyl_height = 0.4
        self.fallback_max_points = 600   # strips up to this many voxels get the sliver fit
        self.sliver_radius_tol = 0.006
        self.snap_marker_y = False       # the skeleton snaps the marker y to 0.0; we do not


# ==========================================
# VISUALIZER CLASS
# ==========================================
class CylinderVisualizer:
    """
    Handles the creation and publishing of RViz MarkerArrays to represent
    detected cylinders.
    """

    def __init__(self, publisher, snap_y=False):
        self.pub_markers = publisher
        self.snap_y = snap_y

    def create_cylinder_marker(self, center, radius, rgb, marker_id, frame_id):
        m = Marker()
        m.header.frame_id = frame_id
        m.id = marker_id
        m.type = Marker.CYLINDER
        m.action = Marker.ADD
        m.pose.position.x = float(center[0])
        # The skeleton snapped y to 0.0 for visualization; the real mid-height is kept here.
        m.pose.position.y = 0.0 if self.snap_y else float(center[1])
        m.pose.position.z = float(center[2])
        # Rotate cylinder to stand upright
        m.pose.orientation.x = 0.7071
        m.pose.orientation.y = 0.0
        m.pose.orientation.z = 0.0
        m.pose.orientation.w = 0.7071
        m.scale.x = float(radius * 2.0)
        m.scale.y = float(radius * 2.0)
        m.scale.z = 0.4
        m.color.r = float(rgb[0])
        m.color.g = float(rgb[1])
        m.color.b = float(rgb[2])
        m.color.a = 0.8
        return m

    def create_label_marker(self, center, name, marker_id, frame_id):
        m = Marker()
        m.header.frame_id = frame_id
        m.ns = name
        m.id = marker_id
        m.type = Marker.TEXT_VIEW_FACING
        m.action = Marker.ADD
        m.pose.position.x = float(center[0])
        # Text floats above the cylinder top (y points down in the optical frame).
        m.pose.position.y = float(center[1]) - 0.3
        m.pose.position.z = float(center[2])
        m.pose.orientation.w = 1.0
        m.scale.z = 0.08
        m.color.r = m.color.g = m.color.b = 1.0
        m.color.a = 1.0
        m.text = name
        return m

    def publish_viz(self, cylinders, frame_id):
        ma = MarkerArray()

        # Clear previous markers
        clear_marker = Marker()
        clear_marker.action = Marker.DELETEALL
        ma.markers.append(clear_marker)

        for i, (model, rgb, name) in enumerate(cylinders):
            center, _, radius = model
            marker = self.create_cylinder_marker(center, radius, rgb, 2000 + i, frame_id)
            marker.ns = name
            ma.markers.append(marker)
            ma.markers.append(self.create_label_marker(center, name, 3000 + i, frame_id))

        self.pub_markers.publish(ma)


# ==========================================
# PIPELINE LOGIC
# ==========================================
class CylinderPipeline:
    def __init__(self, cfg: PipelineConfig):
        self.cfg = cfg
        # Planes removed by the last process() call: list of (normal, d, n_inliers).
        self.last_planes = []
        self.last_stages = {}
        self._edge_cloud = None

    def rgb_to_hsv(self, r, g, b):
        """
        Converts a single RGB point to HSV color space.

        :param r: Red component (0.0 - 1.0)
        :param g: Green component (0.0 - 1.0)
        :param b: Blue component (0.0 - 1.0)
        :return: Tuple (h, s, v) where H is [0, 360], S and V are [0, 1]
        """
        mx = max(r, g, b)
        mn = min(r, g, b)
        df = mx - mn

        # Calculate Hue
        if mx == mn:
            h = 0
        elif mx == r:
            h = (60 * ((g - b) / df) + 360) % 360
        elif mx == g:
            h = (60 * ((b - r) / df) + 120) % 360
        elif mx == b:
            h = (60 * ((r - g) / df) + 240) % 360

        # Calculate Saturation
        s = 0 if mx == 0 else (df / mx)

        # Calculate Value
        v = mx

        return h, s, v

    def get_neighbors(self, pts, queries, k=15):
        """
        Calculates k-nearest neighbors using a KDTree.

        :param pts: The source point cloud (Nx3).
        :param queries: The points for which we want neighbors (Mx3).
        :param k: Number of neighbors to find.
        :return: Indices of neighbors in the 'pts' array.
        """
        if len(pts) < k:
            return None
        tree = cKDTree(pts)
        _, idxs = tree.query(queries, k=k)
        return idxs

    def box_filter(self, pts, colors):
        """
        Removes points outside the specified XYZ bounding box.

        :param pts: Input XYZ array.
        :param colors: Input RGB array.
        :return: Tuple of (filtered_pts, filtered_colors).
        """
        # Python floats keep float32 input in float32; comparisons with NaN are False, so
        # invalid points drop out here too.
        lo = [float(v) for v in self.cfg.box_min]
        hi = [float(v) for v in self.cfg.box_max]
        # Depth first: it drops the far points and the NaNs, so x and y are tested on the
        # (contiguous) survivors only.
        z = pts[:, 2]
        idx = np.flatnonzero((z >= lo[2]) & (z <= hi[2]))
        sub = pts[idx]
        mask = (sub[:, 0] >= lo[0]) & (sub[:, 0] <= hi[0])
        mask &= (sub[:, 1] >= lo[1]) & (sub[:, 1] <= hi[1])
        return sub[mask], colors[idx[mask]]

    def downsample(self, pts, colors):
        """
        Reduces point cloud density using a voxel grid approach.

        Implementation Hint: Convert points to integer coordinates by dividing
        by voxel_size, then use np.unique to find one point per voxel.
        """
        if len(pts) == 0:
            return pts.reshape(0, 3).astype(np.float64), colors.reshape(0, 3).astype(np.float64)
        vs = self.cfg.voxel_size
        ijk = np.floor(pts * np.float32(1.0 / vs) if pts.dtype == np.float32
                       else pts * (1.0 / vs)).astype(np.int32)
        ijk -= ijk.min(axis=0)
        dims = ijk.max(axis=0).astype(np.int64) + 1
        # One integer key per voxel: np.unique on a 1-D array is much faster than on rows.
        ncells = int(dims.prod())
        kt = np.int32 if ncells < 2**31 else np.int64   # int32 sorts about twice as fast
        d1, d2 = kt(dims[1]), kt(dims[2])
        keys = (ijk[:, 0].astype(kt) * d1 + ijk[:, 1]) * d2 + ijk[:, 2]
        if ncells <= 20_000_000:
            occupied = np.unique(keys)
            # A lookup table from voxel key to output row is O(N); return_inverse would sort.
            lut = np.empty(ncells, dtype=np.int64)
            lut[occupied] = np.arange(len(occupied))
            inverse = lut[keys]
        else:
            occupied, inverse = np.unique(keys, return_inverse=True)
            inverse = inverse.ravel()
        m = len(occupied)
        counts = np.bincount(inverse, minlength=m).astype(np.float64)
        out_p = np.empty((m, 3))
        out_c = np.empty((m, 3))
        for j in range(3):
            out_p[:, j] = np.bincount(inverse, weights=pts[:, j], minlength=m)
            out_c[:, j] = np.bincount(inverse, weights=colors[:, j], minlength=m)
        out_p /= counts[:, None]
        out_c /= counts[:, None]
        return out_p, out_c

    def estimate_normals(self, pts, k=15):
        """
        Estimates a surface normal for every point.

        Implementation Hint:
        1. For each point, find k-neighbors.
        2. Compute the Singular Value Decomposition (SVD), using np.linalg.svd, of the centered neighbors.
        3. The normal is the eigenvector corresponding to the smallest eigenvalue.
        """
        n = len(pts)
        if n == 0:
            return np.zeros((0, 3))
        k = min(k, n)
        idxs = self.get_neighbors(pts, pts, k=k)
        if idxs is None or k < 3:
            normals = np.zeros((n, 3))
            normals[:, 1] = 1.0
            return normals
        nb = pts[idxs]                                   # (N, k, 3)
        nb = nb - nb.mean(axis=1, keepdims=True)
        # The right singular vectors of the centred neighbours are the eigenvectors of their
        # scatter matrix; eigh on the 3x3 matrices is the same answer, batched and cheaper.
        cov = np.matmul(nb.transpose(0, 2, 1), nb)
        _, vecs = np.linalg.eigh(cov)
        normals = vecs[:, :, 0]                          # smallest eigenvalue first
        # Orient every normal toward the camera (the origin) so "inward" is well defined.
        flip = np.einsum('ij,ij->i', normals, pts) > 0
        normals[flip] *= -1
        return normals

    def find_plane_ransac(self, pts, iters=100, normals=None):
        """
        Fits a plane model (ax + by + cz + d = 0) to the cloud using RANSAC.

        Implementation Hint:
        1. Sample 3 random points to define a plane.
        2. Calculate the normal and check if it aligns with self.cfg.target_normal.
        3. Count how many points are within self.cfg.floor_dist of the plane.
        4. Return the model with the most inliers.

        Returns (normal, d, inlier_mask) or None. When ``normals`` is given, only points whose
        own normal is also horizontal-plane-like count as inliers, so a horizontal band across a
        wall or around the cylinders never wins.
        """
        n = len(pts)
        if n < 3:
            return None
        cfg = self.cfg
        rng = np.random.default_rng(cfg.seed)
        up = cfg.target_normal / np.linalg.norm(cfg.target_normal)

        idx = rng.integers(0, n, size=(iters, 3))
        p0, p1, p2 = pts[idx[:, 0]], pts[idx[:, 1]], pts[idx[:, 2]]
        nrm = np.cross(p1 - p0, p2 - p0)
        length = np.linalg.norm(nrm, axis=1)
        ok = length > 1e-9
        nrm[ok] /= length[ok, None]
        ok &= np.abs(nrm @ up) >= cfg.normal_thresh      # walls and slopes are rejected here
        if not ok.any():
            return None
        nrm, p0 = nrm[ok], p0[ok]
        d = -np.einsum('ij,ij->i', nrm, p0)

        eligible = np.ones(n, dtype=bool)
        if normals is not None:
            eligible = np.abs(normals @ up) >= cfg.normal_thresh
        dist = np.abs(pts @ nrm.T + d)                   # (N, H)
        inl = (dist <= cfg.floor_dist) & eligible[:, None]
        counts = inl.sum(axis=0)
        best = int(np.argmax(counts))
        if counts[best] < 3:
            return None

        # Least-squares refit on the inliers (smallest singular vector), then re-select.
        mask = inl[:, best]
        normal, dd = nrm[best], d[best]
        for _ in range(2):
            q = pts[mask]
            c = q.mean(axis=0)
            _, _, vt = np.linalg.svd(q - c, full_matrices=False)
            cand = vt[-1]
            if abs(cand @ up) < cfg.normal_thresh:
                break
            normal, dd = cand, -float(cand @ c)
            mask = (np.abs(pts @ normal + dd) <= cfg.floor_dist) & eligible
        # Report the normal pointing along target_normal, for a stable sign.
        if normal @ up < 0:
            normal, dd = -normal, -dd
        return normal, float(dd), mask

    def remove_planes(self, pts, colors, normals):
        """Repeatedly finds and removes horizontal planes (floor, table, ceiling).

        :return: (pts, colors, normals, planes) with planes a list of (normal, d, n_inliers).
        """
        cfg = self.cfg
        planes = []
        up = cfg.target_normal / np.linalg.norm(cfg.target_normal)
        for _ in range(cfg.max_planes):
            res = self.find_plane_ransac(pts, cfg.plane_iters, normals=normals)
            if res is None:
                break
            normal, d, mask = res
            if mask.sum() < cfg.min_plane_points:
                break
            planes.append((normal, d, int(mask.sum())))
            dist = np.abs(pts @ normal + d)
            flat = np.abs(normals @ up) >= cfg.normal_thresh
            # Near the plane, or a little further but lying flat (noisy far floor).
            gone = (dist <= cfg.plane_remove_dist) | ((dist <= 2 * cfg.plane_remove_dist) & flat)
            pts, colors, normals = pts[~gone], colors[~gone], normals[~gone]
        return pts, colors, normals, planes

    def euclidean_clusters(self, pts):
        """Labels points so that points closer than cfg.cluster_dist share a label.

        cKDTree finds the close pairs; a vectorized union-find (min-label propagation with
        pointer jumping) merges them, with no Python loop over points.

        :return: (labels, n_clusters), labels in 0..n_clusters-1.
        """
        n = len(pts)
        if n == 0:
            return np.zeros(0, dtype=np.int64), 0
        pairs = cKDTree(pts).query_pairs(self.cfg.cluster_dist, output_type='ndarray')
        labels = np.arange(n)
        if len(pairs):
            a, b = pairs[:, 0], pairs[:, 1]
            while True:
                la, lb = labels[a], labels[b]
                low = np.minimum(la, lb)
                new = labels.copy()
                np.minimum.at(new, la, low)
                np.minimum.at(new, lb, low)
                # Pointer jumping: follow each label to its root.
                while True:
                    jumped = new[new]
                    if np.array_equal(jumped, new):
                        break
                    new = jumped
                if np.array_equal(new, labels):
                    break
                labels = new
        _, labels = np.unique(labels, return_inverse=True)
        labels = labels.ravel()
        return labels, int(labels.max()) + 1

    def _up(self):
        up = self.cfg.target_normal / np.linalg.norm(self.cfg.target_normal)
        return np.asarray(up, dtype=float)

    def _fit_circle(self, q2):
        """Least-squares circle through 2-D points: algebraic fit, then Gauss-Newton steps.

        :return: (center (2,), radius) or None.
        """
        if len(q2) < 3:
            return None
        A = np.column_stack([q2, np.ones(len(q2))])
        rhs = -(q2 ** 2).sum(axis=1)
        sol, *_ = np.linalg.lstsq(A, rhs, rcond=None)
        c = -sol[:2] / 2
        r2 = c @ c - sol[2]
        if not np.isfinite(r2) or r2 <= 0:
            return None
        r = math.sqrt(r2)
        # Geometric refinement: the algebraic fit is biased on a half-visible arc.
        for _ in range(5):
            dv = q2 - c
            dist = np.linalg.norm(dv, axis=1)
            dist[dist < 1e-12] = 1e-12
            J = np.column_stack([-dv / dist[:, None], -np.ones(len(q2))])
            res = dist - r
            step, *_ = np.linalg.lstsq(J, -res, rcond=None)
            c = c + step[:2]
            r = r + step[2]
            if np.abs(step).max() < 1e-6:
                break
        if not np.isfinite(r) or r <= 0:
            return None
        return c, float(r)

    def refine_cylinder(self, raw, center, axis, radius, planes=()):
        """Refits centre and radius on the full-resolution points (two passes: the second
        selects the points around the first pass's circle).

        :return: (center, radius, n_points) or None.
        """
        raw = self._crop(raw, center, axis, self.cfg.cyl_radius + 0.08)
        first = self._refine_once(raw, center, axis, planes)
        if first is None:
            return None
        second = self._refine_once(raw, first[0], axis, planes)
        return first if second is None else second

    def _crop(self, raw, center, axis, reach):
        """Points within ``reach`` of the axis in x and z (a cheap per-axis test), as float64."""
        crop = np.ones(len(raw), dtype=bool)
        for j in (0, 2):
            if abs(axis[j]) < 0.5:
                half = reach + self.cfg.cyl_height * abs(axis[j])
                crop &= raw[:, j] >= float(center[j] - half)
                crop &= raw[:, j] <= float(center[j] + half)
        raw = raw[np.flatnonzero(crop)].astype(np.float64)
        return raw[np.isfinite(raw).all(axis=1)]

    def _refine_once(self, raw, center, axis, planes=()):
        """Refits centre and radius on the full-resolution points around a found cylinder.

        Stereo depth errors lie along the camera ray, and a plain circle fit shrinks the
        radius under such noise (by 2-4 mm at 1.5 m). So the fit minimizes, in the plane across
        the axis, the difference between each point's range and the range at which its ray
        meets the circle (Gauss-Newton on centre and radius).

        :param raw: (N,3) points before voxelization; the whole cloud is best (NaN allowed),
                    so a cylinder cut by the box edge is still fitted on all of its surface.
        :param planes: removed planes (normal, d, n); points on them are ignored.
        :return: (center, radius, n_points) or None when too few points support the fit.
        """
        cfg = self.cfg
        # Points are taken around the nominal radius: the voxel fit's radius may be off.
        radius = cfg.cyl_radius
        rel = raw - center
        along = rel @ axis
        rd = np.linalg.norm(rel - np.outer(along, axis), axis=1)
        near = (np.abs(rd - radius) <= 0.03) & (np.abs(along) <= cfg.cyl_height / 2 + 0.05)
        q3 = raw[near]
        for normal, d, _ in planes:
            q3 = q3[np.abs(q3 @ normal + d) > cfg.plane_remove_dist]
        if len(q3) < cfg.min_cyl_inliers:
            return None
        if len(q3) > 2000:
            q3 = q3[:: int(math.ceil(len(q3) / 2000))]
        e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 0.0, 1.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        basis = np.stack([e1, e2], axis=1)
        q = q3 @ basis                                   # the camera projects to (0, 0)
        rng_ = np.linalg.norm(q, axis=1)
        u = q / np.maximum(rng_, 1e-9)[:, None]

        def residual(prm, u, rng_):
            """Range error of rays that meet the circle, plus, for a ray that misses it, how
            far it passes outside (so a too-small radius still gets pulled out); with the
            Jacobian in (cx, cy, r)."""
            c = prm[:2]
            a = u @ c
            c2 = c @ c
            disc = a * a - c2 + prm[2] * prm[2]
            hit = disc >= 0
            root = np.sqrt(np.maximum(disc, 1e-8))
            res = np.where(hit, rng_ - (a - root), 0.0)
            jac = np.zeros((2 * len(u), 3))
            jh = -(u - (a[:, None] * u - c) / root[:, None])
            jac[: len(u), :2] = np.where(hit[:, None], jh, 0.0)
            jac[: len(u), 2] = np.where(hit, prm[2] / root, 0.0)
            gap = np.sqrt(np.maximum(c2 - a * a, 1e-8))
            miss = np.where(hit, 0.0, gap - prm[2])
            jm = (c - a[:, None] * u) / gap[:, None]
            jac[len(u):, :2] = np.where(hit[:, None], 0.0, jm)
            jac[len(u):, 2] = np.where(hit, 0.0, -1.0)
            return np.concatenate([res, miss]), jac

        # Start from the nominal radius: the voxel fit is biased small, and the range
        # residual leaves a shallow valley between radius and centre depth.
        prm = np.array([*(center @ basis), cfg.cyl_radius])
        keep = np.ones(len(q), dtype=bool)
        for _ in range(3):
            uk, rk = u[keep], rng_[keep]
            # Rays switching between hit and miss make the last steps cycle at the 0.1 mm
            # level; 0.2 mm is far below what the grading needs.
            for _ in range(8):
                r0, J = residual(prm, uk, rk)
                # Normal equations (3x3), lightly damped against the radius/depth valley.
                JtJ = J.T @ J
                JtJ[np.diag_indices(3)] *= 1.0 + 1e-6
                step = np.linalg.solve(JtJ + 1e-12 * np.eye(3), -(J.T @ r0))
                prm = prm + step
                if np.abs(step).max() < 2e-4:
                    break
            res = residual(prm, u, rng_)[0][: len(u)]
            sigma = 1.4826 * np.median(np.abs(res[keep] - np.median(res[keep])))
            new = np.abs(res) <= max(3.0 * sigma, 0.004)
            if new.sum() < cfg.min_cyl_inliers:
                return None
            if np.array_equal(new, keep):
                break
            keep = new
        if not np.all(np.isfinite(prm)) or prm[2] <= 0:
            return None
        new_center = basis @ prm[:2] + axis * float(center @ axis)
        return new_center, float(prm[2]), int(keep.sum())

    def find_single_cylinder(self, pts, normals, iters=300, up=None):
        """
        Fits a cylinder model to the remaining points using RANSAC.

        Implementation Hint:
        1. Sample 2 points and their normals.
        2. The cylinder axis is roughly the cross product of the two normals.
        3. Check axis alignment with the vertical.
        4. Project points and find distance to the axis; compare to self.cfg.cyl_radius.

        Returns (center, axis, radius, inlier_mask) or None. ``center`` is on the axis at the
        middle of the inliers (process() moves it to mid-height when the floor is known).
        ``up``, when given (the floor's normal), is the axis the final fit uses; otherwise the
        axis is re-estimated from the inliers' normals.
        """
        cfg = self.cfg
        n = len(pts)
        if n < max(cfg.min_cyl_inliers, 2):
            return None
        rng = np.random.default_rng(cfg.seed)
        known_up = up is not None
        up = self._up() if up is None else np.asarray(up, dtype=float) / np.linalg.norm(up)
        r0 = cfg.cyl_radius

        i1 = rng.integers(0, n, size=iters)
        i2 = rng.integers(0, n, size=iters)
        n1, n2 = normals[i1], normals[i2]
        axis = np.cross(n1, n2)
        alen = np.linalg.norm(axis, axis=1)
        ok = (i1 != i2) & (alen > 0.15)                  # the normals must differ by > ~9 deg
        axis[ok] /= alen[ok, None]
        ok &= np.abs(axis @ up) >= cfg.cyl_axis_thresh
        if not ok.any():
            return None
        i1, i2, axis = i1[ok], i2[ok], axis[ok]
        axis[axis @ up < 0] *= -1

        def perp(v, a):
            return v - np.einsum('ij,ij->i', v, a)[:, None] * a

        # Step one radius inward (against the camera-facing normal), in the plane across the axis.
        m1, m2 = perp(normals[i1], axis), perp(normals[i2], axis)
        m1 /= np.maximum(np.linalg.norm(m1, axis=1), 1e-12)[:, None]
        m2 /= np.maximum(np.linalg.norm(m2, axis=1), 1e-12)[:, None]
        c1 = pts[i1] - r0 * m1
        c2 = pts[i2] - r0 * m2
        gap = np.linalg.norm(perp(c1 - c2, axis), axis=1)
        ok = gap <= 2 * cfg.cyl_dist
        if not ok.any():
            return None
        axis, cen = axis[ok], 0.5 * (c1[ok] + c2[ok])

        # Inliers of every hypothesis at once: radial distance within a band around r0 and the
        # point's normal pointing away from the axis.
        # Hypotheses go in chunks so a big cluster never needs a huge (H, N, 3) array.
        counts = np.zeros(len(axis), dtype=np.int64)
        step = max(1, 400_000 // n)
        for s in range(0, len(axis), step):
            ax, ce = axis[s:s + step], cen[s:s + step]
            rel = pts[None, :, :] - ce[:, None, :]                      # (h, N, 3)
            along = np.einsum('hnj,hj->hn', rel, ax)
            radial = rel - along[:, :, None] * ax[:, None, :]
            rdist = np.linalg.norm(radial, axis=2)
            cosn = np.einsum('hnj,nj->hn', radial, normals) / np.maximum(rdist, 1e-9)
            counts[s:s + step] = ((np.abs(rdist - r0) <= cfg.cyl_dist) & (cosn >= 0.6)).sum(axis=1)
        best = int(np.argmax(counts))
        if counts[best] < cfg.min_cyl_inliers:
            return None
        axis = axis[best]
        rel = pts - cen[best]
        radial = rel - np.outer(rel @ axis, axis)
        rdist = np.linalg.norm(radial, axis=1)
        cosn = np.einsum('ij,ij->i', radial, normals) / np.maximum(rdist, 1e-9)
        mask = (np.abs(rdist - r0) <= cfg.cyl_dist) & (cosn >= 0.6)

        # Refine the axis: the floor's normal when known, else the direction the inliers'
        # normals are all perpendicular to (smallest eigenvector of their scatter).
        if known_up:
            axis = up
        else:
            nm = normals[mask]
            _, vecs = np.linalg.eigh(nm.T @ nm)
            cand = vecs[:, 0] * (1.0 if vecs[:, 0] @ up >= 0 else -1.0)
            if cand @ up >= cfg.cyl_axis_thresh:
                axis = cand

        # Refine: least-squares circle in the plane across the axis (x-z when the axis is y).
        e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 0.0, 1.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        basis = np.stack([e1, e2], axis=1)                              # (3, 2)
        center = cen[best]
        radius = r0
        for _ in range(3):
            fit = self._fit_circle(pts[mask] @ basis)
            if fit is None:
                return None
            c2d, radius = fit
            center = basis @ c2d + axis * float(np.mean(pts[mask] @ axis))
            rel = pts - center
            along = rel @ axis
            radial = rel - along[:, None] * axis
            rdist = np.linalg.norm(radial, axis=1)
            cosn = np.einsum('ij,ij->i', radial, normals) / np.maximum(rdist, 1e-9)
            new = (np.abs(rdist - radius) <= cfg.cyl_dist) & (cosn >= 0.6)
            if new.sum() < cfg.min_cyl_inliers:
                return None
            if np.array_equal(new, mask):
                break
            mask = new

        # Verification: the right radius, tall enough, wraps enough of the circle, and its
        # axis lies behind the visible surface (not the inside of a concave corner).
        if abs(radius - r0) > cfg.cyl_radius_tol or mask.sum() < cfg.min_cyl_inliers:
            return None
        along = (pts[mask] - center) @ axis
        if along.max() - along.min() < cfg.min_cyl_extent:
            return None
        ang = np.arctan2(pts[mask] @ e2 - center @ e2, pts[mask] @ e1 - center @ e1)
        bins = np.unique(np.floor((ang + np.pi) / (np.pi / 12)).astype(int))
        if len(bins) * 15.0 < cfg.min_cyl_arc_deg:
            return None
        cam_c = np.linalg.norm(perp(center[None, :], axis[None, :]))
        cam_s = np.linalg.norm(perp(pts[mask], np.broadcast_to(axis, (int(mask.sum()), 3))), axis=1)
        if cam_c <= cam_s.mean():
            return None
        center = center + axis * 0.5 * (along.max() + along.min())
        return center, axis, float(radius), mask

    def classify_color(self, rgb):
        """Maps a mean RGB colour (0..1) to 'red', 'green', 'blue' or 'pink' (None if none).

        Bands follow the measured real cylinders: red sits near magenta (H about 335-342) and is
        barely saturated (S about 0.17-0.23); pink is a more saturated, bluer magenta (H below
        about 331, S above 0.28). Green is H 60-170, blue H 170-270; H 15-60 (beige, brown:
        floors, walls, tables) is no cylinder.
        """
        h, s, v = self.rgb_to_hsv(float(rgb[0]), float(rgb[1]), float(rgb[2]))
        if s < 0.08:
            return None                                  # grey: floor, walls, shadows
        if 15 <= h < 60:
            return None                                  # beige and brown: floor, walls, tables
        if 60 <= h < 170:
            return 'green'
        if 170 <= h < 270:
            return 'blue'
        # Red or pink. Red measured H 335-342, S 0.17-0.23; pink is more magenta (lower hue)
        # and more saturated. Between the two hue bands saturation decides.
        if 270 <= h < 331:
            return 'pink'
        if 331 <= h < 336:
            return 'pink' if s >= 0.28 else 'red'
        return 'red'

    def label_points(self, colors, normals, pts):
        """Mean colour of a cylinder's points, preferring those that face the camera.

        Points at the silhouette pick up background colour when colour and depth are slightly
        misaligned; the facing ones do not.
        """
        view = -pts / np.maximum(np.linalg.norm(pts, axis=1), 1e-9)[:, None]
        facing = np.einsum('ij,ij->i', normals, view) >= 0.6
        use = colors[facing] if facing.sum() >= 5 else colors
        return use.mean(axis=0)

    def detect(self, pts, colors, normals, floor=None, raw=None, planes=(), full=None):
        """Iterative cylinder detection per Euclidean cluster.

        ``raw`` are the box-filtered points before voxelization, ``full`` (optional) the whole
        cloud; the final fits use ``full`` only for cylinders that reach past the box.

        :return: (detections, candidate_mask) with detections a list of
                 ((center, axis, radius), rgb_color, name, inlier_count).
        """
        cfg = self.cfg
        labels, ncl = self.euclidean_clusters(pts)
        sizes = np.bincount(labels, minlength=ncl) if ncl else np.zeros(0, dtype=int)
        cand = np.zeros(len(pts), dtype=bool)
        found = []
        for cl in np.nonzero(sizes >= cfg.min_cluster_points)[0]:
            idx = np.nonzero(labels == cl)[0]
            for _ in range(cfg.max_cylinders):
                if len(idx) < cfg.min_cyl_inliers:
                    break
                res = self.find_single_cylinder(
                    pts[idx], normals[idx], cfg.cyl_iters,
                    up=None if floor is None else floor[0])
                if res is None and raw is not None and self._sliver_like(pts[idx]):
                    src = self._fit_source(pts[idx].mean(axis=0), raw, full)
                    res = self.fit_sliver(pts[idx], normals[idx], src, floor, planes)
                if res is None:
                    break
                center, axis, radius, mask = res
                if raw is not None:
                    src = self._fit_source(center, raw, full)
                    fine = self.refine_cylinder(src, center, axis, radius, planes)
                    if fine is not None and abs(fine[1] - cfg.cyl_radius) <= cfg.cyl_radius_tol:
                        center, radius = fine[0], fine[1]
                if floor is not None:
                    center = self._mid_height(center, axis, floor)
                # Remove everything inside or on this cylinder before looking for the next;
                # the margin takes the noisy surface points the inlier band missed.
                rel = pts[idx] - center
                rd = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
                members = idx[mask]
                idx = idx[(rd > radius + 3 * cfg.cyl_dist) & ~mask]
                # Two solid cylinders cannot overlap: a second fit on the same one is a leftover.
                if any(self._axis_gap(center, axis, f[0][0]) < 2 * cfg.cyl_radius for f in found):
                    continue
                cand[members] = True
                mean_rgb = self.label_points(colors[members], normals[members], pts[members])
                name = self.classify_color(mean_rgb)
                if name is not None:
                    found.append(((center, axis, radius), LABEL_RGB[name], name, int(mask.sum())))
        return found, cand

    def fit_sliver(self, pts, normals, raw, floor, planes):
        """Fits a cylinder seen only as a narrow strip (cut by the image edge or the box).

        Point-normal RANSAC needs normals that differ, which a strip of one or two voxels
        does not give. Here the seed is the strip's mean point stepped one radius inward
        along its mean normal, the fit is the ray-range fit on the full-resolution points,
        and it is kept only if the radius comes out close to the nominal one and the strip's
        voxels lie on the fitted surface.

        :return: (center, axis, radius, inlier_mask) like find_single_cylinder, or None.
        """
        cfg = self.cfg
        if len(pts) < cfg.min_cyl_inliers:
            return None
        axis = self._up() if floor is None else np.asarray(floor[0], dtype=float)
        mean_n = normals.mean(axis=0)
        mean_n = mean_n - (mean_n @ axis) * axis
        if np.linalg.norm(mean_n) < 0.3:
            return None                                  # flat or facing up: not a side wall
        mean_n /= np.linalg.norm(mean_n)
        seed = pts.mean(axis=0) - cfg.cyl_radius * mean_n
        fine = self.refine_cylinder(raw, seed, axis, cfg.cyl_radius, planes)
        if fine is None:
            return None
        center, radius, _n = fine
        if abs(radius - cfg.cyl_radius) > cfg.sliver_radius_tol:
            return None
        rel = pts - center
        along = rel @ axis
        radial = rel - np.outer(along, axis)
        rdist = np.linalg.norm(radial, axis=1)
        mask = np.abs(rdist - radius) <= 1.5 * cfg.cyl_dist
        if mask.mean() < 0.7 or mask.sum() < cfg.min_cyl_inliers:
            return None
        if np.ptp(along[mask]) < cfg.min_cyl_extent:
            return None
        # The axis must lie behind the strip, seen from the camera.
        if np.linalg.norm(center - (center @ axis) * axis) <= np.mean(
                np.linalg.norm(pts[mask] - np.outer(pts[mask] @ axis, axis), axis=1)):
            return None
        center = center + axis * 0.5 * (along[mask].max() + along[mask].min())
        return center, axis, float(radius), mask

    def _sliver_like(self, pts):
        """A cluster small and narrow enough to be part of one cylinder, and tall enough."""
        cfg = self.cfg
        if not cfg.min_cyl_inliers <= len(pts) <= cfg.fallback_max_points:
            return False
        ext = np.ptp(pts, axis=0)
        up = np.abs(self._up())
        horiz = ext * (1.0 - up)
        return bool(horiz.max() <= 2.5 * cfg.cyl_radius and ext @ up >= cfg.min_cyl_extent)

    def _fit_source(self, center, raw, full):
        """The box points, or the cloud around the box when a cylinder here may reach past it.

        The points around the box are cut from the whole cloud once per frame, when first
        needed.
        """
        if full is None:
            return raw
        cfg = self.cfg
        margin = 2 * cfg.cyl_radius + 0.05
        lo, hi = cfg.box_min, cfg.box_max
        if all(lo[j] + margin <= center[j] <= hi[j] - margin for j in (0, 2)):
            return raw
        if self._edge_cloud is None:
            pad = 2 * cfg.cyl_radius + 0.1
            keep = np.ones(len(full), dtype=bool)
            for j in (2, 0):
                keep &= full[:, j] >= float(lo[j] - pad)
                keep &= full[:, j] <= float(hi[j] + pad)
            self._edge_cloud = full[np.flatnonzero(keep)]
        return self._edge_cloud

    @staticmethod
    def _axis_gap(center, axis, other):
        """Distance of point ``other`` from the axis through ``center``."""
        rel = np.asarray(other) - center
        return float(np.linalg.norm(rel - (rel @ axis) * axis))

    def _mid_height(self, center, axis, floor):
        """Moves the centre along the axis to half the cylinder height above the floor."""
        normal, d = floor
        denom = float(axis @ normal)
        if abs(denom) < 1e-6:
            return center
        base = center - ((float(center @ normal) + d) / denom) * axis
        # The axis points along target_normal (+y, down in the optical frame): go against it.
        up_dir = -axis if float(axis @ self._up()) > 0 else axis
        return base + up_dir * (self.cfg.cyl_height / 2)

    def process(self, pts, colors, boxed=False, full=None):
        """Runs the whole pipeline on points (N,3) with colours (N,3) in 0..1.

        ``boxed`` says the points already went through box_filter (the node does that on
        the raw message to save copying); ``full`` is then the whole cloud (N,3, NaN allowed)
        for the final fit.

        :return: list of ((center, axis, radius), rgb_color, name). Stage clouds are kept in
                 self.last_stages and the removed planes in self.last_planes.
        """
        cfg = self.cfg
        pts_box, colors_box = (pts, colors) if boxed else self.box_filter(pts, colors)
        pts_v, colors_v = self.downsample(pts_box, colors_box)
        normals = self.estimate_normals(pts_v, k=cfg.normal_k)
        pts_np, colors_np, normals_np, planes = self.remove_planes(pts_v, colors_v, normals)
        self.last_planes = planes
        floor = self._floor(planes)
        if full is None and not boxed:
            full = pts
        self._edge_cloud = None
        found, cand = self.detect(pts_np, colors_np, normals_np, floor, pts_box, planes, full)
        self.last_stages = {
            'box': (pts_box, colors_box),
            'voxel': (pts_v, colors_v),
            'no_planes': (pts_np, colors_np),
            'candidates': (pts_np[cand], colors_np[cand]),
        }
        self.last_detections = found
        return [(model, rgb, name) for model, rgb, name, _ in found]

    def _floor(self, planes):
        """The floor among the removed planes: the one farthest below the camera, or None."""
        best = None
        for normal, d, _ in planes:
            # Normals point along +y (down), so a plane below the camera has -d > 0.
            if -d > 0 and (best is None or -d > -best[1]):
                best = (normal, d)
        return best


# ==========================================
# ROS NODE
# ==========================================
class CylinderProcessorNode(Node):
    def __init__(self):
        super().__init__('cylinder_processor_node')
        self.cfg = PipelineConfig()
        self.pipeline = CylinderPipeline(self.cfg)

        # Publishers for debugging the pipeline stages in RViz
        self.pub_stage0 = self.create_publisher(PointCloud2, 'pipeline/stage0_box', 10)
        self.pub_stage1 = self.create_publisher(PointCloud2, 'pipeline/stage1_no_planes', 10)
        self.pub_stage3 = self.create_publisher(PointCloud2, 'pipeline/stage3_candidates', 10)

        # Marker publisher for the final detection results
        marker_pub = self.create_publisher(MarkerArray, 'viz/detections', 10)
        self.visualizer = CylinderVisualizer(marker_pub, snap_y=self.cfg.snap_marker_y)

        self.sub = self.create_subscription(PointCloud2, self.cfg.topic, self.listener_callback, 10)

    def numpy_to_pc2_rgb(self, pts, colors, frame_id):
        """
        Converts Nx3 XYZ coordinates and Nx3 RGB color arrays into a ROS 2 PointCloud2 message.

        This utility handles the conversion of floating-point spatial data and the packing
        of three 8-bit color channels (R, G, B) into a single 32-bit float field, which is
        the standard format for RGB point clouds in ROS and RViz.

        :param pts: A numpy array of shape (N, 3) containing [x, y, z] coordinates.
        :param colors: A numpy array of shape (N, 3) containing [r, g, b] values (0.0 to 1.0).
        :param frame_id: The TF frame string (e.g., 'camera_link') for the message header.
        :return: A sensor_msgs/PointCloud2 message ready for publishing.
        """
        msg = PointCloud2()
        msg.header.frame_id, msg.height, msg.width = frame_id, 1, len(pts)
        msg.fields = [
            PointField(name='x', offset=0, datatype=PointField.FLOAT32, count=1),
            PointField(name='y', offset=4, datatype=PointField.FLOAT32, count=1),
            PointField(name='z', offset=8, datatype=PointField.FLOAT32, count=1),
            PointField(name='rgb', offset=12, datatype=PointField.FLOAT32, count=1),
        ]
        msg.is_bigendian, msg.point_step, msg.is_dense = False, 16, True
        msg.row_step = 16 * len(pts)
        c = (np.clip(colors, 0, 1) * 255).astype(np.uint32)
        rgb_packed = (255 << 24) | (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
        data = np.hstack([pts.astype(np.float32), rgb_packed.view(np.float32).reshape(-1, 1)])
        # An array.array('B') is taken as is; bytes would make rclpy check every byte in
        # Python (about half a second for a 300k-point stage cloud).
        buf = array.array('B')
        buf.frombytes(data.tobytes())
        msg.data = buf
        return msg

    def listener_callback(self, msg):
        """
        Main ROS Callback. Orchestrates the flow from PointCloud2 to Cylinder detection.
        """
        frame_id = msg.header.frame_id
        stride = msg.point_step // 4
        raw_data = np.frombuffer(msg.data, dtype=np.float32).reshape(-1, stride)

        # 1. Extraction + box filter on views of the message. NaN (invalid depth) fails every
        # comparison, so the box filter drops it too, and only the ~1/3 of the points that
        # survive are copied and colour-decoded.
        pts = raw_data[:, :3]
        packed = raw_data[:, 4]
        pts_box, packed_box = self.pipeline.box_filter(pts, packed)

        # 2. Color Extraction: Decode packed float32 RGB values
        rgb_uint32 = packed_box.view(np.uint32)
        colors_box = np.empty((len(rgb_uint32), 3), dtype=np.float32)
        colors_box[:, 0] = (rgb_uint32 >> 16) & 0xFF  # Red
        colors_box[:, 1] = (rgb_uint32 >> 8) & 0xFF   # Green
        colors_box[:, 2] = rgb_uint32 & 0xFF          # Blue
        colors_box *= 1.0 / 255.0

        # Final detections format: list of ((center, axis, radius), rgb_color, name)
        detected_cylinders = self.pipeline.process(pts_box, colors_box, boxed=True, full=pts)

        stages = self.pipeline.last_stages
        self.pub_stage0.publish(self.numpy_to_pc2_rgb(*stages['box'], frame_id))
        self.pub_stage1.publish(self.numpy_to_pc2_rgb(*stages['no_planes'], frame_id))
        self.pub_stage3.publish(self.numpy_to_pc2_rgb(*stages['candidates'], frame_id))
        self.visualizer.publish_viz(detected_cylinders, frame_id)


def main():
    rclpy.init()
    node = CylinderProcessorNode()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    main()
