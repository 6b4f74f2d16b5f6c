"""Time the reference node on full-resolution frames, and Open3D on the same points.

Usage: ``.venv/bin/python bench/reference.py [--names rgbd_bag_0 ...] [--frames N] [--repeat R]``

For every frame of the full-resolution (1280x720) synthetic recordings (``ensure_full``), the
reference node's ``listener_callback`` runs on a stand-in ``PointCloud2`` holding the message
bytes: decode (the skeleton's frombuffer), box filter, voxel grid, normals, plane removal,
clustering, cylinder fits, colour labels, and every stage cloud and marker published. The
per-frame time is the best of ``--repeat`` runs; the median over frames is reported against
the 150 ms budget, with the CPU time of the same runs (on a shared machine the wall time
includes waiting for a core).

In the same run, Open3D (``pip install open3d``; a bench-only dependency, never used at run
time) does ``segment_plane`` + ``cluster_dbscan`` on the reference's own box-filtered,
voxelized points, and the reference's equivalent stages (plane removal + clustering, normals
excluded) are timed on the same points, so both ratios can be printed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from grader.recordings.generate import ensure_full
from grader.recordings.reader import read_clouds
from grader.recordings.scenes import SPECS
from grader.recordings.truthmake import reference_file, stand_in_dir

BUDGET_MS = 150.0


def _best(fn, repeat: int, cpu: list[float] | None = None) -> float:
    """Best wall time of ``repeat`` runs in ms; appends the CPU time of that run to ``cpu``."""
    best, best_cpu = float("inf"), 0.0
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        if dt < best:
            best, best_cpu = dt, dc
    if cpu is not None:
        cpu.append(best_cpu * 1000.0)
    return best * 1000.0


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print per-recording and overall figures.

    Returns:
        0 when the median is within the budget, 1 otherwise.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--names", nargs="*", default=list(SPECS))
    ap.add_argument("--frames", type=int, default=0, help="frames per recording (0: all)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    # This process is the bench only: the stand-in may stay on sys.path.
    sys.path.insert(0, str(stand_in_dir()))
    import importlib.util

    spec = importlib.util.spec_from_file_location("cylinder_node", reference_file())
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    import rclpy
    from rclpy import _harness
    from sensor_msgs.msg import PointCloud2, PointField

    try:
        import open3d as o3d
    except ImportError:
        o3d = None
        print("open3d is not installed: no comparison (pip install open3d)", file=sys.stderr)

    rclpy.init()
    node = mod.CylinderProcessorNode()
    cfg = node.cfg
    all_ms: list[float] = []
    all_cpu: list[float] = []
    ref_stage: list[float] = []
    o3d_stage: list[float] = []
    for name in args.names:
        path = ensure_full(name)
        per: list[float] = []
        for msg in read_clouds(path):
            if args.frames and msg.index >= args.frames:
                break
            m = PointCloud2()
            m.header.frame_id = msg.frame_id
            m.height, m.width = msg.height, msg.width
            m.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype,
                                   count=f.count) for f in msg.fields]
            m.is_bigendian, m.point_step, m.row_step = False, msg.point_step, msg.row_step
            m.data = msg.data.tobytes()
            m.is_dense = False

            def callback(m=m) -> None:
                node.listener_callback(m)
                _harness.drain()

            per.append(_best(callback, args.repeat, all_cpu))

            pts_v, colors_v = node.pipeline.last_stages["voxel"]
            normals = node.pipeline.estimate_normals(pts_v, k=cfg.normal_k)

            def ours(pts_v=pts_v, colors_v=colors_v, normals=normals) -> None:
                p, _c, _n, _pl = node.pipeline.remove_planes(pts_v, colors_v, normals)
                node.pipeline.euclidean_clusters(p)

            ref_stage.append(_best(ours, args.repeat))
            if o3d is not None:
                def theirs(pts_v=pts_v) -> None:
                    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts_v))
                    _model, inl = pc.segment_plane(cfg.floor_dist, 3, cfg.plane_iters)
                    rest = pc.select_by_index(inl, invert=True)
                    np.asarray(rest.cluster_dbscan(cfg.cluster_dist, 3))

                o3d_stage.append(_best(theirs, args.repeat))
        all_ms += per
        print(f"{name}: {len(per)} frames 1280x720, median {statistics.median(per):.0f} ms, "
              f"max {max(per):.0f} ms")
    med = statistics.median(all_ms)
    print(f"reference node, decode to markers: median {med:.0f} ms/frame over {len(all_ms)} "
          f"frames (budget {BUDGET_MS:.0f} ms): {'OK' if med <= BUDGET_MS else 'OVER'}; CPU "
          f"time median {statistics.median(all_cpu):.0f} ms (the machine is shared: wall time "
          f"includes waiting for a core)")
    if o3d_stage:
        o_med, r_med = statistics.median(o3d_stage), statistics.median(ref_stage)
        print(f"open3d {o3d.__version__} segment_plane + cluster_dbscan on the voxelized points: "
              f"median {o_med:.1f} ms; reference plane removal + clustering on the same "
              f"points: {r_med:.1f} ms (ratio {r_med / o_med:.2f}); whole reference frame / "
              f"open3d stages: {med / o_med:.1f}")
    return 0 if med <= BUDGET_MS else 1


if __name__ == "__main__":
    sys.exit(main())
