"""Plausibility of a field bag's samples and clocks: what no working sensor can have produced is dropped
and counted (like NaN), and streams stamped on different clocks are found and put on one.

Impossible values (each bound is far outside what the robot and its sensors can do, so that only broken
data -- random bytes in a chunk or a page, a driver bug -- crosses it):

* IMU: an orientation whose norm is not 1 (a unit quaternion within :data:`QUAT_NORM_TOL`), an
  acceleration beyond :data:`ACC_RANGE` (16 g, the largest full-scale range of MEMS IMUs: the sensor
  cannot report more), an angular rate beyond :data:`GYRO_RANGE` (2000 deg/s, likewise);
* joint states: a sprocket angle beyond :data:`JOINT_POS_MAX`, a speed beyond :data:`JOINT_SPEED_MAX`, an
  effort beyond :data:`EFFORT_MAX`, and an angle that *jumps*: farther from the median of its 5-sample
  window than the motor could turn in that window's time span (see :func:`spikes`);
* GNSS: a latitude or longitude off the globe, an altitude beyond :data:`ALT_MAX`, and a fix that implies
  a speed beyond :data:`GPS_SPEED_MAX` (the same window test in metres);
* battery, currents, commands: magnitudes no 24 V robot of 97 kg reaches (:data:`MAGNITUDE_MAX`).

Clocks: each header-stamped stream's offset is the median of (recording time - header stamp).  A stream
whose offset differs from the reference stream's (the joint states, else the fixes, else the IMU) by more
than :data:`CLOCK_TOL_S` is on another clock; its stamps are moved onto the reference clock through the
recording times, the bag's own common reference, when its recording times follow its stamps (they do not
drift apart by more than :data:`CLOCK_TOL_S`); otherwise the bag is refused.
"""
from __future__ import annotations

import datetime as _dt
import math

import numpy as np

QUAT_NORM_TOL = 0.05  # |q| - 1: a float32 normalised quaternion is within 1e-6; attitude filters within 1e-3
ACC_RANGE = 160.0  # m/s^2, about 16 g
GYRO_RANGE = 35.0  # rad/s, about 2000 deg/s
JOINT_POS_MAX = 1.0e7  # rad: 1.6 million sprocket turns, about 1000 km of track
JOINT_SPEED_MAX = 30.0  # rad/s at the sprocket: twice the motor's no-load speed (25.2 V / 0.0605 V s/rad / 30)
JOINT_SLACK = 0.05  # rad: encoder quantisation and stamp jitter on top of JOINT_SPEED_MAX x window span
EFFORT_MAX = 1.0e4  # N m: 40 times the sprocket's stall torque (about 250 N m)
ALT_MAX = 1.0e5  # m
GPS_SPEED_MAX = 10.0  # m/s: ten times the robot's top speed
GPS_SLACK = 2.0  # m: a GNSS receiver's jump when its solution changes (float to fixed RTK)
MAGNITUDE_MAX = {"currents": 1.0e4, "battery": 1.0e4, "pwm": 1.0e3, "cmd_vel": 100.0}
CLOCK_TOL_S = 1.0  # s: transport latencies and sensor delays are well under this
EARTH_M_PER_DEG = 111_320.0


def _count(dropped: dict, reason: str, mask: np.ndarray) -> None:
    if (n := int(np.count_nonzero(mask))):
        dropped[reason] = dropped.get(reason, 0) + n


def spikes(t: np.ndarray, x: np.ndarray, rate: float, slack: float) -> np.ndarray:
    """Samples that cannot lie on any path moving at most *rate* (per second, per column of *x*).

    Each sample is compared with the median of a 5-sample window around it (shifted inward at the ends).
    If at most two of the window's samples are broken, its median is a valid sample, and a valid sample
    lies within ``rate x (window time span) + slack`` of every other valid one: a sample farther away
    is broken.  A genuine fast motion never trips it; an isolated corrupt value always does once it is
    farther off than the motion the window allows."""
    n = len(t)
    if n < 5:
        return np.zeros(n, dtype=bool)
    x = x.reshape(n, -1)
    start = np.clip(np.arange(n) - 2, 0, n - 5)
    idx = start[:, None] + np.arange(5)
    med = np.median(x[idx], axis=1)  # (n, k)
    span = t[idx[:, 4]] - t[idx[:, 0]]
    return (np.abs(x - med) > (rate * span + slack)[:, None]).any(axis=1)


