"""The ``simulator`` node: POLIBOT's hardware interface (shared/reference/interface.md) on the twin.

A thin adapter.  The physics is :class:`polibot_sim.physics.core.Twin`, the drive logic
:class:`polibot_sim.physics.drive.DriveController`, the sensors
:class:`polibot_sim.sensors.SensorSuite`; this module only turns messages into calls and readings into
messages.  One thread: the main loop runs one control period of the twin, then lets the executor
handle whatever arrived (``spin_once`` with a zero timeout), and when paced to the wall clock waits for
the next period inside ``spin_once`` too, so commands and services are served promptly at any
real-time factor.

Simulation time: starts at 0, advances one control period per step, keeps running through ``~/reset``
(the twin restarts, the clock does not jump back, so ``use_sim_time`` clients keep their buffers).

Replay-driven mode (``drive_source:=joint_states``, the live form of the paper's validation, 3.2): the
sprockets turn as a replayed bag's encoders did: the speed over each control period is the increment of
the encoder *angles* on ``drive_topic`` (default ``/field/joint_states``) over that period, interpolated
at its ends (velocities when a message has no positions), exactly as the offline
:mod:`polibot_sim.validation.replay_sim`; /cmd_vel and /motors/pwm are not subscribed.  The node waits for
the first valid fix (status >= 0) on ``init_fix_topic`` and the IMU heading at it on ``init_imu_topic``,
then builds the twin at that heading with its primary antenna exactly at that fix (the world frame's
geodetic origin is set so; ``initial_pose.*`` and ``origin.*`` are not used), so simulated and measured
fixes share the ENU origin of the first field fix.  Time is the replayed /clock (sim time = bag time, the
header stamps' base): a period is stepped only when the clock has reached its end and the encoder sample
at or after its end has arrived, so the twin never runs ahead of the replay (``real_time_factor`` is not
used; the node publishes no /clock of its own).  Encoders silent for ``drive_timeout`` s of replayed clock
(and for :data:`ENCODER_WAIT` s of wall time: on a loaded machine the replayed clock, a shallow queue whose
newest message wins, runs ahead of the queued encoder messages)
stop the sprockets until samples come again.  The twin's topics are published as usual, unprefixed.  The
terrain is the ``terrain`` parameter (set it as the bag needs: the offline validation takes it from the
bag's name); a fitted model's physical effects (its config's ``effects:``) are built in, its measurement
effects are not applied.
``~/reset`` re-arms the start at the next valid fix; so does the replayed clock going back (a looped
replay).  The non-ROS logic is in :mod:`polibot_sim.validation.live`.

Run: ``python -m polibot_sim.nodes.simulator --ros-args --params-file config/simulator.yaml``;
replay-driven: ``... --ros-args -p drive_source:=joint_states -p noise:=false`` beside
``replay --ros-args -p bag:=bags/asphalt_turns -p prefix:=/field``.
"""
from __future__ import annotations

if __name__ == "__main__":  # before the heavy imports: a SIGINT while they run is a shutdown request as well
    from polibot_sim.nodes import STOP
    STOP.install()

import math
import sys
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import SingleThreadedExecutor

try:  # a C++ event queue: spin_once(0) costs ~60 us here against ~450 us for the wait-set executor
    from rclpy.experimental import EventsExecutor as _Executor
except ImportError:  # pragma: no cover - older rclpy
    _Executor = SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu, JointState, NavSatFix, NavSatStatus
from std_msgs.msg import Float32MultiArray, Header
from std_srvs.srv import Trigger

from ..config import load_config
from ..errors import UserError
from . import close_node, declare_params, init_ros, running
from .description import DescriptionPublisher
from ..physics.core import Twin
from ..physics.drive import SPEED_CONTROLS, DriveController
from ..sensors import SensorSuite
from ..terrain.terrains import TRACK_START
from ..validation.live import FixInitialiser, SprocketSpeedEstimator, stamp_seconds, world_origin_for

RELIABLE = QoSProfile(depth=10)  # reliable, volatile, keep last 10
# The sensor topics: reliable, so that a reliable subscriber (the validator) misses nothing, while the best-effort
# (sensor-data) subscriptions of the robot's clients match them as well.  Deep, because a reliable writer's full
# history drops its oldest unacknowledged sample: with 1000, a validator starved for 2.5 s (load average 11 on
# 2 cores) lost 444 simulated IMU messages; 20000 are 50 s of the IMU at the replay-driven pace of 4x.
SENSORS = QoSProfile(depth=20000, reliability=ReliabilityPolicy.RELIABLE)
# joint_states mode: the replayed topics, reliable and deep (the burst that queues while the twin is built at the
# first fix, or while a loaded machine starves this process, must not be lost): 20000 encoder messages are 133 s
# of a 50 Hz topic replayed at 3x.
REPLAYED = QoSProfile(depth=20000, reliability=ReliabilityPolicy.RELIABLE)
ENCODER_WAIT = 2.0  # s wall without an encoder sample before the replayed encoders count as silent
MAX_WAIT = 0.1  # s wall: the longest wait inside spin_once, so a shutdown request is seen promptly

