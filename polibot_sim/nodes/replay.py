"""The ``replay`` node: publishes a field bag's messages on their topics, with /clock from the bag.

    ros2 run polibot_sim replay --ros-args -p bag:=runs/straight -p rate:=2.0 -p prefix:=/field
    python -m polibot_sim.nodes.replay --ros-args -p bag:=runs/straight -p rate:=0.0

Every message of the bag is published exactly once per pass, as the CDR bytes stored in the bag (no
decoding, so any type the ROS installation knows replays unchanged), in recording-time order, on
``prefix + topic``.  Sensor topics (the robot's /imu/data, /gps/fix, /gps/aux/fix, /joint_states,
/motors/current, /battery, and any sensor_msgs type) use the sensor-data QoS (best effort); the others
are reliable (/tf_static also transient local).  A topic whose type this ROS installation does not know
is skipped with a warning, and its messages are counted as skipped.

Time: ``rate`` 1.0 paces the messages at the bag's recording times (2.0 twice as fast, 0 = as fast as
possible).  /clock (never prefixed) carries the recording time minus the bag's epoch offset (custom_data
``polibot_sim.epoch_offset_ns``, written by :class:`polibot_sim.bags.FieldBagWriter`; 0 for other
bags, as ``ros2 bag play --clock`` does), published before a message whenever the bag time has advanced
by 1/``clock_rate`` s, so ``use_sim_time`` clients see the header stamps' time base.  With a bag of its
own /clock and no prefix, the bag's /clock is replayed and none is generated.

At the end of each pass it logs ``pass K: published N messages ...``; when done (not looping) it logs
``published N messages`` and exits 0 (``exit_when_done`` false: stays up until Ctrl-C).  A bad bag: one
error line and exit status 2.  A truncated bag: its readable part is published, with a warning.
"""
from __future__ import annotations

import importlib
import math
import sys
import time

import rclpy
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock

from ..bags.reader import BagSource
from ..errors import UserError
from . import close_node, declare_params

SENSOR_TOPICS = {"/imu/data", "/gps/fix", "/gps/aux/fix", "/joint_states", "/motors/current", "/battery"}
PARAMS: dict[str, tuple] = {
    "bag": ("", "the bag to replay: a rosbag2 directory, or an .mcap/.db3 file"),
    "rate": (1.0, "playback speed: 1 = the bag's real time, 2 = twice as fast, 0 = as fast as possible"),
    "loop": (False, "replay the bag again and again (until Ctrl-C)"),
    "prefix": ("", "namespace put before every topic of the bag, e.g. /field (/clock is never prefixed)"),
    "start_delay": (0.0, "wall-clock seconds to wait after the publishers are made, before the first message "
                         "(lets subscribers discover them)"),
    "exit_when_done": (True, "exit when the last pass is done (false: stay up until Ctrl-C)"),
    "publish_clock": (True, "publish /clock from the bag time"),
    "clock_rate": (100.0, "/clock messages per second of bag time (0 = one before every message)"),
}
LINGER = 0.5  # s: after the last message, time for in-flight data to leave before the node is destroyed