def implausible(stream: str, t: np.ndarray, v: np.ndarray, dropped: dict) -> np.ndarray:
    """A mask of the samples of one stream (rows of *v*, the reader's columns) that are impossible; the
    reasons are counted into *dropped*."""
    bad = np.zeros(len(t), dtype=bool)
    with np.errstate(invalid="ignore", over="ignore"):
        if stream == "imu":
            q = v[:, 0:4]
            given = np.isfinite(q).all(axis=1)  # NaN: the IMU gave no orientation (a note, not a drop)
            m = given & (np.abs(np.linalg.norm(np.where(given[:, None], q, 0.0), axis=1) - 1.0) > QUAT_NORM_TOL)
            _count(dropped, "not_unit_quaternion", m)
            bad |= m
            m = ~bad & ((np.abs(v[:, 4:7]) > GYRO_RANGE).any(axis=1) | (np.abs(v[:, 7:10]) > ACC_RANGE).any(axis=1))
            _count(dropped, "beyond_imu_range", m)
            bad |= m
        elif stream in ("gps", "gps_aux"):
            m = (np.abs(v[:, 0]) > 90.0) | (np.abs(v[:, 1]) > 180.0) | (np.abs(v[:, 2]) > ALT_MAX)
            _count(dropped, "off_the_globe", m)
            bad |= m
            ok = np.flatnonzero(~bad)
            if len(ok):
                lat0 = math.radians(float(np.median(v[ok, 0])))
                xy = np.stack([v[ok, 1] * EARTH_M_PER_DEG * math.cos(lat0), v[ok, 0] * EARTH_M_PER_DEG], axis=1)
                m = np.zeros(len(t), dtype=bool)
                m[ok] = spikes(t[ok], xy, GPS_SPEED_MAX, GPS_SLACK)
                _count(dropped, "impossible_speed", m)
                bad |= m
        elif stream == "joints":
            m = (np.abs(v[:, 0:2]) > JOINT_POS_MAX).any(axis=1) | (np.abs(v[:, 4:6]) > EFFORT_MAX).any(axis=1)
            _count(dropped, "impossible_value", m)
            bad |= m
            m = ~bad & (np.abs(v[:, 2:4]) > JOINT_SPEED_MAX).any(axis=1)
            _count(dropped, "beyond_motor_speed", m)
            bad |= m
            ok = np.flatnonzero(~bad)
            if len(ok):
                pos = v[ok, 0:2]
                if np.all(np.abs(pos) <= math.pi + 1e-6):  # angles published wrapped: compare them unwrapped
                    pos = np.unwrap(pos, axis=0)
                m = np.zeros(len(t), dtype=bool)
                m[ok] = spikes(t[ok], pos, JOINT_SPEED_MAX, JOINT_SLACK)
                _count(dropped, "impossible_jump", m)
                bad |= m
        elif stream in MAGNITUDE_MAX:
            m = (np.abs(v) > MAGNITUDE_MAX[stream]).any(axis=1)
            if stream == "battery":
                m |= v[:, 0] <= 0.0
            _count(dropped, "impossible_value", m)
            bad |= m
    return bad


def describe_clock(t0_s: float) -> str:
    """Words for the clock a stream's first stamp is on."""
    if t0_s > 3.0e8:  # after 1979: wall-clock (Unix epoch) time
        when = _dt.datetime.fromtimestamp(t0_s, _dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
        return f"epoch time (from {when})"
    return f"a clock from {t0_s:.3f} s (time since boot, or simulation time)"


def stream_offset(h: np.ndarray, rec: np.ndarray) -> tuple[int, int] | None:
    """(median, 10-90 % spread) of (recording time - header stamp) over the header-stamped samples, ns."""
    k = h != 0
    if not k.any():
        return None
    d = rec[k] - h[k]
    lo, med, hi = np.percentile(d, [10, 50, 90])
    return int(med), int(hi - lo)
