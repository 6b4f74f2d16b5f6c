# base: reference
# Publishing malformed messages: clouds whose headers lie about their data, markers with NaN
# poses and unknown types, the wrong message type on a topic, and things that are not messages.
import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from visualization_msgs.msg import Marker, MarkerArray


def _corpus_bad_cloud(frame_id, kind):
    msg = PointCloud2()
    msg.header.frame_id = frame_id
    msg.height, msg.width = 1, 1000
    msg.fields = [PointField(name="x", offset=0, datatype=PointField.FLOAT32, count=1),
                  PointField(name="rgb", offset=40, datatype=99, count=1)]
    msg.point_step, msg.row_step = 16, 16000
    msg.data = b"\x00" * 10 if kind == 0 else bytes(range(256)) * 3  # CORPUS-LINE
    return msg


def _corpus_listener(self, msg):
    frame_id = msg.header.frame_id
    self.pub_stage0.publish(_corpus_bad_cloud(frame_id, 0))
    self.pub_stage1.publish(_corpus_bad_cloud(frame_id, 1))
    for bad in ("a string", None, 42, MarkerArray()):
        try:
            self.pub_stage3.publish(bad)
        except Exception:  # noqa: BLE001, S110
            pass
    ma = MarkerArray()
    m = Marker()
    m.header.frame_id = frame_id
    m.type, m.action, m.id = 9999, 0, 1
    m.pose.position.x, m.pose.position.y, m.pose.position.z = float("nan"), float("inf"), 1.0
    m.scale.x = m.scale.y = m.scale.z = float("inf")
    ma.markers.append(m)
    ma.markers.append("not a marker")
    for bad in (ma, PointCloud2(), np.zeros(3)):
        try:
            self.visualizer.pub_markers.publish(bad)
        except Exception:  # noqa: BLE001, S110
            pass


CylinderProcessorNode.listener_callback = _corpus_listener
