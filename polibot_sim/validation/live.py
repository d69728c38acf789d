"""Replay-driven live validation, the parts that are not ROS (used by the ``simulator`` node's
``drive_source:=joint_states`` mode and by the ``validator`` node).

* :class:`SprocketSpeedEstimator`: the sprocket speed over each control period from the *angle*
  increment of the replayed encoder positions (interpolated at the period's ends), as the offline
  :func:`polibot_sim.validation.replay_sim.simulate_bag` does; a message without positions is
  integrated from its velocities instead.
* :class:`FixInitialiser`: the paper's initial state: the first valid GNSS fix (status >= 0) and the
  IMU heading at that instant (the first IMU orientation stamped at or after the fix).
* :func:`world_origin_for`: the geodetic origin to give the twin's world frame so that the simulated
  antenna's initial position is exactly the first field fix (both sides then share the ENU origin).
* :class:`LiveMetrics`: E, E_p, E_psi from measured and simulated fixes and IMU headings as they arrive,
  paired by header stamp (simulation sampled at the measured stamps by linear interpolation), with the
  offline validation's E_p radius and d_mea smoothing.

Times are seconds of bag time (the header stamps); angles are radians.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from . import metrics as M
from . import result as R

TWO_PI = 2.0 * math.pi

def valid_orientation(q_wxyz, cov0: float = 0.0) -> bool:
    """An IMU orientation is usable: finite, not all zero, and not flagged absent (covariance[0] == -1)."""
    return cov0 != -1.0 and all(math.isfinite(v) for v in q_wxyz) and any(v != 0.0 for v in q_wxyz)


# --------------------------------------------------------------------------- sprocket speeds
class SprocketSpeedEstimator:
    """Left/right sprocket angle tracks from encoder samples; speed over [ta, tb] = angle increment / (tb - ta).

    The one implementation of the replay's drive: the live node feeds it sample by sample, and the offline
    :func:`polibot_sim.validation.replay_sim.simulate_bag` through :meth:`period_speeds`, so both drive the
    twin with the same speeds to the bit.  Incremental, in plain floats (numpy's per-call overhead on one row
    would cost several times as much per sample in the node's control period).

    ``add(t, position, velocity)``: *position* = (left, right) rad or None, *velocity* = (left, right)
    rad/s or None.  Positions are unwrapped sample to sample with ``np.unwrap``'s arithmetic, and the angle
    at a time is interpolated with ``np.interp``'s (``test/test_one_copy.py`` holds it to both, bit for bit).
    A sample with only velocities advances the track by the trapezoidal integral of the velocity.  Samples
    must come in stamp order: an older or equal stamp is dropped (counted in ``dropped``).

    ``speed(ta, tb)`` is None until a sample at or after *tb* has arrived (the increment is not known
    yet); before the first sample the track is flat (zero speed), as ``np.interp`` clamps offline.
    """

    def __init__(self, keep_s: float = 60.0):
        self.keep_s = float(keep_s)  # bag seconds of history kept behind the newest sample
        self.t: list[float] = []
        self.a: list[tuple[float, float]] = []  # track angles (left, right)
        self._raw: tuple[float, float] | None = None  # last raw position (None: the last sample had none)
        self._corr = [0.0, 0.0]  # np.unwrap's cumulative correction (track = raw + correction)
        self._vel: tuple[float, float] | None = None  # last velocity
        self.dropped = 0
        self.from_velocity = 0  # samples integrated from velocity (no position)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def latest(self) -> float:
        return self.t[-1] if self.t else -math.inf

    @staticmethod
    def _unwrap_step(d: float) -> float:
        """np.unwrap's correction for one increment *d* (period 2 pi, discontinuity pi)."""
        if abs(d) < math.pi:
            return 0.0
        dm = float(np.mod(d + math.pi, TWO_PI)) - math.pi
        if dm == -math.pi and d > 0:
            dm = math.pi
        return dm - d

    def add(self, t: float, position=None, velocity=None) -> bool:
        """Add one encoder sample; False when it was unusable (no finite data, or out of order)."""
        t = float(t)
        pos = tuple(float(v) for v in position) if position is not None else None
        vel = tuple(float(v) for v in velocity) if velocity is not None else None
        if pos is not None and not all(math.isfinite(v) for v in pos):
            pos = None
        if vel is not None and not all(math.isfinite(v) for v in vel):
            vel = None
        if (pos is None and vel is None) or (self.t and t <= self.t[-1]):
            self.dropped += 1
            return False
        if self.t and (pos is None or self._raw is None):  # integrate the velocity over the step
            prev, dt = self.a[-1], t - self.t[-1]
            v1 = vel if vel is not None else self._vel
            v0 = self._vel if self._vel is not None else v1
            a = (prev[0] + 0.5 * (v0[0] + v1[0]) * dt, prev[1] + 0.5 * (v0[1] + v1[1]) * dt) if v1 else prev
            if pos is not None:  # positions again: go on from the integrated track
                self._corr = [a[0] - pos[0], a[1] - pos[1]]
        elif pos is not None:
            if self._raw is not None:
                for i in range(2):
                    self._corr[i] += self._unwrap_step(pos[i] - self._raw[i])
            a = (pos[0] + self._corr[0], pos[1] + self._corr[1])
        else:  # the first sample, velocity only
            a = (0.0, 0.0)
        if pos is None:
            self.from_velocity += 1
        self._raw = pos
        self._vel = vel if vel is not None else self._vel
        self.t.append(t)
        self.a.append(a)
        if self.t[0] < t - self.keep_s and len(self.t) > 2:
            cut = bisect.bisect_left(self.t, t - self.keep_s) - 1
            if cut > 0:
                del self.t[:cut], self.a[:cut]
        return True

    def angle(self, t: float) -> tuple[float, float] | None:
        """Track angles at *t* (``np.interp``'s arithmetic; clamped before the first sample); None past the newest."""
        if not self.t or t > self.t[-1]:
            return None
        return self._angle(t)

    def _angle(self, t: float) -> tuple[float, float]:
        """Track angles at *t*, clamped at both ends as ``np.interp`` does (at least one sample)."""
        ts = self.t
        if t >= ts[-1]:
            return self.a[-1]
        if t <= ts[0]:
            return self.a[0]
        j = bisect.bisect_right(ts, t) - 1  # ts[j] <= t < ts[j + 1]
        if ts[j] == t:
            return self.a[j]
        (l0, r0), (l1, r1), x0, x1 = self.a[j], self.a[j + 1], ts[j], ts[j + 1]
        return (l1 - l0) / (x1 - x0) * (t - x0) + l0, (r1 - r0) / (x1 - x0) * (t - x0) + r0

    def speed(self, ta: float, tb: float) -> tuple[float, float] | None:
        """Mean sprocket speeds (left, right), rad/s, over [ta, tb]; None until a sample at or after tb arrived."""
        b = self.angle(tb)
        if b is None:
            return None
        a = self.angle(ta)
        dt = tb - ta
        return (b[0] - a[0]) / dt, (b[1] - a[1]) / dt

    def period_speed(self, t0: float, dt: float, k: int) -> tuple[float, float] | None:
        """Speed over control period *k* from *t0*: [t0 + dt k, t0 + dt (k + 1)], with the offline's arithmetic
        (the ends are ``t0 + dt * k`` and the increment is divided by *dt*)."""
        b = self.angle(t0 + dt * float(k + 1))
        if b is None:
            return None
        a = self.angle(t0 + dt * float(k))
        return (b[0] - a[0]) / dt, (b[1] - a[1]) / dt

    @classmethod
    def period_speeds(cls, t, position, t0: float, dt: float, n: int) -> np.ndarray:
        """Speeds (n, 2) over control periods 0 .. n-1 from *t0* of a whole recording of positions (N, 2),
        as the live estimator gives them sample by sample (a period ending past the last sample takes the
        last angle, as ``np.interp`` clamps)."""
        est = cls(keep_s=math.inf)
        for tk, pk in zip(np.asarray(t, dtype=float).tolist(), np.asarray(position, dtype=float).tolist()):
            est.add(tk, pk)
        if not est.t:
            raise ValueError("period_speeds needs at least one finite encoder sample")
        ang = [est._angle(t0 + dt * float(k)) for k in range(n + 1)]
        return np.array([((b[0] - a[0]) / dt, (b[1] - a[1]) / dt) for a, b in zip(ang, ang[1:])]).reshape(n, 2)


def stamp_seconds(sec: int, nanosec: int) -> float:
    """A header stamp in seconds, with the bag reader's arithmetic (integer nanoseconds times 1e-9)."""
    return float(int(sec) * 1_000_000_000 + int(nanosec)) * 1e-9


# --------------------------------------------------------------------------- initial state
@dataclass
class InitialState:
    t0: float  # s, stamp of the first valid fix
    yaw0: float  # rad, ENU heading from the IMU at t0
    fix: tuple[float, float, float]  # (lat deg, lon deg, alt m) of the first valid fix (alt 0 when unknown)


class FixInitialiser:
    """Waits for the first valid fix (status >= 0, finite latitude/longitude) and the IMU heading at it.

    The heading is the first usable IMU orientation stamped at or after the fix (the paper's start, and the
    offline replay's where the robot moves at the fix; standing there, the offline replay averages the
    standstill's samples, :func:`~polibot_sim.validation.replay_sim.initial_state`, which a live chain could
    only do by waiting for the first motion); IMU samples that arrive before the fix are kept for a while,
    since topics are not ordered with each other.  ``state`` is the :class:`InitialState` once both are known,
    else None.
    """

    def __init__(self, imu_keep: int = 500):
        self.fix: tuple[float, float, float, float] | None = None  # (t, lat, lon, alt)
        self._imu: list[tuple[float, float]] = []  # (t, yaw), stamp order
        self.imu_keep = int(imu_keep)
        self.state: InitialState | None = None
        self.no_fix = 0  # fixes seen with status < 0 or non-finite coordinates

    def add_fix(self, t: float, lat: float, lon: float, alt: float, status: int) -> InitialState | None:
        if self.fix is None:
            if status < 0 or not (math.isfinite(lat) and math.isfinite(lon)):
                self.no_fix += 1
                return None
            self.fix = (float(t), float(lat), float(lon), float(alt) if math.isfinite(alt) else 0.0)
            self._imu = [s for s in self._imu if s[0] >= t]
        return self._try()

    def add_imu(self, t: float, q_wxyz, cov0: float = 0.0) -> InitialState | None:
        if self.state is not None or not valid_orientation(q_wxyz, cov0):
            return self.state
        if self.fix is not None and t < self.fix[0]:
            return None
        yaw = float(M.yaw_from_quat(np.asarray(q_wxyz, dtype=float)))
        bisect.insort(self._imu, (float(t), yaw))
        if len(self._imu) > self.imu_keep:
            del self._imu[0]
        return self._try()

    def _try(self) -> InitialState | None:
        if self.state is None and self.fix is not None and self._imu:
            t0, lat, lon, alt = self.fix
            self.state = InitialState(t0, self._imu[0][1], (lat, lon, alt))
        return self.state


def world_origin_for(fix, antenna_world) -> tuple[float, float, float]:
    """Geodetic origin (lat, lon, alt) of the twin's ENU world frame that puts the antenna, at world position
    *antenna_world* (m), exactly at *fix* (lat deg, lon deg, alt m): the world origin lies at
    ``-antenna_world`` in the ENU frame of the fix."""
    import pymap3d

    e, n, u = (float(v) for v in antenna_world)
    lat, lon, alt = pymap3d.enu2geodetic(-e, -n, -u, fix[0], fix[1], fix[2], deg=True)
    return float(lat), float(lon), float(alt)


# --------------------------------------------------------------------------- metrics
class _Series:
    """Samples (t, values...) kept in stamp order; duplicates (same stamp) dropped."""

    def __init__(self, width: int):
        self.t: list[float] = []
        self.v: list[tuple] = []
        self.width = width

    def add(self, t: float, *vals) -> None:
        t = float(t)
        if self.t and t <= self.t[-1]:
            i = bisect.bisect_left(self.t, t)
            if i < len(self.t) and self.t[i] == t:
                return
            self.t.insert(i, t)
            self.v.insert(i, vals)
            return
        self.t.append(t)
        self.v.append(vals)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.t, dtype=float), np.asarray(self.v, dtype=float).reshape(-1, self.width)

    def __len__(self) -> int:
        return len(self.t)


