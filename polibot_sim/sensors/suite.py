"""All of POLIBOT's sensors on one twin, plus the simulator's ground truth and joint states."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common import SPROCKET_JOINTS

from .encoder import EncoderReading, Encoders
from .gnss import Gnss, GnssFix
from .imu import Imu, ImuReading
from .power import BatteryMonitor, BatteryReading, CurrentSensors, MotorCurrents



@dataclass
class GroundTruth:
    stamp: float
    position: np.ndarray  # base_link in the world (odom) frame, m
    orientation: np.ndarray  # (w, x, y, z)
    linear_velocity: np.ndarray  # m/s in base_link (nav_msgs/Odometry: twist in the child frame)
    angular_velocity: np.ndarray  # rad/s in base_link


@dataclass
class JointStates:
    stamp: float
    name: list[str]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class SensorSuite:
    """``SensorSuite(twin, cfg, noise=True, seed=0, origin=None)``: IMU, dual GNSS, encoders, currents, battery.

    Each noisy sensor draws from its own stream of one seeded :class:`numpy.random.SeedSequence`, so the
    sequences do not depend on how often the other sensors are read.  ``noise=False`` gives exactly the
    twin's values (the encoders still quantise).  *origin* = (lat deg, lon deg, alt m) of the world
    frame's origin, default ``sensors.geodetic_origin``.
    """

    def __init__(self, twin, cfg=None, noise: bool = True, seed: int = 0, origin=None):
        cfg = cfg if cfg is not None else twin.cfg
        self.twin = twin
        self.noise = bool(noise)
        self.seed = int(seed)
        rngs = self._rngs()
        self.imu = Imu(twin, cfg, rngs[0])
        self.gnss = Gnss(twin, cfg, rngs[1], origin)
        self.currents = CurrentSensors(twin, cfg, rngs[2])
        self.encoders = Encoders(twin, cfg)
        self.battery_monitor = BatteryMonitor(twin)
        m = twin.model
        names = list(twin.info.suspension_joints)
        jid = [m.joint(n).id for n in names]
        self._susp_names = names
        self._susp_q = np.array([m.jnt_qposadr[j] for j in jid], dtype=int)
        self._susp_v = np.array([m.jnt_dofadr[j] for j in jid], dtype=int)
        self.joint_names = list(SPROCKET_JOINTS) + names
        self._base_site = twin.info.sites["base_link"]
        # sensordata indices of base_pos (3), base_quat (4), base_linvel (3), base_angvel (3): read at once
        sensors = twin.info.sensors
        self._gt_idx = np.concatenate([np.arange(sensors[n][0], sensors[n][0] + sensors[n][1])
                                       for n in ("base_pos", "base_quat", "base_linvel", "base_angvel")])

    def _rngs(self) -> list[np.random.Generator | None]:
        if not self.noise:
            return [None, None, None]
        return [np.random.default_rng(s) for s in np.random.SeedSequence(self.seed).spawn(3)]

    def reset(self) -> None:
        """After ``twin.reset()``: restart the noise streams and the encoders' velocity estimate."""
        for sensor, rng in zip((self.imu, self.gnss, self.currents), self._rngs()):
            sensor.rng = rng
        self.encoders.reset()

    # -- the robot's sensors
    def read_imu(self) -> ImuReading:
        return self.imu.read()

    def read_gnss(self) -> list[GnssFix]:
        """[primary (gps_link), auxiliary (gps_aux_link)]."""
        return self.gnss.read_all()

    def read_encoders(self) -> EncoderReading:
        return self.encoders.read()

    def read_currents(self) -> MotorCurrents:
        return self.currents.read()

    def read_battery(self) -> BatteryReading:
        return self.battery_monitor.read()

    # -- the simulator's extras
    def joint_states(self, enc: EncoderReading | None = None) -> JointStates:
        """Sprockets from the encoders (effort = sprocket torque, N m), then the suspension joints
        (exact position and velocity; effort = their passive spring-damper generalised force)."""
        enc = enc if enc is not None else self.encoders.read()
        d = self.twin.data
        pos = np.concatenate([enc.position, d.qpos[self._susp_q]])
        vel = np.concatenate([enc.velocity, d.qvel[self._susp_v]])
        eff = np.concatenate([self.twin.sprocket_torque(), d.qfrc_passive[self._susp_v]])
        return JointStates(enc.stamp, self.joint_names, pos, vel, eff)

    def ground_truth(self) -> GroundTruth:
        tw = self.twin
        d = tw.data
        v = d.sensordata[self._gt_idx]
        Rt = d.site_xmat[self._base_site].reshape(3, 3).T  # world to base_link
        return GroundTruth(tw.time, v[0:3], v[3:7], Rt @ v[7:10], Rt @ v[10:13])
