"""The ``replay`` node: publishes a field bag's messages on their topics, with /clock from the bag.

    ros2 run polibot_sim replay --ros-args -p bag:=runs/straight -p rate:=2.0 -p prefix:=/field
    ros2 run polibot_sim replay --ros-args -p bag:=asphalt_turns     # a bag installed with the package
    python -m polibot_sim.nodes.replay --ros-args -p bag:=runs/straight -p rate:=0.0

Every message is published once per pass, as its stored CDR bytes, in recording-time order, on ``prefix +
topic``, reliable and deep enough that a slow subscriber misses nothing; ``rate`` paces it (0: as fast as
possible), ``wait_for`` holds the start until subscribers matched, ``~/counts`` announces what each pass
publishes.  Exit 0 when done, 1 when the subscribers never came, 2 for a bad bag.  Parameters, QoS and
clock: docs/design.md, "nodes.replay".
"""
from __future__ import annotations

if __name__ == "__main__":  # before the heavy imports: a SIGINT while they run is a shutdown request as well
    from polibot_sim.nodes import STOP
    STOP.install()

import importlib
import math
import sys
import time

import rclpy
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from ..bags.installed import resolve_bag
from ..bags.reader import BagSource
from ..errors import UserError
from . import STOP, close_node, declare_params, init_ros, running

