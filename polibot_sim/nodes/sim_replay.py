"""The simulator's replay-driven mode (``drive_source:=joint_states``, the live form of the paper's validation, 3.2).

The sprockets turn as a replayed bag's encoders did: the speed over each control period is the increment of the
encoder *angles* on ``drive_topic`` over that period, interpolated at its ends (velocities when a message has no
positions), exactly as the offline :mod:`polibot_sim.validation.replay_sim`; /cmd_vel and /motors/pwm are not
subscribed.  The node waits for the first valid fix (status >= 0) on ``init_fix_topic`` and the IMU heading at it
on ``init_imu_topic``, then builds the twin at that heading with its primary antenna exactly at that fix
(``initial_pose.*`` and ``origin.*`` are not used), so simulated and measured fixes share the ENU origin of the
first field fix.  Time is the replayed /clock: a period is stepped only when the clock has reached its end and
the encoder sample at or after its end has arrived, so the twin never runs ahead of the replay (the node
publishes no /clock of its own).  Encoders silent for ``drive_timeout`` s of replayed clock (and for
:data:`ENCODER_WAIT` s of wall time: on a loaded machine the replayed clock, a shallow queue whose newest message
wins, runs ahead of the queued encoder messages) stop the sprockets until samples come again.  A fitted model's
physical effects are built in, its measurement effects are not applied.  ``~/reset`` re-arms the start at the next
valid fix; so does the replayed clock going back (a looped replay).  The non-ROS logic is in
:mod:`polibot_sim.validation.live`.
"""
from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState, NavSatFix

from ..physics.core import Twin
from ..sensors import SensorSuite
from ..terrain.vineyard import node_ground
from ..validation.live import FixInitialiser, SprocketSpeedEstimator, stamp_seconds, world_origin_for
from . import running
from .sim_outputs import DiagnosticsTimer

# The replayed topics, reliable and deep (the burst that queues while the twin is built at the first fix, or while
# a loaded machine starves this process, must not be lost): 20000 encoder messages are 133 s of a 50 Hz topic
# replayed at 3x.
REPLAYED = QoSProfile(depth=20000, reliability=ReliabilityPolicy.RELIABLE)
ENCODER_WAIT = 2.0  # s wall without an encoder sample before the replayed encoders count as silent
MAX_CALLBACKS_REPLAY = 400  # callbacks served before each burst of steps
MAX_STEPS_REPLAY = 20  # control periods stepped between two services of the callbacks
SPROCKET_JOINTS = ("left_sprocket_joint", "right_sprocket_joint")


def _stamp_s(stamp) -> float:
    return stamp_seconds(stamp.sec, stamp.nanosec)


