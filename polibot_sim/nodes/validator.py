"""The ``validator`` node: the paper's validation metrics (E, E_p, E_psi; Section 3.2.2) live, measured vs simulated.

    ros2 run polibot_sim validator --ros-args -p output:=/tmp/metrics.json
    python -m polibot_sim.nodes.validator --ros-args -p end_timeout:=3.0

It pairs the measured ``/field/gps/fix`` and ``/field/imu/data`` with the simulated ``/gps/fix`` and
``/imu/data`` by header stamp (:class:`polibot_sim.validation.live.LiveMetrics`, the numbers of
``polibot-sim validate``) and publishes ``/validation/metrics`` (``diagnostic_msgs/DiagnosticArray``).  At the
end it writes ``output`` (JSON, atomically) and exits 0 (complete), 3 (messages lost: not the bag's metrics)
or 1 (nothing paired).  Outputs, end conditions, loss accounting: docs/design.md, "nodes.validator".
"""
from __future__ import annotations

if __name__ == "__main__":  # before the heavy imports: a SIGINT while they run is a shutdown request as well
    from polibot_sim.nodes import STOP
    STOP.install()

import json
import math
import sys
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, NavSatFix

try:  # the C++ event queue: the IMU topics come at 100 Hz times the replay rate, twice
    from rclpy.experimental import EventsExecutor as _Executor
except ImportError:  # pragma: no cover - older rclpy
    _Executor = SingleThreadedExecutor

from ..common import atomic_write
from ..errors import UserError
from ..validation.live import LiveMetrics, stamp_seconds
from ..validation.validate import json_safe
from . import close_node, declare_params, init_ros, running

STATUS_NAME = "polibot_sim validator"
KEYS = ("E", "E_p", "E_psi_deg", "samples_used", "samples_excluded_near_origin", "d_mea_m", "gps_pairs",
        "imu_pairs", "t_first", "t_last")
PARAMS: dict[str, tuple] = {
    "measured_fix_topic": ("/field/gps/fix", "measured primary-antenna fixes (sensor_msgs/NavSatFix)"),
    "measured_imu_topic": ("/field/imu/data", "measured IMU (sensor_msgs/Imu): the heading"),
    "sim_fix_topic": ("/gps/fix", "simulated primary-antenna fixes"),
    "sim_imu_topic": ("/imu/data", "simulated IMU"),
    "output": ("", "JSON file for the final values (written atomically); empty = none"),
    "end_timeout": (3.0, "wall s without a measured message after which the run is over"),
    "replay_node": ("replay", "name of the replay node: its leaving the graph ends the run (empty = not watched)"),
    "settle": (10.0, "once the run is over: wall s without simulated data after which the validator stops waiting "
                     "for the simulation to reach the last measured fix"),
    "replay_counts_topic": ("/replay/counts", "the replay's announced message counts per topic (empty = not used)"),
    "reliability": ("reliable", "QoS of the four subscriptions: 'reliable' (matches reliable publishers only, as the "
                                "replay and simulator nodes; nothing lost) or 'best_effort' (matches any publisher, "
                                "e.g. ros2 bag play of sensor-data topics; losses are then counted, not prevented)"),
    "start_timeout": (0.0, "wall s to wait for the first measured message (0 = for ever)"),
    "publish_period": (1.0, "wall s between /validation/metrics messages"),
    "exit_when_done": (True, "exit when the run is over (false: stay up, publishing the final values)"),
}
# Messages each subscription can hold (the middleware acknowledges them; the callbacks may come much later):
# on a loaded machine the validator can be starved for many seconds; 20000 IMU messages are 67 s of a 100 Hz
# topic replayed at 3x, more than the bundled bags hold.
DEPTH = 20000
RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
SETTLE_MAX = 12  # times settle: the longest wait for the simulation to reach the last measured fix