# name -> (default, description).  Defaults None are filled from the robot config.
PARAMS: dict[str, tuple] = {
    "config": ("", "robot config file (YAML with value/unit/source leaves); empty = the bundled config/polibot.yaml"),
    "terrain": ("flat", "terrain name accepted by polibot_sim.terrain.make_terrain: flat, strips, bump, ditch, step, "
                        "iso, slope, iso_a .. iso_h"),
    "suspension": ("unlocked", "suspension: 'unlocked' (swing arms free) or 'locked' (rigid)"),
    "initial_pose.x": (TRACK_START, "initial x of base_link in odom, m (the terrains place their features for "
                                    f"a start at {TRACK_START} m)"),
    "initial_pose.y": (0.0, "initial y of base_link in odom, m (height-field terrains are 2 m wide about y = 0)"),
    "initial_pose.yaw": (0.0, "initial heading, rad, ENU (0 = facing east, counter-clockwise positive)"),
    "origin.latitude": (None, "geodetic latitude of the odom/map origin, deg WGS84"),
    "origin.longitude": (None, "geodetic longitude of the odom/map origin, deg WGS84"),
    "origin.altitude": (None, "ellipsoidal height of the odom/map origin, m WGS84"),
    "noise": (True, "add the config's Gaussian sensor noise (false = exact physics values; encoders still quantise)"),
    "seed": (0, "seed of the sensor noise generator"),
    "rates.imu": (100.0, "/imu/data rate, Hz of simulation time (0 = off)"),
    "rates.gps": (10.0, "/gps/fix and /gps/aux/fix rate, Hz of simulation time (0 = off)"),
    "rates.joint_states": (50.0, "/joint_states rate, Hz of simulation time (0 = off)"),
    "rates.motors_current": (50.0, "/motors/current rate, Hz of simulation time (0 = off)"),
    "rates.battery": (10.0, "/battery rate, Hz of simulation time (0 = off)"),
    "rates.ground_truth": (50.0, "/ground_truth/odom rate, Hz of simulation time (0 = off)"),
    "rates.clock": (100.0, "/clock rate, Hz of simulation time (at most one per control period; 0 = off)"),
    "cmd_timeout": (0.5, "command watchdog, s (of the clock cmd_timeout_clock names): no /cmd_vel or /motors/pwm "
                         "for this long drives the motors to zero"),
    "cmd_timeout_clock": ("wall", "clock of the command watchdog: 'wall' (real time at any real_time_factor, as the "
                                  "robot's own watchdog) or 'sim' (simulation time)"),
    "cmd_vel_stamped": (False, "subscribe /cmd_vel as geometry_msgs/TwistStamped instead of Twist"),
    "speed_control": ("servo", "how /cmd_vel drives the tracks: 'pi' = the robot's PI speed loop giving a PWM duty "
                               "through the DC motor model; 'servo' = the twin's ideal sprocket speed servo"),
    "real_time_factor": (1.0, "simulation pace: 1 = wall clock, r > 0 = r times faster, 0 = as fast as possible"),
    "diagnostics_period": (5.0, "wall-clock seconds between real-time-factor log lines and /diagnostics messages"),
    "drive_source": ("commands", "what drives the sprockets: 'commands' (/cmd_vel, /motors/pwm) or 'joint_states' "
                                 "(a replayed bag's encoder angles on drive_topic, following the replayed /clock)"),
    "drive_topic": ("/field/joint_states", "joint_states mode: the replayed sensor_msgs/JointState to follow"),
    "init_fix_topic": ("/field/gps/fix", "joint_states mode: the replayed fixes; the first valid one (status >= 0) "
                                         "is the initial position and the geodetic origin"),
    "init_imu_topic": ("/field/imu/data", "joint_states mode: the replayed IMU; its heading at the first valid fix "
                                          "is the initial heading"),
    "drive_timeout": (0.25, "joint_states mode: s of replayed clock past the newest encoder sample after which the "
                            "sprockets are stopped rather than waited for"),
}
DRIVE_SOURCES = ("commands", "joint_states")
CMD_TIMEOUT_CLOCKS = ("wall", "sim")
POLL_INTERVAL = 0.002  # s wall: at real_time_factor 0, serve callbacks this often (a poll costs ~0.07 ms)
MAX_CALLBACKS_PER_PERIOD = 20
MAX_CALLBACKS_REPLAY = 400  # joint_states mode: callbacks served before each burst of steps
MAX_STEPS_REPLAY = 20  # joint_states mode: control periods stepped between two services of the callbacks
SPROCKET_JOINTS = ("left_sprocket_joint", "right_sprocket_joint")
ORIGIN_PARAMS = ("origin.latitude", "origin.longitude", "origin.altitude")
RUNTIME_PARAMS = {"real_time_factor", "cmd_timeout", "diagnostics_period"}
# The numeric parameters' ranges, checked once for both the start and set_parameters: name -> (test, expected).
RANGES = {
    "real_time_factor": (lambda v: v >= 0.0, ">= 0 (0 = as fast as possible)"),
    "cmd_timeout": (lambda v: v > 0.0, "> 0 s"),
    "diagnostics_period": (lambda v: v > 0.0, "> 0 s"),
    "drive_timeout": (lambda v: v > 0.0, "> 0 s"),
    "initial_pose.x": (lambda v: True, "(m)"),
    "initial_pose.y": (lambda v: True, "(m)"),
    "initial_pose.yaw": (lambda v: True, "(rad)"),
    "origin.latitude": (lambda v: -90.0 <= v <= 90.0, "in [-90, 90] deg"),
    "origin.longitude": (lambda v: -180.0 <= v <= 180.0, "in [-180, 180] deg"),
    "origin.altitude": (lambda v: True, "(m)"),
    **{f"rates.{k}": (lambda v: v >= 0.0, ">= 0 Hz (0 = off)") for k in
       ("imu", "gps", "joint_states", "motors_current", "battery", "ground_truth", "clock")},
}
# ~/reset: requests (and responses) queued per client before the middleware drops the oldest; rclpy's default
# is 10, which answered 22 of 300 asynchronous calls.  A client sending bursts needs as deep a queue of its own.
SERVICE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
PWM_SHOWN = 4  # values of a rejected /motors/pwm quoted in its warning


