"""The ROS 2 stand-in (grader/sandbox/ros), always exercised in a child interpreter.

Each test runs a snippet with the stand-in first on ``sys.path`` in a fresh ``python -I``
process, so its top-level ``rclpy``/``sensor_msgs`` never shadow anything in this process.
A snippet fails the test by raising; what it prints on its last line is parsed as JSON.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from grader.recordings.cloud import encode_cloud

ROOT = Path(__file__).resolve().parents[1]
ROS = ROOT / "grader" / "sandbox" / "ros"
DATA = ROOT / "fixtures" / "submissions" / "skeleton"  # the skeleton, as a student gets it

PRELUDE = f"""
import sys
sys.path.insert(0, {str(ROS)!r})
sys.path.insert(1, {str(DATA)!r})
import json
"""


def run(code: str, *, extra_env: dict[str, str] | None = None) -> object:
    """Run ``code`` in a child; return the JSON its last stdout line holds (or None)."""
    proc = subprocess.run(
        [sys.executable, "-I", "-c", PRELUDE + textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=str(ROOT),
    )
    assert proc.returncode == 0, f"child failed:\n{proc.stderr}"
    lines = proc.stdout.strip().splitlines()
    return json.loads(lines[-1]) if lines else None


def test_stand_in_is_not_on_the_test_process_path() -> None:
    assert "rclpy" not in sys.modules
    assert not any(Path(p).resolve() == ROS for p in sys.path if p)


def test_generated_modules_are_current() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "grader.sandbox.ros_gen", "--check"],
        capture_output=True,
        text=True,
        cwd=str(ROOT),
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr


def test_every_used_message_type_constructs_with_defaults_and_kwargs() -> None:
    out = run(
        """
        from builtin_interfaces.msg import Duration, Time
        from geometry_msgs.msg import (Point, Pose, PoseStamped, Quaternion, Transform,
                                       TransformStamped, Vector3)
        from rcl_interfaces.msg import ParameterDescriptor
        from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2, PointField
        from std_msgs.msg import ColorRGBA, Float32, Header, String
        from visualization_msgs.msg import Marker, MarkerArray
        classes = [Duration, Time, Point, Pose, PoseStamped, Quaternion, Transform,
                   TransformStamped, Vector3, ParameterDescriptor, CameraInfo, CompressedImage,
                   Image, PointCloud2, PointField, ColorRGBA, Float32, Header, String, Marker,
                   MarkerArray]
        for c in classes:
            a, b = c(), c()
            assert a == b and a is not b, c
            assert repr(a).startswith(c._TYPE_NAME.replace('/msg/', '.msg.').replace('/', '.'))
            assert set(c.get_fields_and_field_types()) == {s[1:] for s in c.__slots__}
        kw = dict(
            p=Point(x=1.0, y=2.0, z=3.0),
            h=Header(frame_id='f', stamp=Time(sec=1, nanosec=2)),
            c=ColorRGBA(r=1.0, g=0.5, b=0.0, a=0.8),
            s=String(data='hi'), f=Float32(data=1.5),
            pf=PointField(name='x', offset=0, datatype=PointField.FLOAT32, count=1),
            d=ParameterDescriptor(description='voxel size', read_only=True),
            ci=CameraInfo(k=[1.0] * 9, width=4, distortion_model='plumb_bob'),
        )
        res = {k: repr(v) for k, v in kw.items()}
        # nested defaults are fresh per instance; mutation like rclpy
        m1, m2 = Marker(), Marker()
        m1.pose.position.x = 1.0
        m1.points.append(Point(x=1.0))
        assert m2.pose.position.x == 0.0 and m2.points == [] and m1 != m2
        ma = MarkerArray(); ma.markers.append(m1)
        assert MarkerArray().markers == []
        # constants
        consts = dict(CYLINDER=Marker.CYLINDER, ADD=Marker.ADD, DELETE=Marker.DELETE,
                      DELETEALL=Marker.DELETEALL, TEXT=Marker.TEXT_VIEW_FACING,
                      FLOAT32=PointField.FLOAT32, UINT8=PointField.UINT8, ptype=type(PointField.FLOAT32).__name__)
        print(json.dumps(dict(res=res, consts=consts, q=repr(Quaternion()), k=ci_k(kw))))
    """.replace("ci_k(kw)", "kw['ci'].k.tolist()")
    )
    assert out["consts"] == dict(
        CYLINDER=3, ADD=0, DELETE=2, DELETEALL=3, TEXT=9, FLOAT32=7, UINT8=2, ptype="int"
    )
    assert out["q"] == "geometry_msgs.msg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)"
    assert out["res"]["pf"] == "sensor_msgs.msg.PointField(name='x', offset=0, datatype=7, count=1)"
    assert out["k"] == [1.0] * 9


def test_field_type_checks_match_rclpy() -> None:
    out = run("""
        import numpy as np
        from geometry_msgs.msg import Point
        from visualization_msgs.msg import Marker, MarkerArray
        errs = {}
        def err(name, fn):
            try:
                fn()
                errs[name] = None
            except (AssertionError, AttributeError, TypeError) as e:
                errs[name] = type(e).__name__ + ': ' + str(e)
        m = Marker()
        err('int_in_float', lambda: setattr(m.pose.position, 'x', 1))
        err('f32_in_float', lambda: setattr(m.pose.position, 'x', np.float32(1)))
        err('f64_in_float', lambda: setattr(m.pose.position, 'x', np.float64(1)))
        err('float_in_int', lambda: setattr(m, 'id', 1.0))
        err('int_out_of_range', lambda: setattr(m, 'id', 2**31))
        err('unknown_attr', lambda: setattr(m, 'colour', 1))
        err('bad_kwarg', lambda: Point(w=1.0))
        err('positional', lambda: Point(1.0, 2.0, 3.0))
        err('wrong_submsg', lambda: setattr(m, 'pose', Point()))
        err('list_of_wrong', lambda: setattr(MarkerArray(), 'markers', [Point()]))
        err('tuple_of_markers', lambda: setattr(MarkerArray(), 'markers', (Marker(),)))
        print(json.dumps(errs))
    """)
    assert out["int_in_float"].startswith("AssertionError: The 'x' field must be of type 'float'")
    assert out["f32_in_float"] is not None and out["f64_in_float"] is None
    assert out["float_in_int"].startswith("AssertionError: The 'id' field must be of type 'int'")
    assert out["int_out_of_range"] is not None
    assert out["unknown_attr"].startswith("AttributeError")
    assert out["bad_kwarg"] == "AssertionError: Invalid arguments passed to constructor: w"
    assert out["positional"].startswith("TypeError")
    assert "sub message of type 'Pose'" in out["wrong_submsg"]
    assert "each value of type 'Marker'" in out["list_of_wrong"]
    assert out["tuple_of_markers"] is None


def test_uint8_data_storage() -> None:
    out = run("""
        import array
        import numpy as np
        from sensor_msgs.msg import Image, PointCloud2
        res = {}
        for name, v in [('bytes', b'\\x01\\x02\\x03\\x04'), ('bytearray', bytearray(b'\\x01\\x02\\x03\\x04')),
                        ('list', [1, 2, 3, 4]), ('array', array.array('B', [1, 2, 3, 4])),
                        ('memoryview', memoryview(b'\\x01\\x02\\x03\\x04'))]:
            c = PointCloud2(data=v)
            assert isinstance(c.data, array.array) and c.data.typecode == 'B', name
            res[name] = [len(c.data), bytes(c.data).hex(), memoryview(c.data).nbytes, c.data[1]]
            f = np.frombuffer(c.data, dtype=np.uint8)
            f[0] = 9  # writable, as under rclpy
            assert c.data[0] == 9
        a = array.array('B', [5, 6])
        c = PointCloud2(); c.data = a
        res['array_kept'] = c.data is a
        try:
            Image().data = np.zeros(4, np.uint8)
            res['numpy'] = None
        except AssertionError as e:
            res['numpy'] = str(e)
        try:
            Image().data = [1, 256]
            res['range'] = None
        except AssertionError as e:
            res['range'] = str(e)
        raw = b'\\x00' * 16
        c = PointCloud2(); c._adopt_buffer('data', raw)
        res['adopted_same'] = c.data is raw
        res['adopted_eq'] = c == PointCloud2(data=raw)
        buf = np.arange(8, dtype=np.uint8)
        c._adopt_buffer('data', buf)
        res['adopted_np'] = c.data is buf
        try:
            c._adopt_buffer('height', b'')
        except AttributeError:
            res['adopt_wrong_field'] = True
        print(json.dumps(res))
    """)
    for name in ("bytes", "bytearray", "list", "array", "memoryview"):
        assert out[name] == [4, "01020304", 4, 2], name
    assert out["array_kept"] is True
    # rclpy refuses a numpy array for a uint8[] sequence (not a collections.abc.Sequence)
    assert out["numpy"] and "each value of type 'int'" in out["numpy"]
    assert out["range"] and "[0, 255]" in out["range"]
    assert out["adopted_same"] and out["adopted_eq"] and out["adopted_np"]
    assert out["adopt_wrong_field"]


def test_load_uint8_reads_npy_into_array(tmp_path: Path) -> None:
    data = (np.arange(1000) % 251).astype(np.uint8)
    np.save(tmp_path / "0000.npy", data)
    np.save(tmp_path / "bad.npy", data.astype(np.float32))
    out = run(f"""
        import numpy as np
        from rclpy import _harness as H
        a = H.load_uint8({str(tmp_path / "0000.npy")!r})
        try:
            H.load_uint8({str(tmp_path / "bad.npy")!r})
            bad = False
        except ValueError:
            bad = True
        print(json.dumps([a.typecode, len(a), int(np.frombuffer(a, np.uint8).sum()), bad]))
    """)
    assert out == ["B", 1000, int(data.sum()), True]


def _write_cloud_npy(tmp_path: Path) -> tuple[Path, dict]:
    rng = np.random.default_rng(3)
    h, w = 6, 8
    xyz = rng.uniform(-1, 2, size=(h * w, 3)).astype(np.float32)
    xyz[5] = np.nan
    rgb = rng.integers(0, 256, size=(h * w, 3), dtype=np.uint8)
    msg = encode_cloud(
        xyz,
        rgb,
        height=h,
        width=w,
        stamp_ns=1_500_000_000,
        frame_id="oakd_rgb_camera_optical_frame",
    )
    np.save(tmp_path / "cloud.npy", msg.data)
    np.save(tmp_path / "xyz.npy", xyz)
    np.save(tmp_path / "rgb.npy", rgb)
    meta = dict(
        height=h,
        width=w,
        point_step=msg.point_step,
        row_step=msg.row_step,
        fields=[[f.name, f.offset, f.datatype, f.count] for f in msg.fields],
    )
    return tmp_path, meta


DRIVE_SKELETON = """
    import numpy as np
    import rclpy
    from rclpy import _harness as H
    from sensor_msgs.msg import PointCloud2, PointField
    from std_msgs.msg import Header
    from builtin_interfaces.msg import Time
    meta = {meta!r}
    def make_msg(adopt):
        m = PointCloud2(header=Header(frame_id='oakd_rgb_camera_optical_frame',
                                      stamp=Time(sec=1, nanosec=500000000)),
                        height=meta['height'], width=meta['width'], is_bigendian=False,
                        point_step=meta['point_step'], row_step=meta['row_step'], is_dense=False,
                        fields=[PointField(name=n, offset=o, datatype=d, count=c)
                                for n, o, d, c in meta['fields']])
        path = {npy!r}
        if adopt == 'array':
            m.data = H.load_uint8(path)
        else:
            m._adopt_buffer('data', np.load(path).tobytes())
        return m