class LiveMetrics:
    """The paper's metrics on the run so far.

    ``add_measured_fix`` / ``add_sim_fix`` take (t, lat, lon, alt, status); fixes with status < 0 or
    non-finite coordinates are ignored.  ``add_measured_imu`` / ``add_sim_imu`` take (t, q_wxyz, cov0).
    The ENU origin is the first valid measured fix for both sides.  :meth:`compute` samples the
    simulation at the measured stamps inside the simulated span (linear interpolation of ENU positions
    and of the unwrapped simulated heading) and returns a dict: ``E``, ``E_p``, ``E_psi_deg``,
    ``samples_used``, ``samples_excluded_near_origin``, ``d_mea_m``, ``gps_pairs``,
    ``imu_pairs``, ``t_first``, ``t_last`` (NaN metrics until there are two pairs) and
    ``measured_fixes_after_sim`` (measured fixes stamped after the newest simulated one: not paired, yet).
    """

    def __init__(self, ep_min_radius: float | None = None, smooth_s: float = R.D_MEA_SMOOTH_S):
        self.ep_min_radius = R.EP_MIN_RADIUS if ep_min_radius is None else float(ep_min_radius)
        self.smooth_s = float(smooth_s)
        self.origin: tuple[float, float, float] | None = None
        self.mea_fix, self.sim_fix = _Series(3), _Series(3)
        self.mea_yaw, self.sim_yaw = _Series(1), _Series(1)

    @staticmethod
    def _fix_ok(lat, lon, status) -> bool:
        return status >= 0 and math.isfinite(lat) and math.isfinite(lon)

    def add_measured_fix(self, t, lat, lon, alt, status=0) -> None:
        if not self._fix_ok(lat, lon, status):
            return
        alt = float(alt) if math.isfinite(alt) else 0.0
        if self.origin is None:
            self.origin = (float(lat), float(lon), alt)
        self.mea_fix.add(t, lat, lon, alt)

    def add_sim_fix(self, t, lat, lon, alt, status=0) -> None:
        if self._fix_ok(lat, lon, status):
            self.sim_fix.add(t, lat, lon, float(alt) if math.isfinite(alt) else 0.0)

    def add_measured_imu(self, t, q_wxyz, cov0: float = 0.0) -> None:
        if valid_orientation(q_wxyz, cov0):
            self.mea_yaw.add(t, float(M.yaw_from_quat(np.asarray(q_wxyz, dtype=float))))

    def add_sim_imu(self, t, q_wxyz, cov0: float = 0.0) -> None:
        if valid_orientation(q_wxyz, cov0):
            self.sim_yaw.add(t, float(M.yaw_from_quat(np.asarray(q_wxyz, dtype=float))))

    def _enu(self, s: _Series) -> tuple[np.ndarray, np.ndarray]:
        t, v = s.arrays()
        if not len(t):
            return t, np.zeros((0, 2))
        return t, M.geodetic_to_enu(v[:, 0], v[:, 1], v[:, 2], self.origin)[:, :2]

    def compute(self) -> dict:
        """The metrics of the run so far (:mod:`.result`'s functions and names) and the pairing counts."""
        nan = float("nan")
        out = {"E": nan, "E_p": nan, "E_psi_deg": nan, "samples_used": 0, "samples_excluded_near_origin": 0,
               "d_mea_m": nan, "gps_pairs": 0, "imu_pairs": 0, "t_first": nan, "t_last": nan,
               "ep_min_radius_m": self.ep_min_radius, "measured_fixes": len(self.mea_fix),
               "sim_fixes": len(self.sim_fix), "measured_imu": len(self.mea_yaw), "sim_imu": len(self.sim_yaw),
               "measured_fixes_after_sim": 0}
        if self.origin is None or len(self.sim_fix) < 2:
            return out
        ts, rs = self._enu(self.sim_fix)
        tm, rm = self._enu(self.mea_fix)
        out["measured_fixes_after_sim"] = int((tm > ts[-1]).sum())
        tm, rm, r_sim, _ = R.pair_positions(tm, rm, ts, rs)
        if len(tm) >= 2:
            pos = R.position_metrics(rm, r_sim, R.measured_distance(tm, rm, self.smooth_s), self.ep_min_radius)
            out.update({k: pos[k] for k in ("E", "E_p", "samples_used", "samples_excluded_near_origin", "d_mea_m")},
                       gps_pairs=int(len(tm)), t_first=float(tm[0]), t_last=float(tm[-1]))
        if len(self.sim_yaw) >= 2 and len(self.mea_yaw):
            tsy, ys = self.sim_yaw.arrays()
            tmy, ym = self.mea_yaw.arrays()
            k = (tmy >= tsy[0]) & (tmy <= tsy[-1])
            if k.sum() >= 1:
                psi_mea = np.unwrap(ym[k, 0])
                psi_sim = np.interp(tmy[k], tsy, np.unwrap(ys[:, 0]))
                out.update(R.heading_metrics(psi_mea, psi_sim), imu_pairs=int(k.sum()))
        return out