PARAMS: dict[str, tuple] = {
    "bag": ("", "the bag to replay: a rosbag2 directory or an .mcap/.db3 file, or the name of a bag installed in "
                "the package's share folder (asphalt_turns, ...)"),
    "rate": (1.0, "playback speed: 1 = the bag's real time, 2 = twice as fast, 0 = as fast as possible"),
    "loop": (False, "replay the bag again and again (until Ctrl-C)"),
    "prefix": ("", "namespace put before every topic of the bag, e.g. /field (/clock is never prefixed)"),
    "start_delay": (0.0, "wall-clock seconds to wait after the publishers are made (and wait_for is met), before "
                         "the first message"),
    "wait_for": ("", "comma-separated topics (as published) whose publishers must have matched subscriptions before "
                     "the first message: TOPIC or TOPIC=N (at least N), e.g. /field/gps/fix=2,/clock"),
    "wait_timeout": (60.0, "wall s to wait for wait_for to be met, then exit 1 without publishing (0 = for ever)"),
    "exit_when_done": (True, "exit when the last pass is done (false: stay up until Ctrl-C)"),
    "publish_clock": (True, "publish /clock from the bag time"),
    "clock_rate": (100.0, "/clock messages per second of bag time (0 = one before every message)"),
}
FLUSH_S = 10.0  # s: at most this long for reliable subscribers to acknowledge (2 s was short on a loaded machine)
LINGER = 0.5  # s: after the last message, time for in-flight data to leave before the node is destroyed
BURST_S = 20.0  # s of wall time at the chosen rate that a topic's publisher keeps for slow subscribers
MIN_DEPTH, MAX_DEPTH = 100, 20000  # messages per topic kept by its publisher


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
        for n in ("rate", "start_delay", "clock_rate", "wait_timeout"):
            if not math.isfinite(p[n]) or p[n] < 0:
                raise UserError(f"parameter {n} must be a finite number >= 0, got {p[n]}")
        if not p["bag"]:
            raise UserError("no bag given: run with --ros-args -p bag:=PATH")
        prefix = str(p["prefix"]).strip().rstrip("/")
        if prefix and not prefix.startswith("/"):
            prefix = "/" + prefix
        self.p, self.prefix = p, prefix
        # a path, or the name of a bag installed in the share folder (bags.installed.resolve_bag); BagError and
        # UserError: the caller logs it and exits 2
        self.source = BagSource(resolve_bag(p["bag"]))
        self.offset_ns = self.source.epoch_offset_ns
        self.pubs: dict[str, object] = {}
        self.skipped_topics: dict[str, str] = {}
        for topic, msgtype in sorted(self.source.topics.items()):
            cls = msg_class(msgtype)
            if cls is None:
                self.skipped_topics[topic] = msgtype
                self.get_logger().warning(f"{topic}: message type {msgtype} is unknown here; its messages are skipped")
                continue
            self.pubs[topic] = self.create_publisher(cls, prefix + topic, self._qos(topic))
        own_clock = "/clock" in self.source.topics and not prefix
        self.clock_pub = None
        if p["publish_clock"] and not own_clock:
            clock_depth = self._depth(p["clock_rate"] if p["clock_rate"] > 0 else 1000.0, None)
            self.clock_pub = self.create_publisher(Clock, "/clock", QoSProfile(
                depth=clock_depth, reliability=ReliabilityPolicy.RELIABLE))
        elif own_clock:
            self.get_logger().info("the bag has its own /clock: replaying it, generating none")
        self.counts_pub = self.create_publisher(DiagnosticArray, "~/counts", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.wait_for = self._parse_wait_for(p["wait_for"])
        self.published = 0
        self.passes = 0
        self.executor_ = SingleThreadedExecutor()
        self.executor_.add_node(self)
        counts = self.source.index_counts
        self.get_logger().info(
            f"bag {self.source.path} ({self.source.storage}, {sum(counts.values())} messages on {len(counts)} "
            f"topics), rate {p['rate']:g}, prefix '{prefix}', clock offset {self.offset_ns * 1e-9:.3f} s")

    def _depth(self, hz: float, count: int | None) -> int:
        """Messages a publisher keeps: BURST_S s of wall time at the chosen rate (all of them at rate 0)."""
        rate = self.p["rate"]
        want = count if (rate == 0 and count) else math.ceil(hz * max(rate, 1.0) * BURST_S)
        return int(min(MAX_DEPTH, max(MIN_DEPTH, want)))

    def _qos(self, topic: str) -> QoSProfile:
        count = self.source.index_counts.get(topic)
        span = ((self.source.end_ns - self.source.start_ns) * 1e-9 if self.source.start_ns is not None
                and self.source.end_ns is not None else 0.0)
        hz = count / span if count and span > 0 else 100.0  # unknown: as the fastest sensor (the IMU)
        durability = DurabilityPolicy.TRANSIENT_LOCAL if topic == "/tf_static" else DurabilityPolicy.VOLATILE
        return QoSProfile(depth=self._depth(hz, count), reliability=ReliabilityPolicy.RELIABLE, durability=durability)

    def _parse_wait_for(self, spec: str) -> dict:
        """``TOPIC[=N],...`` -> {publisher: N}; a topic this node does not publish is a UserError."""
        by_name = {pub.topic_name: pub for pub in list(self.pubs.values()) + [self.clock_pub] if pub is not None}
        out = {}
        for item in (s.strip() for s in str(spec).split(",")):
            if not item:
                continue
            topic, _, n = item.partition("=")
            topic = topic.strip()
            if topic not in by_name:
                raise UserError(f"parameter wait_for: {topic!r} is not a topic this replay publishes "
                                f"(it publishes {', '.join(sorted(by_name))})")
            try:
                out[by_name[topic]] = int(n) if n.strip() else 1
            except ValueError:
                raise UserError(f"parameter wait_for: {item!r}; expected TOPIC or TOPIC=N with N an integer") from None
        return out

    def wait_for_subscribers(self) -> bool:
        """Serve the node until every publisher of ``wait_for`` has its subscriptions; False on timeout."""
        if not self.wait_for:
            return True
        timeout = self.p["wait_timeout"]
        end = time.monotonic() + timeout if timeout > 0 else math.inf
        while running():
            short = {pub.topic_name: (pub.get_subscription_count(), n) for pub, n in self.wait_for.items()
                     if pub.get_subscription_count() < n}
            if not short:
                self.get_logger().info("subscribers matched: " + ", ".join(
                    f"{pub.topic_name} {pub.get_subscription_count()}" for pub in self.wait_for))
                return True
            if time.monotonic() >= end:
                self.get_logger().error(f"no start after {timeout:g} s: matched subscriptions " + ", ".join(
                    f"{t} {have} of {n}" for t, (have, n) in short.items()) + "; nothing published")
                return False
            self.executor_.spin_once(timeout_sec=0.05)
        return True

    def announce(self, state: str, counts: dict) -> None:
        """``~/counts``: messages per published topic (to come, or published), for the subscribers to check."""
        values = [KeyValue(key="state", value=state), KeyValue(key="pass", value=str(self.passes + 1))]
        values += [KeyValue(key=self.pubs[t].topic_name, value=str(n)) for t, n in sorted(counts.items())
                   if t in self.pubs]
        st = DiagnosticStatus(level=DiagnosticStatus.OK, name="polibot_sim replay", message=state,
                              hardware_id=str(self.source.path), values=values)
        self.counts_pub.publish(DiagnosticArray(status=[st]))

    def _sleep_until(self, wall: float) -> None:
        """Wait until time.monotonic() >= wall, serving the node's services meanwhile."""
        while running():
            left = wall - time.monotonic()
            if left <= 0:
                return
            self.executor_.spin_once(timeout_sec=min(left, 0.1))

    def run(self) -> int:
        if not self.wait_for_subscribers():
            return 1
        if self.p["start_delay"] > 0:
            self._sleep_until(time.monotonic() + self.p["start_delay"])
        while running():
            self._pass()
            if not self.p["loop"]:
                break
        if STOP.signal is not None:
            self.get_logger().info(f"interrupted: published {self.published} messages")
            return 0
        self.get_logger().info(f"published {self.published} messages")
        self._flush()
        if not self.p["exit_when_done"]:
            self.get_logger().info("done; staying up until Ctrl-C (exit_when_done is false)")
            while running():
                self.executor_.spin_once(timeout_sec=0.1)
        return 0

    def _pass(self) -> None:
        rate, clock_every = self.p["rate"], (1e9 / self.p["clock_rate"] if self.p["clock_rate"] > 0 else 0.0)
        n, skipped, per_topic = 0, 0, {}
        self.announce("starting", self.source.index_counts)
        wall0 = time.monotonic()
        t0 = last_clock = None
        for topic, _msgtype, stamp, data in self.source.messages():
            if not running():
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
        self.announce("published", per_topic)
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
        deadline = time.monotonic() + FLUSH_S
        unacked = []
        for pub in list(self.pubs.values()) + ([self.clock_pub] if self.clock_pub else []) + [self.counts_pub]:
            if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                left = max(0.0, deadline - time.monotonic())
                try:
                    if not pub.wait_for_all_acked(Duration(seconds=left)):
                        unacked.append(pub.topic_name)
                except RuntimeError:  # rclpy's RCLError (the middleware cannot wait) or InvalidHandle: best effort
                    pass
        if unacked:
            self.get_logger().warning(f"after {FLUSH_S:g} s, reliable subscribers had not acknowledged everything on "
                                      f"{', '.join(unacked)}; leaving anyway")
        self._sleep_until(time.monotonic() + LINGER)


def main(argv=None) -> int:
    init_ros(argv)
    node = None
    rc = 0
    try:
        node = Replay()
        rc = node.run()
    except UserError as exc:  # BagError included: one line, exit 2
        rclpy.logging.get_logger("replay").error(str(exc))
        rc = 2
    finally:
        close_node(node)
    return rc


if __name__ == "__main__":
    sys.exit(main())