class StampGaps:
    """Samples missed on an evenly stamped topic (the simulator's): a step between consecutive stamps over
    1.5 times the usual spacing (the median of the first :attr:`LEARN` steps) counts ``round(step / spacing) - 1``.
    A stamp at or before the last one (a restart) starts over."""

    LEARN = 20

    def __init__(self):
        self.last: float | None = None
        self.steps: list[float] = []
        self.spacing: float | None = None
        self.missed = 0

    def add(self, t: float) -> None:
        if self.last is not None and t > self.last:
            step = t - self.last
            if self.spacing is None:
                self.steps.append(step)
                if len(self.steps) == self.LEARN:
                    self.spacing = sorted(self.steps)[self.LEARN // 2]
                    self.missed += sum(round(d / self.spacing) - 1 for d in self.steps if d > 1.5 * self.spacing)
            elif step > 1.5 * self.spacing:
                self.missed += round(step / self.spacing) - 1
        elif self.last is not None:
            self.steps, self.spacing = [], None
        self.last = t


def _t(stamp) -> float:
    return stamp_seconds(stamp.sec, stamp.nanosec)


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.6g}"
    return str(v)


def write_json_atomic(path: str | Path, data: dict) -> None:
    """Write *data* as JSON to *path* atomically (:func:`polibot_sim.common.atomic_write`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(json_safe(data), indent=2, sort_keys=True) + "\n")


class Validator(Node):
    def __init__(self):
        super().__init__("validator")
        p = declare_params(self, PARAMS)
        if not p["publish_period"] > 0 or not p["end_timeout"] > 0 or not p["settle"] > 0:
            raise ValueError("publish_period, end_timeout and settle must be > 0")
        if p["reliability"] not in RELIABILITY:
            raise ValueError(f"reliability = {p['reliability']!r}; expected one of {tuple(RELIABILITY)}")
        self.p = p
        self.lm = LiveMetrics()
        self.counts = {"measured_fix": 0, "measured_imu": 0, "sim_fix": 0, "sim_imu": 0}
        self.t_start = time.monotonic()
        self.last_measured = None  # wall time of the newest measured message
        self.last_sim = None
        self.replay_seen = False
        self.over_since = None  # wall time the run was found over
        self.end_reason = ""
        self.finish_reason: str | None = None  # set when the run is over; the main loop then finishes
        self.done = False
        self.result: dict = self.lm.compute()
        self.gaps = {p[f"{k}_topic"]: StampGaps() for k in ("sim_fix", "sim_imu")}
        self.announced: dict[str, int] = {}  # topic -> messages the replay published (or will, this pass)
        self.callbacks = 0
        deep = QoSProfile(depth=DEPTH, reliability=RELIABILITY[p["reliability"]])
        self.create_subscription(NavSatFix, p["measured_fix_topic"], self._on_fix(True), deep)
        self.create_subscription(Imu, p["measured_imu_topic"], self._on_imu(True), deep)
        self.create_subscription(NavSatFix, p["sim_fix_topic"], self._on_fix(False), deep)
        self.create_subscription(Imu, p["sim_imu_topic"], self._on_imu(False), deep)
        if p["replay_counts_topic"]:
            self.create_subscription(DiagnosticArray, p["replay_counts_topic"], self._on_counts, QoSProfile(
                depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.pub = self.create_publisher(DiagnosticArray, "/validation/metrics", QoSProfile(depth=10))
        self.create_timer(p["publish_period"], self._publish_tick)
        self.create_timer(0.2, self._check_end)
        self.get_logger().info(
            f"validator: measured {p['measured_fix_topic']}, {p['measured_imu_topic']}; simulated "
            f"{p['sim_fix_topic']}, {p['sim_imu_topic']}; end after {p['end_timeout']:g} s without measured data"
            + (f" or when '{p['replay_node']}' exits" if p["replay_node"] else "")
            + (f"; output {p['output']}" if p["output"] else ""))

    # ------------------------------------------------------------------ inputs
    def _on_fix(self, measured: bool):
        add = self.lm.add_measured_fix if measured else self.lm.add_sim_fix
        key = "measured_fix" if measured else "sim_fix"
        gaps = self.gaps.get(self.p[f"{key}_topic"])

        def cb(m: NavSatFix):
            self.counts[key] += 1
            self._seen(measured, gaps, m.header.stamp)
            add(_t(m.header.stamp), m.latitude, m.longitude, m.altitude, int(m.status.status))
        return cb

    def _on_imu(self, measured: bool):
        add = self.lm.add_measured_imu if measured else self.lm.add_sim_imu
        key = "measured_imu" if measured else "sim_imu"
        gaps = self.gaps.get(self.p[f"{key}_topic"])

        def cb(m: Imu):
            self.counts[key] += 1
            self._seen(measured, gaps, m.header.stamp)
            o = m.orientation
            add(_t(m.header.stamp), (o.w, o.x, o.y, o.z), float(m.orientation_covariance[0]))
        return cb

    def _on_counts(self, m: DiagnosticArray) -> None:
        self.callbacks += 1
        for st in m.status:
            for kv in st.values:
                if kv.key.startswith("/") and kv.value.isdigit():
                    self.announced[kv.key] = int(kv.value)

    def lost(self) -> dict[str, int]:
        """Messages missed per topic: the shortfall against the replay's counts (measured), the gaps in the stamps
        (simulated), and the measured fixes after the simulation's last one (never paired)."""
        got = {self.p[f"{k}_topic"]: n for k, n in self.counts.items()}
        out = {t: self.announced[t] - got[t] for t in got if t in self.announced and self.announced[t] > got[t]}
        out |= {t: g.missed for t, g in self.gaps.items() if g.missed}
        unreached = self.result.get("measured_fixes_after_sim", 0)
        if unreached:
            out["measured fixes after the simulation's end"] = unreached
        return out

    def _seen(self, measured: bool, gaps: StampGaps | None, stamp) -> None:
        self.callbacks += 1
        if gaps is not None:
            gaps.add(_t(stamp))
        now = time.monotonic()
        if measured:
            self.last_measured = now
        else:
            self.last_sim = now

    # ------------------------------------------------------------------ outputs
    def _status(self, state: str) -> DiagnosticStatus:
        r = self.result
        lost = self.lost()
        if r["gps_pairs"] or r["imu_pairs"]:
            level = DiagnosticStatus.WARN if lost else DiagnosticStatus.OK
            msg = (f"E {r['E']:.2f} %, E_p {r['E_p']:.2f} %, E_psi {r['E_psi_deg']:.2f} deg "
                   f"({r['samples_used']} samples)")
            if state == "done":
                msg = "final: " + msg
            if lost:
                msg += "; INCOMPLETE, not the bag's metrics: missed " + _lost_text(lost)
        else:
            level = DiagnosticStatus.WARN
            msg = ("no paired samples: " + ("no measured data yet" if self.last_measured is None else
                                            "no simulated data in the measured span yet"))
        st = DiagnosticStatus(level=level, name=STATUS_NAME, message=msg, hardware_id="polibot_twin")
        st.values = [KeyValue(key=k, value=_fmt(r[k])) for k in KEYS] + [KeyValue(key="state", value=state)]
        return st

    def publish(self, state: str) -> None:
        arr = DiagnosticArray(status=[self._status(state)])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub.publish(arr)

    def _publish_tick(self) -> None:
        if self.done:
            self.publish("done")
            return
        self.result = self.lm.compute()
        self.publish("running" if self.last_measured is not None else "waiting")

    # ------------------------------------------------------------------ end of the run
    def _check_end(self) -> None:
        if self.done or self.finish_reason is not None:
            return
        now = time.monotonic()
        if self.last_measured is None:
            if self.p["start_timeout"] > 0 and now - self.t_start > self.p["start_timeout"]:
                self.finish_reason = f"no measured message within {self.p['start_timeout']:g} s"
            return
        if self.over_since is None:
            if self.p["replay_node"]:
                if self.p["replay_node"] in self.get_node_names():
                    self.replay_seen = True
                elif self.replay_seen:
                    self.over_since, self.end_reason = now, f"the '{self.p['replay_node']}' node exited"
            if self.over_since is None and now - self.last_measured >= self.p["end_timeout"]:
                self.over_since = now
                self.end_reason = f"no measured message for {self.p['end_timeout']:g} s"
            if self.over_since is None:
                return
        # over: wait for the simulation to reach the last measured fix while it keeps coming (a loaded machine
        # can hold it back for seconds); the main loop then handles what is queued and finishes
        mea_t, sim_t = self.lm.mea_fix.t, self.lm.sim_fix.t
        caught_up = bool(mea_t) and bool(sim_t) and sim_t[-1] >= mea_t[-1] - 1e-6
        sim_quiet = now - max(self.over_since, self.last_sim or 0.0) >= self.p["settle"]
        if caught_up or sim_quiet or now - self.over_since >= SETTLE_MAX * self.p["settle"]:
            self.finish_reason = self.end_reason

    def finish(self, reason: str) -> None:
        self.done = True
        self.result = self.lm.compute()
        r = self.result
        lost = self.lost()
        out = {**r, **{f"{k}_messages": v for k, v in self.counts.items()}, "end_reason": reason,
               "lost_messages": lost, "complete": not lost, "replay_announced": dict(self.announced)}
        line = (f"validator: final (run over: {reason}): E = {_fmt(r['E'])} %, E_p = {_fmt(r['E_p'])} %, "
                f"E_psi = {_fmt(r['E_psi_deg'])} deg (d_mea {_fmt(r['d_mea_m'])} m; {r['samples_used']} samples "
                f"used, {r['samples_excluded_near_origin']} within {r['ep_min_radius_m']:g} m of the origin "
                "left out; "
                f"{r['gps_pairs']} fix and {r['imu_pairs']} IMU pairs)")
        if lost:
            line += "; INCOMPLETE, these are not the bag's metrics: missed " + _lost_text(lost)
        print(line, flush=True)
        self.get_logger().info(line)
        if self.p["output"]:
            write_json_atomic(self.p["output"], out)
            self.get_logger().info(f"wrote {self.p['output']}")
        self.publish("done")

    def drain(self, executor, limit: int = 100_000) -> None:
        """Handle every message already queued (a starved validator may be seconds behind its subscriptions)."""
        for _ in range(limit):
            seen = self.callbacks
            executor.spin_once(timeout_sec=0.0)
            if self.callbacks == seen:
                return

    @property
    def ok(self) -> bool:
        return bool(self.result["gps_pairs"] or self.result["imu_pairs"])

    @property
    def exit_status(self) -> int:
        return 1 if not self.ok else (3 if self.lost() else 0)


def _lost_text(lost: dict) -> str:
    return ", ".join(f"{n} on {t}" if t.startswith("/") else f"{n} {t}" for t, n in lost.items())


def main(argv=None) -> int:
    init_ros(argv)
    node = None
    rc = 0
    try:
        node = Validator()
        executor = _Executor()
        executor.add_node(node)
        while running() and not (node.done and node.p["exit_when_done"]):
            executor.spin_once(timeout_sec=0.1)
            if node.finish_reason is not None and not node.done:
                node.drain(executor)  # what is still queued belongs to the run
                node.finish(node.finish_reason)
        if node.done:
            rc = node.exit_status
            t_end = time.monotonic() + 0.3  # let the final /validation/metrics leave
            while running() and time.monotonic() < t_end:
                executor.spin_once(timeout_sec=0.05)
    except (ValueError, UserError) as exc:
        print(f"validator: {exc}", file=sys.stderr)
        rc = 2
    finally:
        close_node(node)
    return rc


if __name__ == "__main__":
    sys.exit(main())
