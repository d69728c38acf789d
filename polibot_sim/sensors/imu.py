"""IMU: attitude (ENU, heading included), angular rate and specific force (gravity included, REP-145)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..common import yaw_from_quat as quat_yaw  # noqa: F401 - the package's one quaternion yaw


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (w, x, y, z)."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (body to world) of unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@dataclass
class ImuReading:
    stamp: float  # simulation time, s
    orientation: np.ndarray  # (w, x, y, z): imu_link in the ENU world frame
    angular_velocity: np.ndarray  # rad/s, imu_link frame
    linear_acceleration: np.ndarray  # m/s^2, imu_link frame, gravity included (+9.81 z at rest)
    orientation_covariance: np.ndarray  # 3x3 (rad^2), about the body axes (read-only, shared)
    angular_velocity_covariance: np.ndarray  # 3x3
    linear_acceleration_covariance: np.ndarray  # 3x3


class Imu:
    """Reads the twin's ``imu_quat``, ``imu_gyro`` and ``imu_acc`` sensors and adds white Gaussian noise.

    Orientation noise is a small rotation about the body axes (each component N(0, sigma_o^2)).
    Covariances are the config's sigmas squared (the sensor's specification), noise on or off.
    """

    def __init__(self, twin, cfg, rng: np.random.Generator | None):
        self.twin = twin
        self.rng = rng
        self.sigma_o = float(cfg["sensors.imu_orientation_noise"])
        self.sigma_g = float(cfg["sensors.imu_gyro_noise"])
        self.sigma_a = float(cfg["sensors.imu_accel_noise"])
        # constants of the sensor, shared (read-only) by every reading
        self.orientation_covariance = _frozen(np.eye(3) * self.sigma_o ** 2)
        self.angular_velocity_covariance = _frozen(np.eye(3) * self.sigma_g ** 2)
        self.linear_acceleration_covariance = _frozen(np.eye(3) * self.sigma_a ** 2)
        self._sigmas = np.repeat([0.5 * self.sigma_o, self.sigma_g, self.sigma_a], 3)
        self._sigma_list = self._sigmas.tolist()
        # sensordata indices of imu_quat (4), imu_gyro (3), imu_acc (3): read at once
        sensors = twin.info.sensors
        self._idx = np.concatenate([np.arange(sensors[n][0], sensors[n][0] + sensors[n][1])
                                    for n in ("imu_quat", "imu_gyro", "imu_acc")])

    def read(self) -> ImuReading:
        tw = self.twin
        v = tw.data.sensordata[self._idx]  # a copy: quaternion, rates, forces
        if self.rng is None:
            q, gyro, acc = v[:4], v[4:7], v[7:10]
        else:
            # one draw per reading: half-angles, rates, forces.  On Python floats: the same operations as
            # quat_mul(q, [1, z0, z1, z2]), q / |q| and the additions, without numpy's per-scalar cost
            s = self._sigma_list
            z0, z1, z2, z3, z4, z5, z6, z7, z8 = (a * b for a, b in zip(self.rng.standard_normal(9).tolist(), s))
            w1, x1, y1, k1, g0, g1, g2, a0, a1, a2 = v.tolist()
            qw = w1 * 1.0 - x1 * z0 - y1 * z1 - k1 * z2
            qx = w1 * z0 + x1 * 1.0 + y1 * z2 - k1 * z1
            qy = w1 * z1 - x1 * z2 + y1 * 1.0 + k1 * z0
            qz = w1 * z2 + x1 * z1 - y1 * z0 + k1 * 1.0
            n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            q = np.array([qw / n, qx / n, qy / n, qz / n])
            gyro = np.array([g0 + z3, g1 + z4, g2 + z5])
            acc = np.array([a0 + z6, a1 + z7, a2 + z8])
        return ImuReading(tw.time, q, gyro, acc, self.orientation_covariance, self.angular_velocity_covariance,
                          self.linear_acceleration_covariance)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a
