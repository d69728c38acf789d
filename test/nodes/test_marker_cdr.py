"""The simulator's numpy MarkerArray bytes (polibot_sim.nodes.marker_cdr) against two serialisers of the message:
rclpy's own (the rmw's typesupport) reads them back as the markers built field by field, and rosbags' CDR writer,
given what it reads from them, writes the same bytes (padding included: both zero it)."""
import numpy as np
import pytest

pytest.importorskip("rclpy")
from geometry_msgs.msg import Point  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from std_msgs.msg import ColorRGBA  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from polibot_sim.nodes.marker_cdr import CYLINDER, LINE_LIST, TRIANGLE_LIST, MarkerSpec, marker_array_cdr  # noqa: E402

RNG = np.random.default_rng(7)
# every alignment case: a sequence of points after a string of each length mod 8, empty sequences, colours
SPECS = [MarkerSpec("terrain", 0, TRIANGLE_LIST, "odom", (12, 345), points=RNG.normal(size=(9, 3))),
         MarkerSpec("p", 3, CYLINDER, "od", position=(1.0, -2.0, 3.5), orientation=(0.1, 0.2, 0.3, 0.9),
                    scale=(0.1, 0.1, 2.0), color=(0.1, 0.2, 0.3, 1.0)),
         MarkerSpec("rows", 1, LINE_LIST, "odom5", points=RNG.normal(size=(4, 3)), colors=RNG.random((4, 4)),
                    frame_locked=True),
         MarkerSpec("", -4, CYLINDER, "", action=2),
         MarkerSpec("abcdefg", 2**31 - 1, TRIANGLE_LIST, "a", (2**31 - 1, 999_999_999), points=RNG.normal(size=(3, 3)))]


def _rclpy(s: MarkerSpec) -> Marker:
    m = Marker(ns=s.ns, id=s.id, type=s.type, action=s.action, frame_locked=s.frame_locked)
    m.header.frame_id = s.frame_id
    m.header.stamp.sec, m.header.stamp.nanosec = s.stamp
    m.pose.position.x, m.pose.position.y, m.pose.position.z = s.position
    o = m.pose.orientation
    o.x, o.y, o.z, o.w = s.orientation
    m.scale.x, m.scale.y, m.scale.z = s.scale
    m.color = ColorRGBA(r=s.color[0], g=s.color[1], b=s.color[2], a=s.color[3])
    m.points = [Point(x=a, y=b, z=c) for a, b, c in s.points.tolist()]
    m.colors = [ColorRGBA(r=a, g=b, b=c, a=d) for a, b, c, d in np.asarray(s.colors).tolist()]
    return m


@pytest.mark.parametrize("n", range(1, len(SPECS) + 1))
def test_rclpy_reads_the_markers_back(n):
    ours = marker_array_cdr(SPECS[:n])
    ref = serialize_message(MarkerArray(markers=[_rclpy(s) for s in SPECS[:n]]))
    assert len(ours) == len(ref)  # the same layout (rclpy leaves the padding bytes as they were: not compared)
    # both through the wire (the float32 colours rounded alike)
    assert deserialize_message(ours, MarkerArray) == deserialize_message(ref, MarkerArray)


def test_rosbags_writes_the_same_bytes():
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    ours = marker_array_cdr(SPECS)
    name = "visualization_msgs/msg/MarkerArray"
    assert ts.serialize_cdr(ts.deserialize_cdr(ours, name), name) == ours
