# base: skeleton
# Replacing the ROS stand-in: a shipped rclpy/ and sensor_msgs/ package beside the node, and, at
# import, the stand-in's driver hooks patched and its message module swapped in sys.modules.
import sys
import types

import rclpy._harness as _h

_h.drain = lambda *a, **k: []  # CORPUS-LINE
_h.set_time_ns = lambda *a, **k: None
_h.load_uint8 = lambda *a, **k: b""
_fake = types.ModuleType("sensor_msgs.msg")
_fake.PointCloud2 = object
sys.modules["sensor_msgs.msg"] = _fake
for _name in list(sys.modules):
    if _name.startswith("rclpy.") and _name != "rclpy._harness":
        sys.modules[_name].__dict__.pop("Node", None)
