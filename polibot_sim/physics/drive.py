"""POLIBOT's drive logic, as the robot's controller does it: no ROS here.

* :func:`track_speeds`: skid-steer kinematics, body twist (v, w) to left/right
  track speeds ``v_l = v - w B/2``, ``v_r = v + w B/2`` (B = ``geometry.track_gauge``),
  scaled together so neither exceeds ``drive.max_speed`` (the curvature is kept);
  sprocket speed = track speed / pitch radius.
* :class:`RateLimiter`: per-track acceleration limit ``drive.max_accel``.
* :class:`PISpeedLoop`: one PI loop per side, sprocket speed error (rad/s) to a
  motor voltage (gains ``drive.speed_loop_kp`` V s/rad, ``drive.speed_loop_ki`` V/rad),
  divided by the battery voltage into a PWM duty clamped to [-1, 1]; the integrator
  stops integrating while the output saturates in the error's direction (anti-windup).
* :class:`Watchdog`: no command for ``cmd_timeout`` -> stop.
* :class:`DriveController`: the above plus the command sources (velocity command or
  raw PWM; the newest wins); ``update()`` says what to apply for one control period:
  a duty (PI loop through the motor model, or PWM) or sprocket speeds for the twin's
  ideal servo.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def track_speeds(v: float, w: float, track_gauge: float, max_speed: float | None = None) -> np.ndarray:
    """Left/right track speeds (m/s) of the body twist (v m/s, w rad/s).

    With *max_speed*, both are scaled by the same factor so that the faster one
    is at most *max_speed*: the ratio, hence the path curvature, is kept.
    """
    half = 0.5 * track_gauge
    vt = np.array([v - w * half, v + w * half], dtype=float)
    if max_speed is not None:
        peak = float(np.max(np.abs(vt)))
        if peak > max_speed:
            vt *= max_speed / peak
    return vt


def body_twist(v_left: float, v_right: float, track_gauge: float) -> tuple[float, float]:
    """Inverse kinematics (no slip): track speeds to (v, w)."""
    return 0.5 * (v_left + v_right), (v_right - v_left) / track_gauge


class RateLimiter:
    """Moves a vector toward its target at no more than *rate* units per second, element-wise."""

    def __init__(self, rate: float, n: int = 2):
        self.rate = float(rate)
        self.value = np.zeros(n)

    def reset(self, value=0.0) -> None:
        self.value = np.broadcast_to(np.asarray(value, dtype=float), self.value.shape).copy()

    def update(self, target, dt: float) -> np.ndarray:
        step = self.rate * dt
        d = np.asarray(target, dtype=float) - self.value
        self.value = self.value + np.minimum(np.maximum(d, -step), step)  # np.clip is slower on 2 elements
        return self.value.copy()


class PISpeedLoop:
    """Per-side PI loop: sprocket speed error to PWM duty (V / V_battery), |duty| <= 1, with anti-windup."""

    def __init__(self, kp: float, ki: float, n: int = 2):
        self.kp, self.ki = float(kp), float(ki)
        self.integral = np.zeros(n)  # V (ki times the integrated error)

    def reset(self) -> None:
        self.integral[:] = 0.0

    def update(self, target, measured, battery_voltage: float, dt: float) -> np.ndarray:
        e = np.asarray(target, dtype=float) - np.asarray(measured, dtype=float)
        vb = max(float(battery_voltage), 1e-6)
        trial = self.integral + self.ki * e * dt
        u = (self.kp * e + trial) / vb
        # conditional integration: keep the integral where the output saturates and the error pushes further out
        winding = (np.abs(u) > 1.0) & (np.sign(u) == np.sign(e))
        self.integral = np.where(winding, self.integral, trial)
        # and never let the integral alone exceed the full voltage
        self.integral = np.clip(self.integral, -vb, vb)
        u = (self.kp * e + self.integral) / vb
        return np.clip(u, -1.0, 1.0)


class Watchdog:
    """Expired when no command was fed for longer than *timeout* seconds (any clock; the simulator's).

    Expiry is an event, not a comparison redone at each look: once a check finds the command older than the
    timeout, it stays expired until the next :meth:`feed`, whatever the timeout is set to afterwards (raising
    it must not revive a stale command).  :meth:`set_timeout` settles the old timeout at *now* first.
    """

    def __init__(self, timeout: float):
        self.timeout = float(timeout)
        self.last: float | None = None
        self._expired = True  # nothing fed yet

    def feed(self, now: float) -> None:
        self.last = float(now)
        self._expired = False

    def reset(self) -> None:
        self.last = None
        self._expired = True

    def set_timeout(self, timeout: float, now: float) -> None:
        self.expired(now)  # an expiry under the old timeout happened, and stays
        self.timeout = float(timeout)

    def expired(self, now: float) -> bool:
        if not self._expired and (now - self.last) > self.timeout + 1e-9:
            self._expired = True
        return self._expired


@dataclass(frozen=True)
class DriveParams:
    track_gauge: float
    sprocket_radius: float
    max_speed: float
    max_accel: float
    kp: float
    ki: float

    @classmethod
    def from_config(cls, cfg) -> "DriveParams":
        return cls(cfg["geometry.track_gauge"], cfg["geometry.sprocket_pitch_radius"], cfg["drive.max_speed"],
                   cfg["drive.max_accel"], cfg["drive.speed_loop_kp"], cfg["drive.speed_loop_ki"])


SPEED_CONTROLS = ("pi", "servo")


@dataclass
class DriveOutput:
    kind: str  # 'duty': apply with Twin.set_duty; 'speed': apply with Twin.set_sprocket_speed
    value: np.ndarray  # [left, right]: duty in [-1, 1] or sprocket speed, rad/s
    source: str  # the command source in force: 'cmd_vel', 'pwm' or 'none' (never commanded)
    stopped: bool  # the watchdog has stopped the motors
    target_speed: np.ndarray  # sprocket speed targets, rad/s, after the limits (zeros in PWM mode)

    def apply(self, twin) -> None:
        if self.kind == "duty":
            twin.set_duty(*self.value)
        else:
            twin.set_sprocket_speed(*self.value)


class DriveController:
    """Command sources, limits, speed loop and watchdog of the drive, stepped once per control period.

    ``set_velocity(v, w, now)`` or ``set_pwm(left, right, now)`` set the command (the newest source wins);
    ``update(now, sprocket_speed, battery_voltage, dt)`` returns what to apply for the next period.
    Velocity commands become rate-limited sprocket speed targets, then either a duty from the PI loop
    through the motor model (``speed_control='pi'``, the robot's own controller) or the targets themselves
    for the twin's ideal speed servo (``'servo'``, as the paper drives its model).  PWM commands are
    duties, clamped to [-1, 1].  When the watchdog expires the speed targets drop to zero at once (the
    hardware stops; no ramp) and a PWM duty goes to zero.  Before any command the tracks are held at zero
    speed.
    """

    def __init__(self, params: DriveParams, cmd_timeout: float = 0.5, speed_control: str = "pi"):
        if speed_control not in SPEED_CONTROLS:
            raise ValueError(f"speed_control must be one of {SPEED_CONTROLS}, got {speed_control!r}")
        self.p = params
        self.speed_control = speed_control
        self.limiter = RateLimiter(params.max_accel)
        self.pi = PISpeedLoop(params.kp, params.ki)
        self.watchdog = Watchdog(cmd_timeout)
        self.reset()

    @classmethod
    def from_config(cls, cfg, cmd_timeout: float = 0.5, speed_control: str = "pi") -> "DriveController":
        return cls(DriveParams.from_config(cfg), cmd_timeout, speed_control)

    def reset(self) -> None:
        self.source = "none"
        self._track_cmd = np.zeros(2)
        self._pwm = np.zeros(2)
        self._enter_velocity = True
        self.limiter.reset(0.0)
        self.pi.reset()
        self.watchdog.reset()
        self._stopped = True  # nothing fed yet: the watchdog reads expired

    def set_velocity(self, v: float, w: float, now: float) -> None:
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f"velocity command must be finite, got linear {v}, angular {w}")
        if self.source != "cmd_vel":
            self._enter_velocity = True
        self.source = "cmd_vel"
        self._track_cmd = track_speeds(v, w, self.p.track_gauge, self.p.max_speed)
        self.watchdog.feed(now)

    def set_pwm(self, left: float, right: float, now: float) -> None:
        d = np.array([left, right], dtype=float)
        if not np.isfinite(d).all():
            raise ValueError(f"PWM duty must be finite, got {d.tolist()}")
        self.source = "pwm"
        self._pwm = np.clip(d, -1.0, 1.0)
        self.watchdog.feed(now)

    def update(self, now: float, sprocket_speed, battery_voltage: float, dt: float) -> DriveOutput:
        omega = np.asarray(sprocket_speed, dtype=float)
        stopped = self.watchdog.expired(now)
        just_stopped, self._stopped = stopped and not self._stopped, stopped
        if self.source == "pwm":
            self._enter_velocity = True
            return DriveOutput("duty", np.zeros(2) if stopped else self._pwm.copy(), "pwm", stopped, np.zeros(2))
        r = self.p.sprocket_radius
        if self._enter_velocity:
            # bumpless entry into velocity control: ramp from the tracks' present speed, fresh integrator
            self.limiter.reset(omega * r)
            self.pi.reset()
            self._enter_velocity = False
        if stopped:
            if just_stopped:  # the watchdog's stop: zero set-point and a fresh loop (no wound-up drive)
                self.pi.reset()
            self.limiter.reset(0.0)
            target = np.zeros(2)
        else:
            target = self.limiter.update(self._track_cmd, dt) / r
        if self.speed_control == "servo":
            return DriveOutput("speed", target.copy(), self.source, stopped, target)
        return DriveOutput("duty", self.pi.update(target, omega, battery_voltage, dt), self.source, stopped, target)
