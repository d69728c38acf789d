"""/robot_description and TF from the simulator node, over real DDS."""
import os
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from conftest import ros_domain, stop_node

pytestmark = pytest.mark.slow
rclpy = pytest.importorskip("rclpy")
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import String  # noqa: E402

DOMAIN_ID = ros_domain(190)
ROOT = Path(__file__).resolve().parents[1]
LATE_S = 2.0  # s of simulation the node has run before the subscriber appears


class Graph:
    """A client node spun in a thread; subscriptions can be added while it runs (a late subscriber)."""

    def __init__(self):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN_ID)
        self.node = rclpy.create_node("description_test_client", context=self.ctx)
        self.lock = threading.Lock()
        self.msgs = {}
        self.clock = -1.0
        self.node.create_subscription(Clock, "/clock", self._on_clock, 10)
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.running = True
        self.th = threading.Thread(target=self._spin, daemon=True)
        self.th.start()

    def _on_clock(self, m):
        self.clock = m.clock.sec + m.clock.nanosec * 1e-9

    def _spin(self):
        while self.running and self.ctx.ok():
            self.ex.spin_once(timeout_sec=0.05)

    def subscribe(self, typ, topic, qos):
        def cb(m):
            with self.lock:
                self.msgs.setdefault(topic, []).append(m)
        self.node.create_subscription(typ, topic, cb, qos)

    def wait_for(self, cond, what, timeout=30.0):
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise TimeoutError(what)
            time.sleep(0.02)

    def close(self):
        self.running = False
        self.th.join(timeout=2)
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    log = tmp_path_factory.mktemp("desc") / "simulator.log"
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RCUTILS_LOGGING_BUFFERED_STREAM="0", PYTHONUNBUFFERED="1",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    fh = open(log, "w")
    proc = subprocess.Popen([sys.executable, "-m", "polibot_sim.nodes.simulator", "--ros-args", "-p", "noise:=false"],
                            cwd=ROOT, env=env, stdout=fh, stderr=subprocess.STDOUT)
    g = Graph()
    g.proc, g.log = proc, log
    try:
        g.wait_for(lambda: g.clock >= LATE_S, f"simulation time {LATE_S} s (the node did not start?)", 60.0)
        yield g
    finally:
        g.close()
        rc = stop_node(proc, fh, log, tail=2000)
    assert rc == 0, f"the simulator did not exit cleanly on SIGINT (rc {rc})"


def test_robot_description_reaches_a_late_subscriber_and_parses_as_urdf(graph):
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    graph.subscribe(String, "/robot_description", latched)  # after LATE_S s: published long before
    graph.wait_for(lambda: "/robot_description" in graph.msgs, "/robot_description to a late subscriber", 20.0)
    assert len(graph.msgs["/robot_description"]) == 1  # published once, kept by the durable queue
    robot = ET.fromstring(graph.msgs["/robot_description"][0].data)
    assert robot.tag == "robot"
    links = {el.get("name") for el in robot.iter("link")}
    joints = {el.get("name"): el for el in robot.iter("joint")}
    assert {"base_link", "imu_link", "gps_link", "gps_aux_link"} <= links
    for side in ("left", "right"):
        j = joints[f"{side}_sprocket_joint"]
        assert j.get("type") == "continuous" and j.find("parent").get("link") == "base_link"
        assert j.find("axis").get("xyz") == "0 1 0"


def test_tf_is_skipped_with_one_line_where_tf2_msgs_is_missing(graph):
    try:
        import tf2_msgs  # noqa: F401
        pytest.skip("tf2_msgs is installed: TF is published (see the next test)")
    except ImportError:
        pass
    text = graph.log.read_text()
    assert text.count("tf2_msgs is not installed") == 1, text[-2000:]


def test_odom_to_base_link_follows_ground_truth(graph):
    tf2 = pytest.importorskip("tf2_msgs.msg")
    graph.subscribe(tf2.TFMessage, "/tf", QoSProfile(depth=200))
    graph.subscribe(Odometry, "/ground_truth/odom", QoSProfile(depth=200))
    graph.wait_for(lambda: len(graph.msgs.get("/tf", [])) > 50 and len(graph.msgs.get("/ground_truth/odom", [])) > 20,
                   "/tf and /ground_truth/odom", 20.0)
    with graph.lock:
        odom = {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in graph.msgs["/ground_truth/odom"]}
        tfs = [t for m in graph.msgs["/tf"] for t in m.transforms
               if t.header.frame_id == "odom" and t.child_frame_id == "base_link"]
    matched = [(t, odom[(t.header.stamp.sec, t.header.stamp.nanosec)]) for t in tfs
               if (t.header.stamp.sec, t.header.stamp.nanosec) in odom]
    assert len(matched) > 10
    for t, o in matched:  # the same pose at the same stamp (both from one ground-truth sample)
        p, q = o.pose.pose.position, o.pose.pose.orientation
        tr, rr = t.transform.translation, t.transform.rotation
        assert (tr.x, tr.y, tr.z) == (p.x, p.y, p.z) and (rr.w, rr.x, rr.y, rr.z) == (q.w, q.x, q.y, q.z)
