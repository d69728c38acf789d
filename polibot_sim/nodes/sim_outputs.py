"""The simulator node's outputs: the robot interface's sensor topics, /clock and the description, from the twin's
:class:`~polibot_sim.sensors.SensorSuite`, each at its rate of simulation time."""
from __future__ import annotations

import math
import time

from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu, JointState, NavSatFix, NavSatStatus
from std_msgs.msg import Float32MultiArray

from .description import DescriptionPublisher
from .terrain_display import SceneDisplay, display_grid, display_world

RELIABLE = QoSProfile(depth=10)  # reliable, volatile, keep last 10
# The sensor topics: reliable, so that a reliable subscriber (the validator) misses nothing, while the best-effort
# (sensor-data) subscriptions of the robot's clients match them as well.  Deep, because a reliable writer's full
# history drops its oldest unacknowledged sample: with 1000, a validator starved for 2.5 s (load average 11 on
# 2 cores) lost 444 simulated IMU messages; 20000 are 50 s of the IMU at the replay-driven pace of 4x.
SENSORS = QoSProfile(depth=20000, reliability=ReliabilityPolicy.RELIABLE)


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


class Outputs:
    """The publishers, and messages reused every publish (rclpy serialises on publish)."""

    def __init__(self, node, twin, sensors, rates: dict, period: float):
        self.rates, self.period = rates, period
        sd = SENSORS
        self.pub_imu = node.create_publisher(Imu, "/imu/data", sd)
        self.pub_fix = node.create_publisher(NavSatFix, "/gps/fix", sd)
        self.pub_aux = node.create_publisher(NavSatFix, "/gps/aux/fix", sd)
        self.pub_js = node.create_publisher(JointState, "/joint_states", sd)
        self.pub_cur = node.create_publisher(Float32MultiArray, "/motors/current", sd)
        self.pub_bat = node.create_publisher(BatteryState, "/battery", sd)
        self.pub_gt = node.create_publisher(Odometry, "/ground_truth/odom", RELIABLE)
        self.pub_clock = node.create_publisher(Clock, "/clock", RELIABLE)
        # /robot_description (transient local) and, where tf2_msgs is installed, /tf and /tf_static
        self.description = DescriptionPublisher(node, twin.model, sensors.joint_names)
        # /terrain/markers, /ground_truth/path, /gps/path (rates.display 0: none)
        self.scene = SceneDisplay(node, display_world(twin), display_grid(node.p)) if rates["display"] > 0 else None
        self.use(sensors)

    def use(self, sensors) -> None:
        """Publish *sensors* from now on, every schedule due at the next period (a new twin at a replay's start)."""
        self.sensors = sensors
        self.sched = {k: Schedule(v, self.period) for k, v in self.rates.items()}
        self.m_imu = Imu()
        self.m_imu.header.frame_id = "imu_link"
        imu = sensors.imu  # the covariances are the sensor's constants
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
            f.position_covariance = sensors.gnss.covariance.ravel().tolist()
            self.m_fix[frame] = f
        self.m_js = JointState()
        self.m_js.name = list(sensors.joint_names)
        self.m_cur = Float32MultiArray()
        self.m_bat = BatteryState()
        for k in ("temperature", "charge", "capacity", "design_capacity", "percentage"):
            setattr(self.m_bat, k, math.nan)  # unknown (sensor_msgs/BatteryState's convention)
        self.m_bat.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_LION
        self.m_bat.present = True
        self.m_gt = Odometry()
        self.m_gt.header.frame_id = "odom"
        self.m_gt.child_frame_id = "base_link"
        self.m_clock = Clock()

    def publish(self, k: int, now: float) -> None:
        """The topics due at control period *k* (simulation time *now*)."""
        s, stamp, sensors = self.sched, to_stamp(now), self.sensors
        if s["clock"].due(k):
            self.m_clock.clock = stamp
            self.pub_clock.publish(self.m_clock)
        if s["imu"].due(k):
            r = sensors.read_imu()
            m = self.m_imu
            m.header.stamp = stamp
            o, v, a = m.orientation, m.angular_velocity, m.linear_acceleration
            o.w, o.x, o.y, o.z = r.orientation.tolist()
            v.x, v.y, v.z = r.angular_velocity.tolist()
            a.x, a.y, a.z = r.linear_acceleration.tolist()
            self.pub_imu.publish(m)
        if s["gps"].due(k):
            for fix, pub in zip(sensors.read_gnss(), (self.pub_fix, self.pub_aux)):
                m = self.m_fix[fix.frame_id]
                m.header.stamp = stamp
                m.latitude, m.longitude, m.altitude = fix.latitude, fix.longitude, fix.altitude
                pub.publish(m)
                if self.scene is not None and fix.frame_id == "gps_link":
                    self.scene.gnss.add(stamp, sensors.gnss.to_enu(fix.latitude, fix.longitude, fix.altitude))
        if s["joint_states"].due(k):
            js = sensors.joint_states()
            m = self.m_js
            m.header.stamp = stamp
            m.position, m.velocity, m.effort = js.position.tolist(), js.velocity.tolist(), js.effort.tolist()
            self.pub_js.publish(m)
            self.description.joints(stamp, m.name, m.position)
        if s["motors_current"].due(k):
            self.m_cur.data = sensors.read_currents().current.tolist()
            self.pub_cur.publish(self.m_cur)
        if s["battery"].due(k):
            self._battery(stamp)
        if s["ground_truth"].due(k):
            self._ground_truth(stamp)
        if s["display"].due(k):
            self.scene.tick(stamp, self.sensors.ground_truth().position)

    def _battery(self, stamp) -> None:
        b = self.sensors.read_battery()
        m = self.m_bat
        m.header.stamp = stamp
        m.voltage = b.voltage
        m.current = -b.current  # sensor_msgs/BatteryState: negative when discharging
        m.power_supply_status = (BatteryState.POWER_SUPPLY_STATUS_DISCHARGING if b.current > 0
                                 else BatteryState.POWER_SUPPLY_STATUS_CHARGING)
        self.pub_bat.publish(m)

    def _ground_truth(self, stamp) -> None:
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
        if self.scene is not None:
            self.scene.trail.add(stamp, g.position, g.orientation)


class DiagnosticsTimer:
    """When the wall-clock diagnostics period has passed: the real-time factor since the last time."""

    def __init__(self, node):
        self.node = node
        self.restart()

    def restart(self) -> None:
        self.wall, self.k = time.monotonic(), self.node.k

    def tick(self) -> None:
        now = time.monotonic()
        if now - self.wall >= self.node.diag_period:
            self.node.diagnostics((self.node.k - self.k) * self.node.period / (now - self.wall))
            self.wall, self.k = now, self.node.k