def check_param(name: str, value) -> str | None:
    """Why *value* is not allowed for parameter *name* (None when it is, or when the parameter has no range)."""
    if name not in RANGES:
        return None
    test, want = RANGES[name]
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and test(float(value)):
        return None
    return f"parameter {name} = {value!r}; expected a finite number {want}"


def _summary(values: list) -> str:
    """A message's values for a log line: all of them when few, else the count and the first few."""
    if len(values) <= PWM_SHOWN:
        return str(values)
    return f"{len(values)} values [{', '.join(f'{v:g}' for v in values[:PWM_SHOWN])}, ...]"


def _load_config(path: str):
    """The robot config of parameter ``config``; a file that cannot be read as one is a UserError."""
    try:
        return load_config(path or None)
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"parameter config = {path!r}: cannot read it as a robot config "
                        f"({type(exc).__name__}: {exc})") from None
    except UserError as exc:  # the loader's own word (not YAML, unknown key, out of range)
        raise UserError(f"parameter config = {path!r}: {exc}") from None


def to_stamp(t: float) -> Time:
    """Simulation time (s) to builtin_interfaces/Time."""
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class Schedule:
    """Fires at *rate* Hz on a clock advancing by *period*; the average rate is exact (not rounded to periods)."""

    def __init__(self, rate: float, period: float):
        self.every = (1.0 / (rate * period)) if rate > 0 else math.inf
        self.next = 0.0

    def due(self, k: int) -> bool:
        if k + 1e-9 < self.next or self.every == math.inf:
            return False
        self.next += self.every
        if self.next <= k:  # slower than the periods can give: no backlog
            self.next = k + self.every
        return True