class ReplayMode:
    def __init__(self, node):
        self.node, p = node, node.p
        self.estimator = SprocketSpeedEstimator()
        self.clock_latest = -math.inf  # newest replayed /clock, s
        self.t0 = None  # bag time of the twin's start (the first valid fix); None until initialised
        self.k_replay = 0  # control periods stepped since t0
        self.counts = {"joint_states": 0, "joint_states_unusable": 0, "drive_stopped_periods": 0,
                       "clock_jumps_back": 0, "starts": 0}
        self._js_wall = -math.inf  # wall time of the newest usable encoder sample
        self._stopped = False
        self._rearm, self._pending_init, self._init_subs = False, None, []
        node.create_subscription(JointState, p["drive_topic"], lambda m: node.guard(self._on_joint_state, m),
                                 REPLAYED)
        node.create_subscription(Clock, "/clock", lambda m: node.guard(self._on_clock, m), QoSProfile(depth=100))
        self._arm_init()

    def describe(self) -> str:
        p = self.node.p
        return (f"driven by the encoder angles on {p['drive_topic']} (ignoring /cmd_vel and /motors/pwm), following "
                f"the replayed /clock; waiting for the first valid fix on {p['init_fix_topic']} and the heading on "
                f"{p['init_imu_topic']}")

    def _arm_init(self) -> None:
        """(Re)start waiting for the first valid fix and the IMU heading at it."""
        n = self.node
        for sub in self._init_subs:
            n.destroy_subscription(sub)
        self.initialiser = FixInitialiser()
        self.t0, self._pending_init, self._rearm = None, None, False
        self._init_subs = [
            n.create_subscription(NavSatFix, n.p["init_fix_topic"], lambda m: n.guard(self._on_init_fix, m),
                                  REPLAYED),
            n.create_subscription(Imu, n.p["init_imu_topic"], lambda m: n.guard(self._on_init_imu, m), REPLAYED)]

    # ------------------------------------------------------------------ inputs
    def _on_init_fix(self, m: NavSatFix) -> None:
        if self._pending_init is None and self.t0 is None:
            self._pending_init = self.initialiser.add_fix(_stamp_s(m.header.stamp), m.latitude, m.longitude,
                                                          m.altitude, int(m.status.status))

    def _on_init_imu(self, m: Imu) -> None:
        if self._pending_init is None and self.t0 is None:
            o = m.orientation
            self._pending_init = self.initialiser.add_imu(_stamp_s(m.header.stamp), (o.w, o.x, o.y, o.z),
                                                          float(m.orientation_covariance[0]))

    def _on_joint_state(self, m: JointState) -> None:
        self.counts["joint_states"] += 1
        names = list(m.name)
        try:
            il, ir = (names.index(j) for j in SPROCKET_JOINTS)
        except ValueError:
            self.counts["joint_states_unusable"] += 1
            return
        pos = (m.position[il], m.position[ir]) if len(m.position) == len(names) else None
        vel = (m.velocity[il], m.velocity[ir]) if len(m.velocity) == len(names) else None
        if self.estimator.add(_stamp_s(m.header.stamp), pos, vel):
            self._js_wall = time.monotonic()
        else:
            self.counts["joint_states_unusable"] += 1

    def _on_clock(self, m: Clock) -> None:
        t = _stamp_s(m.clock)
        if t < self.clock_latest - 1.0:  # the replay started again (loop): so does the validation run
            self.counts["clock_jumps_back"] += 1
            self.node.get_logger().warning(f"the replayed clock went back from {self.clock_latest:.2f} s to "
                                           f"{t:.2f} s: restarting at the next valid fix")
            self.estimator = SprocketSpeedEstimator()
            self._rearm = True
            self.clock_latest = t
        self.clock_latest = max(self.clock_latest, t)

    # ------------------------------------------------------------------ the node's hooks
    def reset(self) -> str:
        self._rearm = True
        return ("joint_states mode: re-armed; the twin restarts at the next valid fix on "
                f"{self.node.p['init_fix_topic']}")

    def repace(self) -> None:
        """real_time_factor is not used: the replayed clock sets the pace."""

    def set_cmd_timeout(self, timeout: float) -> None:
        """No commands in this mode."""

    def diagnosis(self, rtf: float) -> tuple[str, int, dict]:
        n = self.node
        msg = f"real-time factor {rtf:.2f}x (following the replayed clock"
        values = {}
        if self.t0 is None:
            msg += f"; waiting for the first valid fix on {n.p['init_fix_topic']})"
        else:
            lag = self.clock_latest - n.now
            msg += (f", {lag:.2f} s behind it; {self.counts['joint_states']} encoder messages, "
                    f"{self.counts['joint_states_unusable']} unusable)")
            values["clock_lag_s"] = f"{lag:.3f}"
        values.update({"drive_source": "joint_states", **{k: str(v) for k, v in self.counts.items()}})
        return msg, DiagnosticStatus.OK, values

    # ------------------------------------------------------------------ start and steps
    def _start_from(self, st) -> None:
        """The paper's initial state: the twin at the IMU heading, its antenna at the first valid fix."""
        from ..validation.validate import model_effects  # a fitted model's effects, as the offline validation

        n, p = self.node, self.node.p
        effects = model_effects(n.cfg)
        if any(e.kind != "physical" for e in effects):
            n.get_logger().warning("the model's measurement effects are applied by the offline validation only; "
                                   "the published sensors here do not include them")
        n.twin = Twin(n.cfg, terrain=node_ground(p["terrain"], p["world"]), suspension=p["suspension"],
                      start=(None, st.yaw0, None),
                      effects=[e for e in effects if e.kind == "physical"], soil=p["soil"])
        origin = world_origin_for(st.fix, n.twin.sensor("gps_pos"))
        n.sensors = SensorSuite(n.twin, n.cfg, noise=p["noise"], seed=p["seed"], origin=origin)
        n.out.use(n.sensors)
        self.t0 = n.t_offset = st.t0
        n.k = self.k_replay = 0
        self.counts["starts"] += 1
        for sub in self._init_subs:  # no more need of the replayed fixes and IMU
            n.destroy_subscription(sub)
        self._init_subs = []
        n.publish()  # the sensors at t0 (every schedule is due at k = 0)
        n.get_logger().info(
            f"started at the first valid fix: bag time {st.t0:.3f} s, lat {st.fix[0]:.8f} lon {st.fix[1]:.8f} "
            f"alt {st.fix[2]:.2f}, IMU heading {math.degrees(st.yaw0):.2f} deg")

    def _speeds(self):
        """The sprocket speeds of the next control period, or None when it cannot be stepped yet."""
        n = self.node
        ta = self.t0 + n.period * float(self.k_replay)
        tb = self.t0 + n.period * float(self.k_replay + 1)
        if tb > self.clock_latest + 1e-9:  # never ahead of the replayed clock
            return None
        sp = self.estimator.period_speed(self.t0, n.period, self.k_replay)  # the offline's arithmetic
        if sp is not None:
            if self._stopped:
                self._stopped = False
                n.get_logger().info(f"encoder samples again at bag time {ta:.2f} s")
            return sp
        # the encoders are behind the clock: wait for them, unless they have been silent too long
        if (self.clock_latest - max(self.estimator.latest, ta) > n.p["drive_timeout"]
                and time.monotonic() - self._js_wall > ENCODER_WAIT):
            if not self._stopped:
                self._stopped = True
                n.get_logger().warning(
                    f"no encoder sample on {n.p['drive_topic']} after bag time {self.estimator.latest:.2f} s "
                    f"(clock {self.clock_latest:.2f} s): sprockets stopped until samples come again")
            self.counts["drive_stopped_periods"] += 1
            return (0.0, 0.0)
        return None

    def step(self, speeds) -> None:
        """One control period driven by the replayed encoder speeds, then the sensors that are due."""
        n = self.node
        n.twin.set_sprocket_speed(float(speeds[0]), float(speeds[1]))
        n.twin.step()
        n.k += 1
        self.k_replay += 1
        n.publish()

    def run(self, executor) -> None:
        """Serve the callbacks, then step as far as the replayed clock and encoders allow."""
        n = self.node
        diag = DiagnosticsTimer(n)
        while running():
            n.serve(executor, MAX_CALLBACKS_REPLAY)
            if self._rearm:
                self._arm_init()
            if self._pending_init is not None and self.t0 is None:
                self._start_from(self._pending_init)
                diag.restart()
            steps = 0
            while self.t0 is not None and steps < MAX_STEPS_REPLAY:
                sp = self._speeds()
                if sp is None:
                    break
                self.step(sp)
                steps += 1
            if steps == 0:
                executor.spin_once(timeout_sec=0.01)  # nothing to step: wait for data
            diag.tick()
