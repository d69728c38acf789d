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

Run: ``python -m polibot_sim.nodes.simulator --ros-args --params-file config/simulator.yaml``.
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

try:  # a C++ event queue: spin_once(0) costs ~60 us here against ~450 us for the wait-set executor
    from rclpy.experimental import EventsExecutor as _Executor
except ImportError:  # pragma: no cover - older rclpy
    _Executor = SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu, JointState, NavSatFix, NavSatStatus
from std_msgs.msg import Float32MultiArray, Header
from std_srvs.srv import Trigger

from ..config import load_config
from ..errors import UserError
from ..physics.core import Twin
from ..physics.drive import SPEED_CONTROLS, DriveController
from ..sensors import SensorSuite
from ..terrain.terrains import TRACK_START

RELIABLE = QoSProfile(depth=10)  # reliable, volatile, keep last 10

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
    "cmd_timeout": (0.5, "command watchdog, s of simulation time: no /cmd_vel or /motors/pwm for this long "
                         "drives the motors to zero"),
    "cmd_vel_stamped": (False, "subscribe /cmd_vel as geometry_msgs/TwistStamped instead of Twist"),
    "speed_control": ("servo", "how /cmd_vel drives the tracks: 'pi' = the robot's PI speed loop giving a PWM duty "
                               "through the DC motor model; 'servo' = the twin's ideal sprocket speed servo"),
    "real_time_factor": (1.0, "simulation pace: 1 = wall clock, r > 0 = r times faster, 0 = as fast as possible"),
    "diagnostics_period": (5.0, "wall-clock seconds between real-time-factor log lines and /diagnostics messages"),
}
POLL_INTERVAL = 0.002  # s wall: at real_time_factor 0, serve callbacks this often (a poll costs ~0.07 ms)
MAX_CALLBACKS_PER_PERIOD = 20
ORIGIN_PARAMS = ("origin.latitude", "origin.longitude", "origin.altitude")
RUNTIME_PARAMS = {"real_time_factor", "cmd_timeout", "diagnostics_period"}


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
        self._declare("config", PARAMS["config"][0])
        cfg = load_config(self.get_parameter("config").value or None)
        origin_default = dict(zip(ORIGIN_PARAMS, cfg["sensors.geodetic_origin"]))
        for name, (default, _) in PARAMS.items():
            if name != "config":
                self._declare(name, float(origin_default[name]) if default is None else default)
        p = {n: self.get_parameter(n).value for n in PARAMS}
        for n, (default, _) in PARAMS.items():
            if isinstance(default, float) or default is None:
                try:
                    p[n] = float(p[n])
                except (TypeError, ValueError):
                    raise UserError(f"parameter {n} = {p[n]!r}; expected a number") from None
        if p["speed_control"] not in SPEED_CONTROLS:
            raise UserError(f"parameter speed_control = {p['speed_control']!r}; expected one of {SPEED_CONTROLS}")
        if p["suspension"] not in ("locked", "unlocked"):
            raise UserError(f"parameter suspension = {p['suspension']!r}; expected 'locked' or 'unlocked'")
        if not p["real_time_factor"] >= 0.0:
            raise UserError(f"parameter real_time_factor = {p['real_time_factor']}; expected >= 0")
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
        self.sched = {k: Schedule(v, self.period) for k, v in r.items()}
        sd = qos_profile_sensor_data
        self.pub_imu = self.create_publisher(Imu, "/imu/data", sd)
        self.pub_fix = self.create_publisher(NavSatFix, "/gps/fix", sd)
        self.pub_aux = self.create_publisher(NavSatFix, "/gps/aux/fix", sd)
        self.pub_js = self.create_publisher(JointState, "/joint_states", sd)
        self.pub_cur = self.create_publisher(Float32MultiArray, "/motors/current", sd)
        self.pub_bat = self.create_publisher(BatteryState, "/battery", sd)
        self.pub_gt = self.create_publisher(Odometry, "/ground_truth/odom", RELIABLE)
        self.pub_clock = self.create_publisher(Clock, "/clock", RELIABLE)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE)
        if p["cmd_vel_stamped"]:
            self.create_subscription(TwistStamped, "/cmd_vel", lambda m: self._guard(self._on_twist, m.twist),
                                     RELIABLE)
        else:
            self.create_subscription(Twist, "/cmd_vel", lambda m: self._guard(self._on_twist, m), RELIABLE)
        self.create_subscription(Float32MultiArray, "/motors/pwm", lambda m: self._guard(self._on_pwm, m), RELIABLE)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.add_on_set_parameters_callback(self._on_params)
        self._init_messages()
        self.get_logger().info(
            f"simulator: terrain {self.twin.terrain.name} ({self.twin.terrain.description}), suspension "
            f"{p['suspension']}, speed control {p['speed_control']}, noise {p['noise']}, real-time factor "
            f"{'max' if self.rtf_target == 0 else self.rtf_target}, control period {self.period * 1e3:g} ms")

    def _declare(self, name: str, default) -> None:
        # floats accept integers too (``-p rates.imu:=100``)
        self.declare_parameter(name, default, ParameterDescriptor(
            description=PARAMS[name][1], read_only=name not in RUNTIME_PARAMS,
            dynamic_typing=isinstance(default, float)))

    # ------------------------------------------------------------------ time
    @property
    def now(self) -> float:
        """Simulation time, s (monotonic across resets)."""
        return self.t_offset + self.twin.time

    # ------------------------------------------------------------------ inputs
    def _guard(self, fn, msg) -> None:
        self.callbacks += 1
        try:
            fn(msg)
        except Exception as exc:  # the node never dies on a message
            self.counts["callback_errors"] += 1
            self.get_logger().error(f"error handling a message ({type(exc).__name__}: {exc}); ignored")

    def _on_twist(self, m: Twist) -> None:
        vals = (m.linear.x, m.linear.y, m.linear.z, m.angular.x, m.angular.y, m.angular.z)
        if not all(math.isfinite(v) for v in vals):
            self.counts["cmd_vel_rejected"] += 1
            self.get_logger().warning(f"/cmd_vel rejected: non-finite value in linear {vals[:3]} angular {vals[3:]}; "
                                      "keeping the last valid command", throttle_duration_sec=1.0)
            return
        self.drive.set_velocity(m.linear.x, m.angular.z, self.now)

    def _on_pwm(self, m: Float32MultiArray) -> None:
        d = list(m.data)
        if len(d) != 2 or not all(math.isfinite(v) for v in d):
            self.counts["pwm_rejected"] += 1
            why = f"expected 2 values [left, right], got {len(d)}" if len(d) != 2 else "non-finite value"
            self.get_logger().warning(f"/motors/pwm rejected: {why}: {d}", throttle_duration_sec=1.0)
            return
        if any(abs(v) > 1.0 for v in d):
            self.counts["pwm_clamped"] += 1
            if not self._clamp_logged:
                self._clamp_logged = True
                self.get_logger().warning(f"/motors/pwm {d} clamped to [-1, 1] (logged once; counted in /diagnostics)")
        self.drive.set_pwm(d[0], d[1], self.now)

    def _on_reset(self, request, response):
        self.callbacks += 1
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
        except Exception as exc:
            response.success = False
            response.message = f"reset failed: {type(exc).__name__}: {exc}"
            self.get_logger().error(response.message)
        return response

    def _on_params(self, params) -> SetParametersResult:
        for prm in params:
            if prm.name == "real_time_factor":
                if not (isinstance(prm.value, (int, float)) and prm.value >= 0):
                    return SetParametersResult(successful=False, reason="real_time_factor must be >= 0")
                self.rtf_target = float(prm.value)
                self._pace_reset = True
            elif prm.name == "cmd_timeout":
                if not (isinstance(prm.value, (int, float)) and prm.value > 0):
                    return SetParametersResult(successful=False, reason="cmd_timeout must be > 0")
                self.drive.watchdog.timeout = float(prm.value)
            elif prm.name == "diagnostics_period":
                if not (isinstance(prm.value, (int, float)) and prm.value > 0):
                    return SetParametersResult(successful=False, reason="diagnostics_period must be > 0")
                self.diag_period = float(prm.value)
        return SetParametersResult(successful=True)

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

    # ------------------------------------------------------------------ loop
    def step(self) -> None:
        """One control period: drive logic, physics, then the sensors that are due."""
        tw = self.twin
        out = self.drive.update(self.now, tw.sprocket_speed(), tw.battery.V_term, self.period)
        out.apply(tw)
        tw.step()
        self.k += 1
        self._publish()

    def diagnostics(self, rtf: float) -> None:
        tgt = self.rtf_target
        level = DiagnosticStatus.OK
        msg = f"real-time factor {rtf:.2f}x (target {'max' if tgt == 0 else f'{tgt:g}x'})"
        if tgt > 0 and rtf < 0.9 * tgt:
            level, msg = DiagnosticStatus.WARN, msg + ": falling behind"
        if not self.twin.is_finite():
            level, msg = DiagnosticStatus.ERROR, msg + "; physics state is not finite (call ~/reset)"
        self.get_logger().info(f"{msg}, simulation time {self.now:.2f} s")
        st = DiagnosticStatus(level=level, name="simulator: physics", message=msg, hardware_id="polibot_twin")
        vals = {"real_time_factor": f"{rtf:.3f}", "target_real_time_factor": f"{tgt:g}",
                "sim_time": f"{self.now:.3f}", "command_source": self.drive.source,
                "watchdog_stopped": str(self.drive.watchdog.expired(self.now)), **{k: str(v) for k, v in self.counts.items()}}
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        self.pub_diag.publish(DiagnosticArray(header=Header(stamp=to_stamp(self.now)),
                                              status=[st]))

    def run(self, executor) -> None:
        """The main loop: step, serve callbacks, pace to the wall clock when asked."""
        diag_wall, diag_k = time.monotonic(), self.k
        last_poll = 0.0
        while rclpy.ok():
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
                    executor.spin_once(timeout_sec=rem)
                if rem < -0.5:  # far behind: do not try to catch up in a burst
                    self._pace_reset = True
            now = time.monotonic()
            if now - diag_wall >= self.diag_period:
                self.diagnostics((self.k - diag_k) * self.period / (now - diag_wall))
                diag_wall, diag_k = now, self.k


def main(argv=None) -> int:
    rclpy.init(args=argv if argv is not None else sys.argv)
    node = None
    try:
        node = Simulator()
        executor = _Executor()
        executor.add_node(node)
        node.run(executor)
    except UserError as exc:
        print(f"simulator: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # shut down by a signal in the middle of a step (a publish on the dead context): a normal exit
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