def msg_class(msgtype: str):
    """The rclpy message class of a type name 'pkg/msg/Name' (None when this installation lacks it)."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        return None


def _stamp(ns: int) -> Time:
    ns = max(0, int(ns))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class Replay(Node):
    def __init__(self):
        super().__init__("replay")
        p = declare_params(self, PARAMS)
        for n in ("rate", "start_delay", "clock_rate"):
            if not math.isfinite(p[n]) or p[n] < 0:
                raise UserError(f"parameter {n} must be a finite number >= 0, got {p[n]}")
        if not p["bag"]:
            raise UserError("no bag given: run with --ros-args -p bag:=PATH")
        prefix = str(p["prefix"]).strip().rstrip("/")
        if prefix and not prefix.startswith("/"):
            prefix = "/" + prefix
        self.p, self.prefix = p, prefix
        self.source = BagSource(p["bag"])  # BagError: the caller logs it and exits 2
        self.offset_ns = self.source.epoch_offset_ns
        self.pubs: dict[str, object] = {}
        self.skipped_topics: dict[str, str] = {}
        for topic, msgtype in sorted(self.source.topics.items()):
            cls = msg_class(msgtype)
            if cls is None:
                self.skipped_topics[topic] = msgtype
                self.get_logger().warning(f"{topic}: message type {msgtype} is unknown here; its messages are skipped")
                continue
            self.pubs[topic] = self.create_publisher(cls, prefix + topic, self._qos(topic, msgtype))
        own_clock = "/clock" in self.source.topics and not prefix
        self.clock_pub = None
        if p["publish_clock"] and not own_clock:
            self.clock_pub = self.create_publisher(Clock, "/clock", QoSProfile(depth=10))
        elif own_clock:
            self.get_logger().info("the bag has its own /clock: replaying it, generating none")
        self.published = 0
        self.passes = 0
        self.executor_ = SingleThreadedExecutor()
        self.executor_.add_node(self)
        counts = self.source.index_counts
        self.get_logger().info(
            f"bag {self.source.path} ({self.source.storage}, {sum(counts.values())} messages on {len(counts)} "
            f"topics), rate {p['rate']:g}, prefix '{prefix}', clock offset {self.offset_ns * 1e-9:.3f} s")

    def _qos(self, topic: str, msgtype: str) -> QoSProfile:
        if topic in SENSOR_TOPICS or msgtype.startswith("sensor_msgs/"):
            return qos_profile_sensor_data
        if topic == "/tf_static":
            return QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
        return QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)  # deep: bursts at rate 0

    def _sleep_until(self, wall: float) -> None:
        """Wait until time.monotonic() >= wall, serving the node's services meanwhile."""
        while rclpy.ok():
            left = wall - time.monotonic()
            if left <= 0:
                return
            self.executor_.spin_once(timeout_sec=min(left, 0.1))

    def run(self) -> int:
        if self.p["start_delay"] > 0:
            self._sleep_until(time.monotonic() + self.p["start_delay"])
        while rclpy.ok():
            self._pass()
            if not self.p["loop"]:
                break
        self.get_logger().info(f"published {self.published} messages")
        self._flush()
        if not self.p["exit_when_done"]:
            self.get_logger().info("done; staying up until Ctrl-C (exit_when_done is false)")
            while rclpy.ok():
                self.executor_.spin_once(timeout_sec=0.5)
        return 0

    def _pass(self) -> None:
        rate, clock_every = self.p["rate"], (1e9 / self.p["clock_rate"] if self.p["clock_rate"] > 0 else 0.0)
        n, skipped, per_topic = 0, 0, {}
        wall0 = time.monotonic()
        t0 = last_clock = None
        for topic, _msgtype, stamp, data in self.source.messages():
            if not rclpy.ok():
                break
            if t0 is None:
                t0 = stamp
            if rate > 0:
                self._sleep_until(wall0 + (stamp - t0) * 1e-9 / rate)
            if self.clock_pub is not None and (last_clock is None or stamp - last_clock >= clock_every):
                self.clock_pub.publish(Clock(clock=_stamp(stamp - self.offset_ns)))
                last_clock = stamp
            pub = self.pubs.get(topic)
            if pub is None:
                skipped += 1
                continue
            pub.publish(data)
            n += 1
            self.published += 1
            per_topic[topic] = per_topic.get(topic, 0) + 1
        if self.clock_pub is not None and last_clock is not None and last_clock != stamp:
            self.clock_pub.publish(Clock(clock=_stamp(stamp - self.offset_ns)))
        self.passes += 1
        detail = ", ".join(f"{k} {v}" for k, v in per_topic.items())
        msg = f"pass {self.passes}: published {n} messages ({detail}) in {time.monotonic() - wall0:.2f} s"
        listed = sum(self.source.index_counts.values())
        if listed != n + skipped:
            msg += f"; the bag's index lists {listed}"
        if skipped:
            msg += f"; skipped {skipped} of unknown types ({', '.join(self.skipped_topics)})"
        self.get_logger().info(msg)
        if self.source.truncated:
            self.get_logger().warning(f"the bag is truncated, its readable part was published: {self.source.truncated}")

    def _flush(self) -> None:
        """Let reliable subscribers acknowledge, and in-flight data leave, before the node goes."""
        deadline = time.monotonic() + 2.0
        for pub in list(self.pubs.values()) + ([self.clock_pub] if self.clock_pub else []):
            if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                left = max(0.0, deadline - time.monotonic())
                try:
                    pub.wait_for_all_acked(Duration(seconds=left))
                except Exception:  # noqa: BLE001 - best effort
                    pass
        self._sleep_until(time.monotonic() + LINGER)


def main(argv=None) -> int:
    rclpy.init(args=argv if argv is not None else sys.argv)
    node = None
    rc, interrupted = 0, False
    try:
        node = Replay()
        rc = node.run()
    except UserError as exc:  # BagError included: one line, exit 2
        rclpy.logging.get_logger("replay").error(str(exc))
        rc = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
    finally:
        close_node(node)
        if node is not None and interrupted:  # logged once the node (and its /rosout publisher) is gone
            try:
                rclpy.logging.get_logger("replay").info(f"interrupted: published {node.published} messages")
            except KeyboardInterrupt:  # a late SIGINT, see close_node
                pass
    return rc


if __name__ == "__main__":
    sys.exit(main())