class Simulator(Node):
    def __init__(self):
        super().__init__("simulator")
        # the config first: the geodetic origin's defaults come from it
        p = declare_params(self, {"config": PARAMS["config"]}, runtime=RUNTIME_PARAMS)
        cfg = _load_config(p["config"])
        p |= declare_params(self, {k: v for k, v in PARAMS.items() if k != "config"}, runtime=RUNTIME_PARAMS,
                            defaults=dict(zip(ORIGIN_PARAMS, cfg["sensors.geodetic_origin"])))
        if p["speed_control"] not in SPEED_CONTROLS:
            raise UserError(f"parameter speed_control = {p['speed_control']!r}; expected one of {SPEED_CONTROLS}")
        if p["suspension"] not in ("locked", "unlocked"):
            raise UserError(f"parameter suspension = {p['suspension']!r}; expected 'locked' or 'unlocked'")
        for name, value in p.items():  # the same check as set_parameters
            if (why := check_param(name, value)) is not None:
                raise UserError(why)
        if p["drive_source"] not in DRIVE_SOURCES:
            raise UserError(f"parameter drive_source = {p['drive_source']!r}; expected one of {DRIVE_SOURCES}")
        if p["cmd_timeout_clock"] not in CMD_TIMEOUT_CLOCKS:
            raise UserError(f"parameter cmd_timeout_clock = {p['cmd_timeout_clock']!r}; expected one of "
                            f"{CMD_TIMEOUT_CLOCKS}")
        self.cmd_wall_clock = p["cmd_timeout_clock"] == "wall"
        self.cfg, self.p = cfg, p
        self.replay_mode = p["drive_source"] == "joint_states"
        self.twin = Twin(cfg, terrain=p["terrain"], suspension=p["suspension"],
                         start=(float(p["initial_pose.x"]), float(p["initial_pose.yaw"]), None))
        # The core's start has no y (the terrains are extruded along y): shift the initial state.
        self.twin.info.initial_qpos[1] += float(p["initial_pose.y"])
        self.twin.reset()
        origin = (p["origin.latitude"], p["origin.longitude"], p["origin.altitude"])
        self.sensors = SensorSuite(self.twin, cfg, noise=p["noise"], seed=p["seed"], origin=origin)
        self.drive = DriveController.from_config(cfg, p["cmd_timeout"], p["speed_control"])
        self.period = self.twin.control_period
        self.k = 0  # control periods since start (not reset by ~/reset)
        self.t_offset = 0.0  # simulation time at the last reset
        self.rtf_target = float(p["real_time_factor"])
        self.diag_period = float(p["diagnostics_period"])
        self.counts = {"cmd_vel_rejected": 0, "pwm_rejected": 0, "pwm_clamped": 0, "callback_errors": 0}
        self._clamp_logged = False
        self.callbacks = 0  # of ours (commands, reset) served so far
        self._pace_reset = True

        r = {k.split(".", 1)[1]: float(v) for k, v in p.items() if k.startswith("rates.")}
        if self.replay_mode:
            r["clock"] = 0.0  # the replay owns /clock
        self.rates = r
        self.sched = {k: Schedule(v, self.period) for k, v in r.items()}
        sd = SENSORS
        self.pub_imu = self.create_publisher(Imu, "/imu/data", sd)
        self.pub_fix = self.create_publisher(NavSatFix, "/gps/fix", sd)
        self.pub_aux = self.create_publisher(NavSatFix, "/gps/aux/fix", sd)
        self.pub_js = self.create_publisher(JointState, "/joint_states", sd)
        self.pub_cur = self.create_publisher(Float32MultiArray, "/motors/current", sd)
        self.pub_bat = self.create_publisher(BatteryState, "/battery", sd)
        self.pub_gt = self.create_publisher(Odometry, "/ground_truth/odom", RELIABLE)
        self.pub_clock = self.create_publisher(Clock, "/clock", RELIABLE)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE)
        # /robot_description (transient local) and, where tf2_msgs is installed, /tf and /tf_static
        self.description = DescriptionPublisher(self, self.twin.model, self.sensors.joint_names)
        if self.replay_mode:
            self._init_replay_mode()
        elif p["cmd_vel_stamped"]:
            self.create_subscription(TwistStamped, "/cmd_vel", lambda m: self._guard(self._on_twist, m.twist),
                                     RELIABLE)
        else:
            self.create_subscription(Twist, "/cmd_vel", lambda m: self._guard(self._on_twist, m), RELIABLE)
        if not self.replay_mode:
            self.create_subscription(Float32MultiArray, "/motors/pwm", lambda m: self._guard(self._on_pwm, m),
                                     RELIABLE)
        self.create_service(Trigger, "~/reset", self._on_reset, qos_profile=SERVICE_QOS)
        self.add_on_set_parameters_callback(self._on_params)
        self._init_messages()
        drive = (f"driven by the encoder angles on {p['drive_topic']} (ignoring /cmd_vel and /motors/pwm), following "
                 f"the replayed /clock; waiting for the first valid fix on {p['init_fix_topic']} and the heading on "
                 f"{p['init_imu_topic']}" if self.replay_mode else
                 f"speed control {p['speed_control']}, real-time factor "
                 f"{'max' if self.rtf_target == 0 else self.rtf_target}")
        self.get_logger().info(
            f"simulator: terrain {self.twin.terrain.name} ({self.twin.terrain.description}), suspension "
            f"{p['suspension']}, noise {p['noise']}, {drive}, control period {self.period * 1e3:g} ms")

    # ------------------------------------------------------------------ time
    @property
    def now(self) -> float:
        """Simulation time, s (monotonic across resets)."""
        return self.t_offset + self.twin.time

    def cmd_clock(self) -> float:
        """The command watchdog's clock, s: the wall clock (monotonic) or simulation time (cmd_timeout_clock)."""
        return time.monotonic() if self.cmd_wall_clock else self.now

    # ------------------------------------------------------------------ inputs
    def _guard(self, fn, msg) -> None:
        self.callbacks += 1
        try:
            fn(msg)
        except Exception as exc:  # noqa: BLE001 - the node never dies on a message
            self.counts["callback_errors"] += 1
            self.get_logger().error(f"error handling a message ({type(exc).__name__}: {exc}); ignored")

    def _on_twist(self, m: Twist) -> None:
        vals = (m.linear.x, m.linear.y, m.linear.z, m.angular.x, m.angular.y, m.angular.z)
        if not all(math.isfinite(v) for v in vals):
            self.counts["cmd_vel_rejected"] += 1
            self.get_logger().warning(f"/cmd_vel rejected: non-finite value in linear {vals[:3]} angular {vals[3:]}; "
                                      "keeping the last valid command", throttle_duration_sec=1.0)
            return
        self.drive.set_velocity(m.linear.x, m.angular.z, self.cmd_clock())

    def _on_pwm(self, m: Float32MultiArray) -> None:
        d = list(m.data)
        if len(d) != 2 or not all(math.isfinite(v) for v in d):
            self.counts["pwm_rejected"] += 1
            why = f"expected 2 values [left, right], got {len(d)}" if len(d) != 2 else "non-finite value"
            self.get_logger().warning(f"/motors/pwm rejected: {why}: {_summary(d)}", throttle_duration_sec=1.0)
            return
        if any(abs(v) > 1.0 for v in d):
            self.counts["pwm_clamped"] += 1
            if not self._clamp_logged:
                self._clamp_logged = True
                self.get_logger().warning(f"/motors/pwm {d} clamped to [-1, 1] (logged once; counted in /diagnostics)")
        self.drive.set_pwm(d[0], d[1], self.cmd_clock())

    def _on_reset(self, request, response):
        self.callbacks += 1
        if self.replay_mode:
            self._rearm = True
            response.success = True
            response.message = ("joint_states mode: re-armed; the twin restarts at the next valid fix on "
                                f"{self.p['init_fix_topic']}")
            self.get_logger().info(response.message)
            return response
        try:
            self.t_offset = self.now
            self.twin.reset()
            self.sensors.reset()
            self.drive.reset()
            x, y, _ = self.twin.sensor("base_pos")
            response.success = True
            response.message = (f"reset to x {x:.3f} m, y {y:.3f} m, yaw {math.degrees(self.twin.yaw()):.1f} deg "
                                f"at simulation time {self.now:.3f} s")
            self.get_logger().info(response.message)
        except Exception as exc:  # noqa: BLE001 - a failed reset is answered, not fatal
            response.success = False
            response.message = f"reset failed: {type(exc).__name__}: {exc}"
            self.get_logger().error(response.message)
        return response

    def _on_params(self, params) -> SetParametersResult:
        for prm in params:  # all or nothing: check every one before applying any
            if (why := check_param(prm.name, prm.value)) is not None:
                return SetParametersResult(successful=False, reason=why)
        for prm in params:
            if prm.name == "real_time_factor":
                self.rtf_target = float(prm.value)
                self._pace_reset = True
            elif prm.name == "cmd_timeout":  # an expired command stays expired (Watchdog.set_timeout)
                self.drive.watchdog.set_timeout(float(prm.value), self.cmd_clock())
            elif prm.name == "diagnostics_period":
                self.diag_period = float(prm.value)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ joint_states (replay-driven) mode
    def _init_replay_mode(self) -> None:
        """Subscriptions and state of ``drive_source:=joint_states`` (the logic lives in validation.live)."""
        p = self.p
        self.estimator = SprocketSpeedEstimator()
        self.clock_latest = -math.inf  # newest replayed /clock, s
        self.t0 = None  # bag time of the twin's start (the first valid fix); None until initialised
        self.k_replay = 0  # control periods stepped since t0
        self.replay_counts = {"joint_states": 0, "joint_states_unusable": 0, "drive_stopped_periods": 0,
                              "clock_jumps_back": 0, "starts": 0}
        self._js_wall = -math.inf  # wall time of the newest usable encoder sample
        self._stopped = False
        self._rearm, self._pending_init, self._init_subs = False, None, []
        self.create_subscription(JointState, p["drive_topic"], lambda m: self._guard(self._on_joint_state, m),
                                 REPLAYED)
        self.create_subscription(Clock, "/clock", lambda m: self._guard(self._on_clock, m), QoSProfile(depth=100))
        self._arm_init()

    def _arm_init(self) -> None:
        """(Re)start waiting for the first valid fix and the IMU heading at it."""
        for sub in self._init_subs:
            self.destroy_subscription(sub)
        self.initialiser = FixInitialiser()
        self.t0, self._pending_init, self._rearm = None, None, False
        self._init_subs = [
            self.create_subscription(NavSatFix, self.p["init_fix_topic"], lambda m: self._guard(self._on_init_fix, m),
                                     REPLAYED),
            self.create_subscription(Imu, self.p["init_imu_topic"], lambda m: self._guard(self._on_init_imu, m),
                                     REPLAYED)]

    @staticmethod
    def _stamp_s(stamp) -> float:
        return stamp_seconds(stamp.sec, stamp.nanosec)

    def _on_init_fix(self, m: NavSatFix) -> None:
        if self._pending_init is None and self.t0 is None:
            self._pending_init = self.initialiser.add_fix(self._stamp_s(m.header.stamp), m.latitude, m.longitude,
                                                          m.altitude, int(m.status.status))

    def _on_init_imu(self, m: Imu) -> None:
        if self._pending_init is None and self.t0 is None:
            o = m.orientation
            self._pending_init = self.initialiser.add_imu(self._stamp_s(m.header.stamp), (o.w, o.x, o.y, o.z),
                                                          float(m.orientation_covariance[0]))

    def _on_joint_state(self, m: JointState) -> None:
        self.replay_counts["joint_states"] += 1
        names = list(m.name)
        try:
            il, ir = (names.index(j) for j in SPROCKET_JOINTS)
        except ValueError:
            self.replay_counts["joint_states_unusable"] += 1
            return
        pos = (m.position[il], m.position[ir]) if len(m.position) == len(names) else None
        vel = (m.velocity[il], m.velocity[ir]) if len(m.velocity) == len(names) else None
        if self.estimator.add(self._stamp_s(m.header.stamp), pos, vel):
            self._js_wall = time.monotonic()
        else:
            self.replay_counts["joint_states_unusable"] += 1

    def _on_clock(self, m: Clock) -> None:
        t = self._stamp_s(m.clock)
        if t < self.clock_latest - 1.0:  # the replay started again (loop): so does the validation run
            self.replay_counts["clock_jumps_back"] += 1
            self.get_logger().warning(f"the replayed clock went back from {self.clock_latest:.2f} s to {t:.2f} s: "
                                      "restarting at the next valid fix")
            self.estimator = SprocketSpeedEstimator()
            self._rearm = True
            self.clock_latest = t
        self.clock_latest = max(self.clock_latest, t)

    def _start_from(self, st) -> None:
        """The paper's initial state: the twin at the IMU heading, its antenna at the first valid fix."""
        from ..validation.validate import model_effects  # a fitted model's effects, as the offline validation

        p = self.p
        effects = model_effects(self.cfg)
        if any(e.kind != "physical" for e in effects):
            self.get_logger().warning("the model's measurement effects are applied by the offline validation only; "
                                      "the published sensors here do not include them")
        self.twin = Twin(self.cfg, terrain=p["terrain"], suspension=p["suspension"], start=(None, st.yaw0, None),
                         effects=[e for e in effects if e.kind == "physical"])
        origin = world_origin_for(st.fix, self.twin.sensor("gps_pos"))
        self.sensors = SensorSuite(self.twin, self.cfg, noise=p["noise"], seed=p["seed"], origin=origin)
        self._init_messages()
        self.t0 = self.t_offset = st.t0
        self.k = self.k_replay = 0
        self.sched = {k: Schedule(v, self.period) for k, v in self.rates.items()}
        self.replay_counts["starts"] += 1
        for sub in self._init_subs:  # no more need of the replayed fixes and IMU
            self.destroy_subscription(sub)
        self._init_subs = []
        self._publish()  # the sensors at t0 (every schedule is due at k = 0)
        self.get_logger().info(
            f"started at the first valid fix: bag time {st.t0:.3f} s, lat {st.fix[0]:.8f} lon {st.fix[1]:.8f} "
            f"alt {st.fix[2]:.2f}, IMU heading {math.degrees(st.yaw0):.2f} deg")

    def _replay_speeds(self):
        """The sprocket speeds of the next control period, or None when it cannot be stepped yet."""
        ta = self.t0 + self.period * float(self.k_replay)
        tb = self.t0 + self.period * float(self.k_replay + 1)
        if tb > self.clock_latest + 1e-9:  # never ahead of the replayed clock
            return None
        sp = self.estimator.period_speed(self.t0, self.period, self.k_replay)  # the offline's arithmetic
        if sp is not None:
            if self._stopped:
                self._stopped = False
                self.get_logger().info(f"encoder samples again at bag time {ta:.2f} s")
            return sp
        # the encoders are behind the clock: wait for them, unless they have been silent too long
        if (self.clock_latest - max(self.estimator.latest, ta) > self.p["drive_timeout"]
                and time.monotonic() - self._js_wall > ENCODER_WAIT):
            if not self._stopped:
                self._stopped = True
                self.get_logger().warning(
                    f"no encoder sample on {self.p['drive_topic']} after bag time {self.estimator.latest:.2f} s "
                    f"(clock {self.clock_latest:.2f} s): sprockets stopped until samples come again")
            self.replay_counts["drive_stopped_periods"] += 1
            return (0.0, 0.0)
        return None

    def step_replay(self, speeds) -> None:
        """One control period driven by the replayed encoder speeds, then the sensors that are due."""
        tw = self.twin
        tw.set_sprocket_speed(float(speeds[0]), float(speeds[1]))
        tw.step()
        self.k += 1
        self.k_replay += 1
        self._publish()

    def run_replay(self, executor) -> None:
        """joint_states mode: serve the callbacks, then step as far as the replayed clock and encoders allow."""
        diag_wall, diag_k = time.monotonic(), self.k
        while running():
            for _ in range(MAX_CALLBACKS_REPLAY):
                seen = self.callbacks
                executor.spin_once(timeout_sec=0.0)
                if self.callbacks == seen:
                    break
            if self._rearm:
                self._arm_init()
            if self._pending_init is not None and self.t0 is None:
                self._start_from(self._pending_init)
                diag_wall, diag_k = time.monotonic(), self.k
            n = 0
            while self.t0 is not None and n < MAX_STEPS_REPLAY:
                sp = self._replay_speeds()
                if sp is None:
                    break
                self.step_replay(sp)
                n += 1
            if n == 0:
                executor.spin_once(timeout_sec=0.01)  # nothing to step: wait for data
            now = time.monotonic()
            if now - diag_wall >= self.diag_period:
                self.diagnostics((self.k - diag_k) * self.period / (now - diag_wall))
                diag_wall, diag_k = now, self.k

    # ------------------------------------------------------------------ outputs
    def _init_messages(self) -> None:
        """Messages reused every publish (rclpy serialises on publish)."""
        self.m_imu = Imu()
        self.m_imu.header.frame_id = "imu_link"
        imu = self.sensors.imu  # the covariances are the sensor's constants
        self.m_imu.orientation_covariance = imu.orientation_covariance.ravel().tolist()
        self.m_imu.angular_velocity_covariance = imu.angular_velocity_covariance.ravel().tolist()
        self.m_imu.linear_acceleration_covariance = imu.linear_acceleration_covariance.ravel().tolist()
        self.m_fix = {}
        for frame in ("gps_link", "gps_aux_link"):
            f = NavSatFix()
            f.header.frame_id = frame
            f.status.status = NavSatStatus.STATUS_FIX
            f.status.service = NavSatStatus.SERVICE_GPS
            f.position_covariance_type = NavSatFix.COVARIANCE_TYPE_DIAGONAL_KNOWN
            f.position_covariance = self.sensors.gnss.covariance.ravel().tolist()
            self.m_fix[frame] = f
        self.m_js = JointState()
        self.m_js.name = list(self.sensors.joint_names)
        self.m_cur = Float32MultiArray()
        self.m_bat = BatteryState()
        for k in ("temperature", "charge", "capacity", "design_capacity", "percentage"):
            setattr(self.m_bat, k, math.nan)
        self.m_bat.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_LION
        self.m_bat.present = True
        self.m_gt = Odometry()
        self.m_gt.header.frame_id = "odom"
        self.m_gt.child_frame_id = "base_link"
        self.m_clock = Clock()

    def _publish(self) -> None:
        k, s, stamp = self.k, self.sched, to_stamp(self.now)
        if s["clock"].due(k):
            self.m_clock.clock = stamp
            self.pub_clock.publish(self.m_clock)
        if s["imu"].due(k):
            r = self.sensors.read_imu()
            m = self.m_imu
            m.header.stamp = stamp
            o, v, a = m.orientation, m.angular_velocity, m.linear_acceleration
            o.w, o.x, o.y, o.z = r.orientation.tolist()
            v.x, v.y, v.z = r.angular_velocity.tolist()
            a.x, a.y, a.z = r.linear_acceleration.tolist()
            self.pub_imu.publish(m)
        if s["gps"].due(k):
            for fix, pub in zip(self.sensors.read_gnss(), (self.pub_fix, self.pub_aux)):
                m = self.m_fix[fix.frame_id]
                m.header.stamp = stamp
                m.latitude, m.longitude, m.altitude = fix.latitude, fix.longitude, fix.altitude
                pub.publish(m)
        if s["joint_states"].due(k):
            js = self.sensors.joint_states()
            m = self.m_js
            m.header.stamp = stamp
            m.position, m.velocity, m.effort = js.position.tolist(), js.velocity.tolist(), js.effort.tolist()
            self.pub_js.publish(m)
            self.description.joints(stamp, m.name, m.position)
        if s["motors_current"].due(k):
            self.m_cur.data = self.sensors.read_currents().current.tolist()
            self.pub_cur.publish(self.m_cur)
        if s["battery"].due(k):
            b = self.sensors.read_battery()
            m = self.m_bat
            m.header.stamp = stamp
            m.voltage = b.voltage
            m.current = -b.current  # sensor_msgs/BatteryState: negative when discharging
            m.power_supply_status = (BatteryState.POWER_SUPPLY_STATUS_DISCHARGING if b.current > 0
                                     else BatteryState.POWER_SUPPLY_STATUS_CHARGING)
            self.pub_bat.publish(m)
        if s["ground_truth"].due(k):
            g = self.sensors.ground_truth()
            m = self.m_gt
            m.header.stamp = stamp
            pp, po = m.pose.pose.position, m.pose.pose.orientation
            pp.x, pp.y, pp.z = g.position.tolist()
            po.w, po.x, po.y, po.z = g.orientation.tolist()
            tl, ta = m.twist.twist.linear, m.twist.twist.angular
            tl.x, tl.y, tl.z = g.linear_velocity.tolist()
            ta.x, ta.y, ta.z = g.angular_velocity.tolist()
            self.pub_gt.publish(m)
            self.description.odom(stamp, g.position, g.orientation)

    # ------------------------------------------------------------------ loop
    def step(self) -> None:
        """One control period: drive logic, physics, then the sensors that are due."""
        tw = self.twin
        out = self.drive.update(self.cmd_clock(), tw.sprocket_speed(), tw.battery.V_term, self.period)
        out.apply(tw)
        tw.step()
        self.k += 1
        self._publish()

    def diagnostics(self, rtf: float) -> None:
        tgt = self.rtf_target
        level = DiagnosticStatus.OK
        extra = {}
        if self.replay_mode:
            msg = f"real-time factor {rtf:.2f}x (following the replayed clock"
            if self.t0 is None:
                msg += f"; waiting for the first valid fix on {self.p['init_fix_topic']})"
            else:
                lag = self.clock_latest - self.now
                msg += (f", {lag:.2f} s behind it; {self.replay_counts['joint_states']} encoder messages, "
                        f"{self.replay_counts['joint_states_unusable']} unusable)")
                extra["clock_lag_s"] = f"{lag:.3f}"
            extra.update({"drive_source": "joint_states", **{k: str(v) for k, v in self.replay_counts.items()}})
        else:
            msg = f"real-time factor {rtf:.2f}x (target {'max' if tgt == 0 else f'{tgt:g}x'})"
        if tgt > 0 and rtf < 0.9 * tgt and not self.replay_mode:
            level, msg = DiagnosticStatus.WARN, msg + ": falling behind"
        if not self.twin.is_finite():
            level, msg = DiagnosticStatus.ERROR, msg + "; physics state is not finite (call ~/reset)"
        self.get_logger().info(f"{msg}, simulation time {self.now:.2f} s")
        st = DiagnosticStatus(level=level, name="simulator: physics", message=msg, hardware_id="polibot_twin")
        vals = {"real_time_factor": f"{rtf:.3f}", "target_real_time_factor": f"{tgt:g}",
                "sim_time": f"{self.now:.3f}", "command_source": self.drive.source,
                "watchdog_stopped": str(self.drive.watchdog.expired(self.cmd_clock())),
                **{k: str(v) for k, v in self.counts.items()},
                **extra}
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        self.pub_diag.publish(DiagnosticArray(header=Header(stamp=to_stamp(self.now)),
                                              status=[st]))

    def run(self, executor) -> None:
        """The main loop: step, serve callbacks, pace to the wall clock when asked."""
        if self.replay_mode:
            return self.run_replay(executor)
        diag_wall, diag_k = time.monotonic(), self.k
        last_poll = 0.0
        while running():
            if self._pace_reset:
                wall0, k0, self._pace_reset = time.monotonic(), self.k, False
            now = time.monotonic()
            if self.rtf_target > 0 or now - last_poll >= POLL_INTERVAL:
                # one callback per spin_once: go on while our own callbacks keep coming (a command backlog)
                for _ in range(MAX_CALLBACKS_PER_PERIOD):
                    seen = self.callbacks
                    executor.spin_once(timeout_sec=0.0)
                    if self.callbacks == seen:
                        break
                last_poll = now
            self.step()
            if self.rtf_target > 0:
                target = wall0 + (self.k - k0) * self.period / self.rtf_target
                while True:
                    rem = target - time.monotonic()
                    if rem <= 0:
                        break
                    executor.spin_once(timeout_sec=min(rem, MAX_WAIT))
                if rem < -0.5:  # far behind: do not try to catch up in a burst
                    self._pace_reset = True
            now = time.monotonic()
            if now - diag_wall >= self.diag_period:
                self.diagnostics((self.k - diag_k) * self.period / (now - diag_wall))
                diag_wall, diag_k = now, self.k


def main(argv=None) -> int:
    init_ros(argv)
    node = None
    try:
        node = Simulator()
        executor = _Executor()
        executor.add_node(node)
        node.run(executor)
    except UserError as exc:
        print(f"simulator: {exc}", file=sys.stderr)
        return 2
    finally:
        close_node(node)
    return 0


if __name__ == "__main__":
    sys.exit(main())