"""


@pytest.mark.parametrize("adopt", ["array", "bytes"])
def test_skeleton_node_runs_and_publishes_deleteall(tmp_path: Path, adopt: str) -> None:
    folder, meta = _write_cloud_npy(tmp_path)
    out = run(
        DRIVE_SKELETON.format(meta=meta, npy=str(folder / "cloud.npy"))
        + f"""
    import cylinder_node as sk
    rclpy.init()
    node = sk.CylinderProcessorNode()
    assert H.nodes == [node]
    subs = H.subscriptions(node)
    pubs = H.publishers(node)
    sub = subs[0]
    H.set_time_ns(1_500_000_000)
    sub.callback(make_msg({adopt!r}))
    pub = H.drain()
    assert H.published == []
    topic, type_name, ma = pub[0]
    mk = ma.markers[0]
    # the skeleton's own helper builds a cloud the harness can record
    pts = np.load({str(folder / "xyz.npy")!r})[:10]
    cols = np.load({str(folder / "rgb.npy")!r})[:10] / 255.0
    pc = node.numpy_to_pc2_rgb(pts, cols, 'oakd_rgb_camera_optical_frame')
    node.pub_stage0.publish(pc)
    (t0, n0, c0), = H.drain()
    # main() with spin returning at once, the driver's hook seeing the spin
    spins = []
    H.on_spin = lambda once: spins.append(once)
    node.destroy_node(); rclpy.shutdown()
    sk.main()  # init, construct, spin, destroy, shutdown
    print(json.dumps(dict(
        subs=[[s.topic, s.type_name, s.depth, s.callback.__name__] for s in subs],
        pubs=sorted([p.topic, p.topic_given, p.type_name, p.depth] for p in pubs),
        topic=topic, type_name=type_name, n=len(ma.markers), action=mk.action,
        stage0=[t0, n0, c0.width, c0.point_step, len(c0.data)], spins=spins,
        nodes=len(H.nodes), ok=rclpy.ok())))
    """
    )
    assert out["subs"] == [["/oakd/points", "sensor_msgs/msg/PointCloud2", 10, "listener_callback"]]
    assert out["pubs"] == [
        ["/pipeline/stage0_box", "pipeline/stage0_box", "sensor_msgs/msg/PointCloud2", 10],
        [
            "/pipeline/stage3_candidates",
            "pipeline/stage3_candidates",
            "sensor_msgs/msg/PointCloud2",
            10,
        ],
        ["/viz/detections", "viz/detections", "visualization_msgs/msg/MarkerArray", 10],
    ]
    assert out["topic"] == "/viz/detections"
    assert out["type_name"] == "visualization_msgs/msg/MarkerArray"
    assert out["n"] == 1 and out["action"] == 3
    assert out["stage0"] == ["/pipeline/stage0_box", "sensor_msgs/msg/PointCloud2", 10, 16, 160]
    assert out["spins"] == [False]
    assert out["nodes"] == 2 and out["ok"] is False


def test_publish_records_a_snapshot_and_checks_type() -> None:
    out = run("""
        import rclpy
        from rclpy import _harness as H
        from rclpy.node import Node
        from visualization_msgs.msg import Marker, MarkerArray
        from geometry_msgs.msg import Point
        rclpy.init()
        n = Node('n', namespace='robot')
        p = n.create_publisher(Marker, 'm', 10)
        priv = n.create_publisher(Marker, '~/dbg', 1)
        m = Marker(); m.id = 1
        p.publish(m); m.id = 2; p.publish(m)
        ids = [x[2].id for x in H.drain()]
        try:
            p.publish(MarkerArray()); wrong = None
        except TypeError as e:
            wrong = str(e)
        pa = n.create_publisher(MarkerArray, 'ma', 10)
        ma = MarkerArray(); ma.markers.append(Point())
        try:
            pa.publish(ma); bad_elem = False
        except TypeError:
            bad_elem = True
        print(json.dumps(dict(ids=ids, wrong=wrong, bad_elem=bad_elem, topic=p.topic_name,
                              priv=priv.topic, count=p.get_subscription_count(),
                              fq=n.get_fully_qualified_name())))
    """)
    assert out["ids"] == [1, 2]
    assert out["wrong"].startswith("Expected ")
    assert out["bad_elem"] is True
    assert out["topic"] == "/robot/m" and out["priv"] == "/robot/n/dbg"
    assert out["count"] == 1  # the harness's external subscriber (RViz)
    assert out["fq"] == "/robot/n"


def test_names_qos_and_init_errors_like_rclpy() -> None:
    out = run("""
        import rclpy
        from rclpy.node import Node
        from rclpy.qos import (QoSProfile, ReliabilityPolicy, HistoryPolicy, DurabilityPolicy,
                               QoSReliabilityPolicy, qos_profile_sensor_data, QoSPresetProfiles)
        from rclpy import _harness as H
        from sensor_msgs.msg import PointCloud2
        r = {}
        def err(name, fn):
            try:
                fn(); r[name] = None
            except Exception as e:
                r[name] = type(e).__name__
        err('node_before_init', lambda: Node('a'))
        rclpy.init()
        err('init_twice', rclpy.init)
        err('bad_node_name', lambda: Node('cylinder-node'))
        err('positional_ns', lambda: Node('a', 'ns'))
        n = Node('a')
        err('bad_topic', lambda: n.create_publisher(PointCloud2, 'my topic', 10))
        err('digit_token', lambda: n.create_publisher(PointCloud2, '/1abc', 10))
        err('no_qos', lambda: n.create_publisher(PointCloud2, 'x'))
        err('qos_no_depth', lambda: QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT))
        err('not_a_msg', lambda: n.create_subscription(int, 'x', print, 10))
        q = QoSProfile(depth=7, reliability=QoSReliabilityPolicy.BEST_EFFORT,
                       history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
        depths = [n.create_subscription(PointCloud2, '/oakd/points', print, x).depth
                  for x in (q, qos_profile_sensor_data, 3, QoSPresetProfiles.SENSOR_DATA.value)]
        rclpy.shutdown()
        err('shutdown_twice', rclpy.shutdown)
        rclpy.try_shutdown()
        print(json.dumps(dict(r=r, depths=depths)))
    """)
    r = out["r"]
    assert r["node_before_init"] == "NotInitializedException"
    assert r["init_twice"] == "RuntimeError"
    assert r["bad_node_name"] == "InvalidNodeNameException"
    assert r["positional_ns"] == "TypeError"
    assert r["bad_topic"] == "InvalidTopicNameException"
    assert r["digit_token"] == "InvalidTopicNameException"
    assert r["no_qos"] == "TypeError"
    assert r["qos_no_depth"] == "InvalidQoSProfileException"
    assert r["not_a_msg"] == "AttributeError"
    assert r["shutdown_twice"] == "RuntimeError"
    assert out["depths"] == [7, 5, 3, 5]


def test_point_cloud2_round_trip_with_rgb(tmp_path: Path) -> None:
    folder, meta = _write_cloud_npy(tmp_path)
    out = run(
        DRIVE_SKELETON.format(meta=meta, npy=str(folder / "cloud.npy"))
        + f"""
    from sensor_msgs_py import point_cloud2 as pc2
    xyz = np.load({str(folder / "xyz.npy")!r}); rgb = np.load({str(folder / "rgb.npy")!r})
    cloud = make_msg('array')
    pts = pc2.read_points(cloud)
    assert pts.dtype.names == ('x', 'y', 'z', 'rgb') and pts.shape == (48,)
    assert np.array_equal(pts['x'], xyz[:, 0], equal_nan=True)
    packed = pts['rgb'].view(np.uint32)
    dec = np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255], 1)
    assert np.array_equal(dec, rgb)
    kept = pc2.read_points(cloud, field_names=['x', 'y', 'z'], skip_nans=True)
    assert len(kept) == 47
    num = pc2.read_points_numpy(cloud, field_names=['x', 'y', 'z'], skip_nans=True)
    assert num.shape == (47, 3) and num.dtype == np.float32
    org = pc2.read_points(cloud, reshape_organized_cloud=True)
    assert org.shape == (meta['width'], meta['height'])  # Humble's own order
    sel = pc2.read_points(cloud, uvs=[0, 7])
    assert len(sel) == 2
    lst = pc2.read_points_list(cloud, field_names=['x', 'z'])
    assert len(lst) == 48 and lst[0]._fields == ('x', 'z')
    # create_cloud from a structured array with rgb packed in a float32, then read back
    fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
              for i, n in enumerate(['x', 'y', 'z', 'rgb'])]
    c = rgb.astype(np.uint32)
    rgbf = ((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).view(np.float32)
    arr = np.hstack([xyz, rgbf[:, None]]).astype(np.float32)
    out_cloud = pc2.create_cloud(Header(frame_id='f'), fields, arr)
    back = pc2.read_points(out_cloud)
    assert out_cloud.point_step == 16 and out_cloud.width == 48 and out_cloud.height == 1
    assert np.array_equal(back['rgb'].view(np.uint32), rgbf.view(np.uint32))
    s = pc2.create_cloud(Header(), fields, back)
    assert bytes(s.data) == bytes(out_cloud.data)
    xyz32 = pc2.create_cloud_xyz32(Header(), [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    t = pc2.read_points_list(xyz32)
    dt = pc2.dtype_from_fields([PointField(name='n', offset=0, datatype=7, count=3)], 16)
    print(json.dumps(dict(t=[list(map(float, p)) for p in t], names=list(dt.names),
                          itemsize=dt.itemsize, dense=out_cloud.is_dense)))
    """
    )
    assert out["t"] == [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    assert out["names"] == ["n_0", "n_1", "n_2"] and out["itemsize"] == 16
    assert out["dense"] is False


def test_timers_clock_and_logs() -> None:
    out = run("""
        import rclpy
        from rclpy import _harness as H
        from rclpy.node import Node
        from rclpy.time import Time
        from rclpy.duration import Duration
        rclpy.init()
        H.set_time_ns(1_000_000_000)
        n = Node('t')
        fired = []
        t = n.create_timer(0.5, lambda: fired.append(H.now_ns()))
        H.set_time_ns(1_400_000_000); a = H.fire_due_timers()
        H.set_time_ns(2_700_000_000); b = H.fire_due_timers()
        t.cancel(); H.set_time_ns(9_000_000_000); c = H.fire_due_timers()
        now = n.get_clock().now()  # 9 s
        stamp = now.to_msg()
        d = now - Time.from_msg(stamp)
        for i in range(3):
            H.set_time_ns(9_000_000_000 + i * 600_000_000)
            n.get_logger().info('throttled', throttle_duration_sec=1.0)
            n.get_logger().warn('once', once=True)
        n.get_logger().debug('hidden')
        try:
            n.get_logger().info(42); typed = False
        except TypeError:
            typed = True
        for i in range(H.LOG_CAP + 5):
            n.get_logger().error('x')
        print(json.dumps(dict(
            timer=[H.timers(n)[0].period_ns, a, b, c, fired, t.last_fired_ns, H.timers(n)[0].canceled],
            now=[now.nanoseconds, list(now.seconds_nanoseconds()), stamp.sec, stamp.nanosec,
                 d.nanoseconds, d == Duration(seconds=0)],
            logs=H.logs[:4], typed=typed, n_logs=len(H.logs), dropped=H.logs_dropped)))
    """)
    period, a, b, c, fired, last, canceled = out["timer"]
    assert period == 500_000_000 and (a, b, c) == (0, 1, 0)
    assert fired == [2_700_000_000] and last == 2_500_000_000 and canceled
    assert out["now"] == [9_000_000_000, [9, 0], 9, 0, 0, True]
    assert out["logs"] == [
        ["INFO", "t", "throttled"],
        ["WARN", "t", "once"],
        ["INFO", "t", "throttled"],
    ] + [["ERROR", "t", "x"]]
    assert out["typed"] is True
    assert out["n_logs"] == 10_000 and out["dropped"] == 8


def test_parameters() -> None:
    out = run("""
        import rclpy
        from rclpy import _harness as H
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rcl_interfaces.msg import ParameterDescriptor
        rclpy.init()
        H.parameter_overrides['voxel_size'] = 0.03
        n = Node('p')
        r = {}
        v = n.declare_parameter('voxel_size', 0.02)
        topic = n.declare_parameter('topic', '/oakd/points',
                                    ParameterDescriptor(description='input'))
        box = n.declare_parameter('box_min', [-1.0, -0.6, 0.2])
        k = n.declare_parameter('k', 15)
        flag = n.declare_parameter('debug', False)
        untyped = n.declare_parameter('later')
        many = n.declare_parameters('', [('a', 1), ('b', 'x')])
        r['values'] = [v.value, topic.value, list(box.value), k.value, flag.value, untyped.value,
                       [p.value for p in many]]
        pv = n.get_parameter('voxel_size').get_parameter_value()
        r['pv'] = [pv.double_value, pv.type,
                   n.get_parameter('topic').get_parameter_value().string_value,
                   n.get_parameter('k').get_parameter_value().integer_value,
                   n.get_parameter('debug').get_parameter_value().bool_value,
                   list(n.get_parameter('box_min').get_parameter_value().double_array_value)]
        r['or'] = [n.get_parameter_or('nope', Parameter('nope', value=5)).value,
                   n.has_parameter('k'), n.has_parameter('nope')]
        res = n.set_parameters([Parameter('k', value=20), Parameter('k', value='str')])
        r['set'] = [x.successful for x in res] + [n.get_parameter('k').value]
        def err(name, fn):
            try:
                fn(); r[name] = None
            except Exception as e:
                r[name] = type(e).__name__
        import numpy as np
        err('again', lambda: n.declare_parameter('k', 1))
        err('sim_time', lambda: n.declare_parameter('use_sim_time', True))
        err('numpy', lambda: n.declare_parameter('arr', np.array([1.0, 2.0])))
        err('undeclared', lambda: n.get_parameter('nope'))
        err('typed_no_override', lambda: n.declare_parameter('t', Parameter.Type.DOUBLE))
        print(json.dumps(r))
    """)
    assert out["values"] == [0.03, "/oakd/points", [-1.0, -0.6, 0.2], 15, False, None, [1, "x"]]
    assert out["pv"] == [0.03, 3, "/oakd/points", 15, False, [-1.0, -0.6, 0.2]]
    assert out["or"] == [5, True, False]
    assert out["set"] == [True, False, 20]
    assert out["again"] == "ParameterAlreadyDeclaredException"
    assert out["sim_time"] == "ParameterAlreadyDeclaredException"
    assert out["numpy"] == "TypeError"
    assert out["undeclared"] == "ParameterNotDeclaredException"
    assert out["typed_no_override"] == "NoParameterOverrideProvidedException"


def test_executors_tf2_and_spin_once_loop() -> None:
    out = run("""
        import rclpy
        from rclpy import _harness as H
        from rclpy.executors import (SingleThreadedExecutor, MultiThreadedExecutor,
                                     ExternalShutdownException)
        from rclpy.node import Node
        import tf2_ros
        from geometry_msgs.msg import TransformStamped
        rclpy.init()
        n = Node('x')
        buf = tf2_ros.Buffer()
        lis = tf2_ros.TransformListener(buf, n)
        br = tf2_ros.TransformBroadcaster(n)
        t = TransformStamped(child_frame_id='cam'); t.header.frame_id = 'base'
        br.sendTransform(t)
        (topic, tname, tf_msg), = H.drain()
        for s in H.subscriptions(n):
            if s.topic == '/tf':
                s.callback(tf_msg)
        got = buf.lookup_transform('base', 'cam', rclpy.time.Time()).child_frame_id
        try:
            buf.lookup_transform('map', 'cam', rclpy.time.Time()); miss = False
        except tf2_ros.LookupException:
            miss = True
        calls = []
        def hook(once):
            calls.append(once)
            if len(calls) == 3:
                H.stop()
        H.on_spin = hook
        while rclpy.ok():
            rclpy.spin_once(n, timeout_sec=0.1)
        ex = MultiThreadedExecutor(num_threads=4); ex.add_node(n); ex.spin(); ex.shutdown()
        SingleThreadedExecutor().spin_once(timeout_sec=0)
        n.destroy_node(); rclpy.shutdown()
        print(json.dumps(dict(tf=[topic, tname, got, miss], calls=calls,
                              subs=len(H.subscriptions(n)))))
    """)
    assert out["tf"] == ["/tf", "tf2_msgs/msg/TFMessage", "cam", True]
    assert out["calls"] == [True, True, True, False, True]
    assert out["subs"] == 0


def test_harness_reset() -> None:
    out = run("""
        import rclpy
        from rclpy import _harness as H
        from rclpy.node import Node
        rclpy.init(); Node('a').get_logger().info('x'); H.set_time_ns(5)
        H.reset()
        print(json.dumps([H.nodes, H.logs, H.now_ns(), rclpy.ok()]))
    """)
    assert out == [[], [], 0, False]


def test_ensure_init_lets_a_students_main_init_once() -> None:
    out = run("""
        import rclpy
        from rclpy import _harness as H
        H.ensure_init()
        assert rclpy.ok()
        rclpy.init()  # the student's main(): passes once
        try:
            rclpy.init(); second = None
        except RuntimeError as e:
            second = str(e)
        print(json.dumps(second))
    """)
    assert out == "Context.init() must only be called once"


def test_sequence_checks_agree_with_humbles_loop_and_count_what_they_spare() -> None:
    # Humble's generated setter, written out: every element's type, then every element's range,
    # one Python step each. The stand-in's fast checks must agree on every value, with rosidl's
    # text, and count the elements a fast check spared (charged at the rubric's rate).
    out = run("""
        import array, math
        import numpy as np
        from collections.abc import Sequence, Set
        from collections import UserList
        import _ros_msg
        from sensor_msgs.msg import PointCloud2, PointField, LaserScan, JointState, Imu
        from nav_msgs.msg import OccupancyGrid

        class MyInt(int):
            pass

        def humble(kind, value):
            if not (isinstance(value, (Sequence, Set, UserList)) and not isinstance(value, str)):
                return False
            if kind in ('uint8', 'int8'):
                lo, hi = (0, 255) if kind == 'uint8' else (-128, 127)
                return all(isinstance(v, int) for v in value) and all(lo <= v <= hi for v in value)
            if kind in ('float32', 'float64'):
                mx = 3.402823466e38 if kind == 'float32' else 1.7976931348623157e308
                return (all(isinstance(v, float) for v in value)
                        and all(not (v < -mx or v > mx) or math.isinf(v) for v in value))
            if kind == 'string':
                return all(isinstance(v, str) for v in value)
            return all(isinstance(v, kind) for v in value)

        fields = {'uint8': (PointCloud2, 'data'), 'int8': (OccupancyGrid, 'data'),
                  'float32': (LaserScan, 'ranges'), 'float64': (JointState, 'position'),
                  'string': (JointState, 'name'), PointField: (PointCloud2, 'fields')}
        nan, inf = float('nan'), float('inf')
        values = [b'', b'\\x00\\xff' * 10, bytearray(b'\\x80\\x7f'), memoryview(b'\\x01\\x02'),
                  memoryview(b'\\x01\\x02\\x03\\x04').cast('f'), memoryview(b'\\xff').cast('b'),
                  [], [0, 255, True], [0, 256], [-1], [-128, 127], [MyInt(3)], [np.uint8(3)],
                  (1, 2), {1, 2}, UserList([1, 2]), [1.0], [1.0, nan, inf, -inf], [3.5e38],
                  [-3.5e38], [1e308], [np.float64(1.0)], [np.float32(1.0)], ['a', 'b'],
                  ['a', b'b'], [PointField()], [PointField(), 1], 'abc', np.zeros(3),
                  [1, 'x'], [None]]
        rows = []
        for kind, (cls, name) in fields.items():
            for value in values:
                msg = cls()
                _ros_msg.CHECKED.clear()
                try:
                    setattr(msg, name, value)
                    got = None
                except AssertionError as e:
                    got = str(e)
                rows.append([str(kind), repr(value)[:40], humble(kind, value), got,
                             _ros_msg.CHECKED.get('setters', 0),
                             len(value) if hasattr(value, '__len__') else -1])
        # a fixed-size float64[9] field and a 3 MB bytes value
        _ros_msg.CHECKED.clear()
        Imu().orientation_covariance = [0.0] * 9
        nine = _ros_msg.CHECKED.get('setters', 0)
        _ros_msg.CHECKED.clear()
        PointCloud2().data = bytes(3_000_000)
        print(json.dumps({'rows': rows, 'nine': nine, 'big': _ros_msg.CHECKED.get('setters', 0)}))
    """)
    counted = {}
    for kind, value, ok, err, checked, n in out["rows"]:
        assert (err is None) == ok, (kind, value, err)
        if err is not None:
            assert "field must be a set or sequence and each value" in err, err
        assert checked in ((0, n) if ok else (0,)), (kind, value, checked)
        counted[kind, value] = checked
    # the fast checks spare the common forms; an int subclass takes Humble's own loop (timed)
    assert counted["uint8", repr(b"\x00\xff" * 10)[:40]] == 20
    assert counted["uint8", "[0, 255, True]"] == 3 and counted["uint8", "[3]"] == 0
    assert counted["float32", "[1.0, nan, inf, -inf]"] == 4
    assert out["nine"] == 9 and out["big"] == 3_000_000


@pytest.mark.parametrize("distro", ["humble", "jazzy"])
def test_create_cloud_takes_point_step_as_the_distro_does(distro: str) -> None:
    # Jazzy's create_cloud(header, fields, points, point_step=None) pads each point; Humble's
    # has three parameters, so a fourth is a TypeError there.
    out = run(f"""
        import os
        os.environ['ROS_DISTRO'] = {distro!r}
        import inspect
        import numpy as np
        import sensor_msgs_py.point_cloud2 as pc2
        from sensor_msgs.msg import PointField
        from std_msgs.msg import Header
        fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, n in enumerate('xyz')]
        pts = np.ones((5, 3), dtype=np.float32)
        res = {{'params': list(inspect.signature(pc2.create_cloud).parameters)}}
        for how, call in (('positional', lambda: pc2.create_cloud(Header(), fields, pts, 16)),
                          ('keyword', lambda: pc2.create_cloud(Header(), fields, pts,
                                                               point_step=16))):
            try:
                c = call()
                res[how] = [c.point_step, c.row_step, len(c.data)]
            except TypeError as e:
                res[how] = str(e)
        plain = pc2.create_cloud(Header(), fields, pts)
        res['plain'] = [plain.point_step, len(plain.data)]
        print(json.dumps(res))
    """)
    assert out["plain"] == [12, 60]
    if distro == "jazzy":
        assert out["params"] == ["header", "fields", "points", "point_step"]
        assert out["positional"] == out["keyword"] == [16, 80, 80]
    else:
        assert out["params"] == ["header", "fields", "points"]
        assert out["positional"] == "create_cloud() takes 3 positional arguments but 4 were given"
        assert out["keyword"] == "create_cloud() got an unexpected keyword argument 'point_step'"
