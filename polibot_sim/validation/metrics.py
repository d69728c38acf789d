"""Validation metrics of the seed paper (Section 3.2, Eqs. 11-14), plus error diagnostics.

Pure numpy (and pymap3d for the geodetic conversion): no I/O, no ROS, no plotting.
The conventions follow ``/work/shared/reference/interface.md`` ("Validation metrics"):

* positions are local ENU coordinates (metres) around the run's first valid fix;
  arrays are ``(N, 2)`` (east, north) or ``(N, 3)`` (east, north, up);
* the simulation is sampled at the measured timestamps, so ``r_mea[k]`` and
  ``r_sim[k]`` belong to the same instant;
* angles are radians on input, the heading error is reported in degrees;
* non-finite samples (a GPS fix with no solution, a guarded division) are left
  out of every statistic rather than poisoning it.

Metrics
-------
``E = 100 d / d_mea``                                   (Eq. 12) :func:`final_error_E`
``E_p = 100 sqrt(mean_k |r_mea,k - r_sim,k|^2 / |r_mea,k|^2)``  (Eq. 13) :func:`position_error_Ep`
``E_psi = sqrt(mean_k wrap(psi_mea,k - psi_sim,k)^2)``  (Eq. 14) :func:`heading_error_Epsi`
``T_sum = eta C V / omega_mean``                        (Eq. 11) :func:`torque_from_battery`
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..common import pitch_roll_from_quat, wrap_angle, yaw_from_quat

__all__ = [
    "PHASES",
    "geodetic_to_enu",
    "path_length",
    "cumulative_distance",
    "final_error_E",
    "position_error_Ep",
    "heading_error_Epsi",
    "torque_from_battery",
    "torque_rms_error",
    "rms",
    "yaw_from_quat",
    "pitch_roll_from_quat",
    "wrap_angle",
    "speed_from_positions",
    "yaw_rate_from_heading",
    "manoeuvre_phases",
    "error_by_phase",
    "worst_windows",
]

#: Manoeuvre phase labels, in display order.
PHASES = ("straight", "pivot", "curve", "stopped")


# --------------------------------------------------------------------------- helpers
def _positions(r, name: str) -> np.ndarray:
    a = np.asarray(r, dtype=float)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ValueError(f"{name} must be an (N, 2) or (N, 3) array of ENU positions, got shape {a.shape}")
    return a


def _pair(r_mea, r_sim) -> tuple[np.ndarray, np.ndarray]:
    a = _positions(r_mea, "r_mea")
    b = _positions(r_sim, "r_sim")
    if a.shape != b.shape:
        raise ValueError(f"r_mea {a.shape} and r_sim {b.shape} must have the same shape "
                         "(sample the simulation at the measured timestamps)")
    return a, b


def _vec(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    return a


def rms(x) -> float:
    """Root mean square of the finite entries of ``x`` (NaN/inf ignored); NaN when none is finite."""
    a = np.asarray(x, dtype=float).ravel()
    a = a[np.isfinite(a)]
    if a.size == 0:
        return float("nan")
    return float(np.sqrt(np.mean(a * a)))


# --------------------------------------------------------------------------- positions
def geodetic_to_enu(lat, lon, alt, origin: Sequence[float] | None = None) -> np.ndarray:
    """WGS84 geodetic (degrees, degrees, metres) to local ENU (metres), shape ``(N, 3)``.

    ``origin = (lat0, lon0, alt0)``; when ``None`` the first sample whose three
    coordinates are finite is the origin (the run's first valid fix). Non-finite
    input samples come out as NaN rows.
    """
    import pymap3d

    la = np.atleast_1d(np.asarray(lat, dtype=float))
    lo = np.atleast_1d(np.asarray(lon, dtype=float))
    al = np.atleast_1d(np.asarray(alt, dtype=float))
    la, lo, al = np.broadcast_arrays(la, lo, al)
    if la.ndim != 1:
        raise ValueError(f"lat/lon/alt must be 1-D, got shape {la.shape}")
    if origin is None:
        ok = np.isfinite(la) & np.isfinite(lo) & np.isfinite(al)
        if not ok.any():
            raise ValueError("no finite geodetic fix to use as the ENU origin")
        i = int(np.argmax(ok))
        origin = (la[i], lo[i], al[i])
    lat0, lon0, alt0 = (float(v) for v in origin)
    e, n, u = pymap3d.geodetic2enu(la, lo, al, lat0, lon0, alt0, deg=True)
    return np.column_stack([np.asarray(e, float), np.asarray(n, float), np.asarray(u, float)])


def cumulative_distance(r) -> np.ndarray:
    """Distance travelled along ``r`` up to each sample, ``(N,)`` metres; non-finite steps add 0."""
    a = _positions(r, "r")
    if len(a) == 0:
        return np.zeros(0)
    step = np.linalg.norm(np.diff(a, axis=0), axis=1)
    step[~np.isfinite(step)] = 0.0
    return np.concatenate([[0.0], np.cumsum(step)])


def path_length(r) -> float:
    """Length (metres) of the polyline ``r`` ``(N, 2|3)``, skipping non-finite samples."""
    a = _positions(r, "r")
    a = a[np.all(np.isfinite(a), axis=1)]
    if len(a) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(a, axis=0), axis=1)))


def final_error_E(r_mea, r_sim, d_mea: float | None = None) -> float:
    """Final-position error, percent (paper Eq. 12): ``E = 100 d / d_mea``.

    ``d`` is the distance between the final measured and simulated positions (the
    last sample where both are finite); ``d_mea`` defaults to
    :func:`path_length` of ``r_mea`` (the paper's 23.88 m). NaN when ``d_mea`` is
    zero (a run that never moved has no relative final error) or no pair is finite.
    """
    a, b = _pair(r_mea, r_sim)
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    if not ok.any():
        return float("nan")
    k = int(np.flatnonzero(ok)[-1])
    d = float(np.linalg.norm(a[k] - b[k]))
    d_mea = path_length(a) if d_mea is None else float(d_mea)
    if not d_mea > 0.0:
        return float("nan")
    return 100.0 * d / d_mea


def position_error_Ep(r_mea, r_sim, min_radius: float = 0.5) -> tuple[float, int, int]:
    """Average local relative position error, percent (paper Eq. 13).

    ``E_p = 100 sqrt(mean_k |r_mea,k - r_sim,k|^2 / |r_mea,k|^2)`` over the samples used.
    The ratio is undefined near the origin, so samples with ``|r_mea,k| < min_radius``
    (metres) are left out; samples with a non-finite coordinate are left out too.

    Returns ``(Ep_percent, n_used, n_excluded)`` with ``n_used + n_excluded == N``
    (``n_excluded`` counts both kinds of left-out sample). ``Ep`` is NaN when no
    sample is usable.
    """
    a, b = _pair(r_mea, r_sim)
    rad = np.linalg.norm(a, axis=1)
    finite = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    use = finite & (rad >= float(min_radius)) & (rad > 0.0)
    n_used = int(use.sum())
    n_excluded = int(len(a) - n_used)
    if n_used == 0:
        return float("nan"), 0, n_excluded
    rel2 = np.sum((a[use] - b[use]) ** 2, axis=1) / rad[use] ** 2
    return 100.0 * float(np.sqrt(np.mean(rel2))), n_used, n_excluded


def heading_error_Epsi(psi_mea, psi_sim) -> float:
    """RMS heading error, degrees (paper Eq. 14); inputs in radians.

    Each difference ``psi_mea,k - psi_sim,k`` is wrapped to (-180, 180] degrees
    before squaring, so 179 deg vs -179 deg is a 2 deg error. Non-finite pairs
    are ignored; NaN when none is finite.
    """
    a = _vec(psi_mea, "psi_mea")
    b = _vec(psi_sim, "psi_sim")
    if a.shape != b.shape:
        raise ValueError(f"psi_mea {a.shape} and psi_sim {b.shape} must have the same length")
    return math.degrees(rms(wrap_angle(a - b)))


# --------------------------------------------------------------------------- torque
def torque_from_battery(current, voltage, omega_mean, eta, omega_min: float = 0.1):
    """Overall drive torque estimated from the battery drain (paper Eq. 11), N m.

    ``T_sum = eta * C * V / omega_mean`` with ``C`` the overall battery current (A),
    ``V`` the battery voltage (V), ``omega_mean`` the mean of the left and right
    motor speeds (rad/s) and ``eta`` the average motor efficiency. Where
    ``|omega_mean| < omega_min`` (rad/s) the estimate is meaningless (division by
    ~0 at standstill) and NaN is returned. Arrays broadcast; scalars give a float.
    """
    c = np.asarray(current, dtype=float)
    v = np.asarray(voltage, dtype=float)
    w = np.asarray(omega_mean, dtype=float)
    e = np.asarray(eta, dtype=float)
    c, v, w, e = np.broadcast_arrays(c, v, w, e)
    out = np.full(w.shape, np.nan)
    ok = np.isfinite(w) & (np.abs(w) >= float(omega_min))
    out[ok] = e[ok] * c[ok] * v[ok] / w[ok]
    return float(out) if out.ndim == 0 else out


def torque_rms_error(T_est, T_sim) -> tuple[float, float]:
    """RMS error between the estimated (Eq. 11) and simulated overall torque.

    Returns ``(rms_Nm, rms_pct)`` where ``rms_Nm = rms(T_est - T_sim)`` and
    ``rms_pct = 100 * rms(T_est - T_sim) / rms(T_est)`` -- the RMS percentage
    error, i.e. the RMS error relative to the RMS of the estimate (the paper's
    0.0684 N m and 8.02 %). Pairs with a non-finite member (e.g. the NaN of the
    standstill guard) are left out.
    """
    a = _vec(T_est, "T_est")
    b = _vec(T_sim, "T_sim")
    if a.shape != b.shape:
        raise ValueError(f"T_est {a.shape} and T_sim {b.shape} must have the same length")
    ok = np.isfinite(a) & np.isfinite(b)
    err = rms(a[ok] - b[ok])
    ref = rms(a[ok])
    pct = 100.0 * err / ref if ref > 0 else float("nan")
    return err, pct


# --------------------------------------------------------------------------- diagnostics
def _fill_nan(x: np.ndarray) -> np.ndarray:
    ok = np.isfinite(x)
    if ok.all() or not ok.any():
        return np.where(ok, x, 0.0)
    idx = np.arange(len(x))
    return np.interp(idx, idx[ok], x[ok])


def _median_filter(x: np.ndarray, half: int) -> np.ndarray:
    if half <= 0 or len(x) < 3:
        return x.copy()
    pad = np.pad(x, half, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1)
    return np.median(win, axis=1)


def _runs(labels: np.ndarray) -> list[list]:
    """[[label, start, stop), ...] runs of equal labels."""
    if len(labels) == 0:
        return []
    cut = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts = np.concatenate([[0], cut])
    stops = np.concatenate([cut, [len(labels)]])
    return [[labels[s], int(s), int(e)] for s, e in zip(starts, stops)]


def _central_diff(t: np.ndarray, y: np.ndarray, baseline_s: float) -> np.ndarray:
    """(y(t + h) - y(t - h)) / (2h) with h = baseline_s / 2, by linear interpolation, clipped at the ends."""
    ok = np.isfinite(t) & np.all(np.isfinite(y.reshape(len(y), -1)), axis=1)
    out = np.full(y.shape, np.nan)
    if ok.sum() < 2:
        return out
    tt, yy = t[ok], y[ok]
    h = 0.5 * float(baseline_s)
    ta = np.clip(t - h, tt[0], tt[-1])
    tb = np.clip(t + h, tt[0], tt[-1])
    span = tb - ta
    cols = yy.reshape(len(yy), -1)
    ya = np.column_stack([np.interp(ta, tt, c) for c in cols.T])
    yb = np.column_stack([np.interp(tb, tt, c) for c in cols.T])
    with np.errstate(divide="ignore", invalid="ignore"):
        d = (yb - ya) / span[:, None]
    d[span <= 0] = np.nan
    return d.reshape((len(t),) + y.shape[1:])


def speed_from_positions(t, r, baseline_s: float = 1.0) -> np.ndarray:
    """Ground speed (m/s) from positions by a central difference over ``baseline_s`` seconds.

    A baseline of a second keeps GNSS noise (a few cm at 10 Hz) from reading as
    tens of cm/s of speed. Non-finite positions are skipped (interpolated over).
    """
    tt = _vec(t, "t")
    a = _positions(r, "r")
    if len(a) != len(tt):
        raise ValueError(f"t ({len(tt)}) and r ({len(a)}) must have the same length")
    return np.linalg.norm(_central_diff(tt, a[:, :2], baseline_s), axis=1)


def yaw_rate_from_heading(t, psi, baseline_s: float = 0.5) -> np.ndarray:
    """Yaw rate (rad/s) from an absolute heading (rad), unwrapped, central difference over ``baseline_s``."""
    tt = _vec(t, "t")
    p = _vec(psi, "psi")
    if len(p) != len(tt):
        raise ValueError(f"t ({len(tt)}) and psi ({len(p)}) must have the same length")
    ok = np.isfinite(p)
    u = np.full(p.shape, np.nan)
    if ok.any():
        u[ok] = np.unwrap(p[ok])
    return _central_diff(tt, u, baseline_s)


def manoeuvre_phases(t, yaw_rate, speed, turn_rate: float = 0.15, stop_speed: float = 0.05,
                     pivot_radius: float = 0.5, smooth_s: float = 1.0,
                     min_phase_s: float = 1.0) -> np.ndarray:
    """Label each sample as ``"straight"``, ``"pivot"``, ``"curve"`` or ``"stopped"``.

    Inputs: time ``t`` (s), yaw rate (rad/s) and ground speed (m/s, sign ignored).
    After smoothing, with ``w = |yaw_rate|``, ``v = |speed|``:

    * ``stopped``  -- ``v < stop_speed`` and ``w < turn_rate``;
    * ``pivot``    -- turning on the spot: ``w >= turn_rate`` and either
      ``v < stop_speed`` or the turning radius ``v / w < pivot_radius`` (m) -- a
      skid-steer spot turn drifts a little and GNSS speed is noisy, so some cm/s
      of centre speed while turning fast is still a pivot (default 0.5 m, about
      the 0.615 m track gauge: the inner track is nearly still or reversing);
    * ``curve``    -- ``w >= turn_rate`` with a turning radius ``>= pivot_radius``;
    * ``straight`` -- ``v >= stop_speed`` and ``w < turn_rate``.

    Defaults: ``turn_rate = 0.15 rad/s`` (about 8.6 deg/s, well above gyro noise
    and bias) and ``stop_speed = 0.05 m/s`` (about GNSS speed noise). A gentle arc
    turns slower than ``turn_rate`` (the paper's 30 m circle at 0.65 m/s is
    0.022 rad/s) and is labelled ``straight``; pass a smaller ``turn_rate`` to
    separate such arcs.

    Speed derived from GNSS fixes should be differenced over about a second
    (:func:`speed_from_positions`), or 3 cm of fix noise reads as 0.2 m/s.

    Smoothing, so single samples do not flip labels: NaNs are interpolated, both
    signals go through a running median over ``smooth_s`` seconds, and then any
    run of one label shorter than ``min_phase_s`` seconds is merged into its
    longer neighbour (shortest runs first).

    Returns an ``(N,)`` array of str.
    """
    tt = _vec(t, "t")
    wr = _vec(yaw_rate, "yaw_rate")
    sp = _vec(speed, "speed")
    if not (len(tt) == len(wr) == len(sp)):
        raise ValueError(f"t ({len(tt)}), yaw_rate ({len(wr)}) and speed ({len(sp)}) must have the same length")
    n = len(tt)
    if n == 0:
        return np.array([], dtype="<U8")
    dts = np.diff(tt)
    dts = dts[np.isfinite(dts) & (dts > 0)]
    dt = float(np.median(dts)) if dts.size else 1.0
    half = int(round(0.5 * smooth_s / dt)) if smooth_s > 0 else 0
    w = _median_filter(np.abs(_fill_nan(wr)), half)
    v = _median_filter(np.abs(_fill_nan(sp)), half)

    turning = w >= turn_rate
    slow = v < stop_speed
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = np.where(w > 0, v / np.where(w > 0, w, 1.0), np.inf)
    pivot = turning & (slow | (radius < pivot_radius))
    labels = np.where(pivot, "pivot", np.where(turning, "curve", np.where(slow, "stopped", "straight"))).astype("<U8")

    # merge short runs into the longer neighbour, shortest first
    if min_phase_s > 0 and n > 1:
        while True:
            runs = _runs(labels)
            if len(runs) < 2:
                break
            dur = [(tt[min(e, n - 1)] - tt[s]) if e < n else (tt[n - 1] - tt[s] + dt) for _, s, e in runs]
            short = [i for i, d in enumerate(dur) if d < min_phase_s]
            if not short:
                break
            i = min(short, key=lambda j: dur[j])
            left = dur[i - 1] if i > 0 else -1.0
            right = dur[i + 1] if i + 1 < len(runs) else -1.0
            j = i - 1 if left >= right else i + 1
            _, s, e = runs[i]
            labels[s:e] = runs[j][0]
    return labels


def error_by_phase(labels, err) -> dict:
    """Break a per-sample error down by manoeuvre phase.

    Returns ``{phase: {"rms": float, "count": int, "share": float}}`` for each
    phase present (in :data:`PHASES` order, then any other label), where ``rms``
    is the RMS of ``err`` over the phase's samples, ``count`` the number of
    samples with a finite error, and ``share`` the phase's fraction of the total
    squared error (shares sum to 1; 0 when the total is 0). Non-finite errors are
    ignored.
    """
    lab = np.asarray(labels).astype(str)
    e = _vec(err, "err")
    if lab.shape != e.shape:
        raise ValueError(f"labels ({lab.shape}) and err ({e.shape}) must have the same length")
    ok = np.isfinite(e)
    total = float(np.sum(e[ok] ** 2))
    present = [p for p in PHASES if np.any(lab == p)] + sorted(set(lab.tolist()) - set(PHASES))
    out = {}
    for p in present:
        m = (lab == p) & ok
        sq = float(np.sum(e[m] ** 2))
        out[p] = {"rms": rms(e[m]), "count": int(m.sum()), "share": sq / total if total > 0 else 0.0}
    return out


def worst_windows(t, err, window_s: float = 2.0, n: int = 3) -> list[tuple[float, float, float]]:
    """The ``n`` non-overlapping time windows of length ``window_s`` with the largest RMS error.

    Candidate windows start at each sample time ``t_i`` and cover ``[t_i, t_i + window_s)``
    (only starts whose window fits inside the run, unless the run is shorter than
    one window, in which case the whole run is the one candidate). The value of a
    window is the RMS of the finite ``err`` samples inside it. Windows are picked
    greedily, largest first, skipping any that overlaps one already picked.

    Returns ``[(t0, t1, value), ...]`` sorted by decreasing value (fewer than ``n``
    when the run is too short).
    """
    tt = _vec(t, "t")
    e = _vec(err, "err")
    if tt.shape != e.shape:
        raise ValueError(f"t ({tt.shape}) and err ({e.shape}) must have the same length")
    if len(tt) == 0 or n <= 0:
        return []
    if np.any(np.diff(tt) < 0):
        raise ValueError("t must be non-decreasing")
    ok = np.isfinite(e)
    sq = np.concatenate([[0.0], np.cumsum(np.where(ok, e * e, 0.0))])
    cnt = np.concatenate([[0], np.cumsum(ok.astype(int))])
    span = tt[-1] - tt[0]
    if span <= window_s:
        starts = np.array([0])
    else:
        starts = np.flatnonzero(tt <= tt[-1] - window_s)
        if starts.size == 0:
            starts = np.array([0])
    stops = np.searchsorted(tt, tt[starts] + window_s, side="left")
    stops = np.maximum(stops, starts + 1)
    c = cnt[stops] - cnt[starts]
    with np.errstate(invalid="ignore", divide="ignore"):
        val = np.sqrt((sq[stops] - sq[starts]) / c)
    order = np.argsort(-np.where(c > 0, val, -np.inf), kind="stable")
    picked: list[tuple[float, float, float]] = []
    for i in order:
        if c[i] == 0:
            break
        t0 = float(tt[starts[i]])
        t1 = t0 + float(window_s)
        if any(t0 < b and a < t1 for a, b, _ in picked):
            continue
        picked.append((t0, t1, float(val[i])))
        if len(picked) >= n:
            break
    return picked
