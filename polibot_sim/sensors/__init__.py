"""POLIBOT's sensors on the twin (pure Python/numpy, no ROS): IMU, dual GNSS, sprocket encoders,
motor currents and battery, each a plain dataclass reading; :class:`SensorSuite` holds them all."""
from .encoder import EncoderReading, Encoders
from .gnss import ANTENNAS, Gnss, GnssFix
from .imu import Imu, ImuReading, quat_mul, quat_to_matrix, quat_yaw
from .power import BatteryMonitor, BatteryReading, CurrentSensors, MotorCurrents
from .suite import GroundTruth, JointStates, SensorSuite

__all__ = ["ANTENNAS", "BatteryMonitor", "BatteryReading", "CurrentSensors", "EncoderReading", "Encoders", "Gnss",
           "GnssFix", "GroundTruth", "Imu", "ImuReading", "JointStates", "MotorCurrents", "SensorSuite", "quat_mul",
           "quat_to_matrix", "quat_yaw"]
