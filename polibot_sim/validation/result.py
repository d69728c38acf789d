"""The one result of a validation, and the one place its metrics are computed.

:class:`ValidationResult` is what ``validate_data`` returns, what the HTML report and ``metrics.json``
show, what the diagnosis reads; :class:`~polibot_sim.validation.live.LiveMetrics` computes the same
metrics with the same functions (:func:`position_metrics`, :func:`heading_metrics`) on the run so far.
One vocabulary, the keys of ``metrics``:

``E`` (%, Eq. 12), ``E_p`` (%, Eq. 13), ``E_psi_deg`` (deg, Eq. 14), ``d_mea_m``, ``samples_used``,
``samples_excluded_near_origin``, ``ep_min_radius_m``, ``d_final_m``, ``pos_err_rms_m``, ``pos_err_max_m``,
``duration_s``; with a vertical acceleration ``vertical_acc_rms_mea``, ``vertical_acc_rms_sim`` (m/s^2, mean
removed), ``vertical_acc_rms_error_pct``; with a torque (Eq. 11) ``torque_rms_error_Nm``,
``torque_rms_error_pct``, ``torque_mean_est_Nm``, ``torque_mean_sim_Nm``; and the validation's own
(``gps_samples``, ``imu_samples``, ``sim_wall_s``, ``effects``, ``attitude_rms_error_deg``, ``pitch_mean_*_deg``,
``battery_standstill_current_A``, ``torque_mean_shaft_sim_Nm``, ``phases``, ``worst_windows_position``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import metrics as M

#: m: E_p leaves out samples closer to the origin than this (GNSS noise ~1.5 cm is 1.5 % there)
EP_MIN_RADIUS = 1.0
#: s: d_mea is the length of the measured path smoothed over this window, so GNSS noise adds no length
D_MEA_SMOOTH_S = 1.0
#: s, and how many: the worst windows of position error
WORST_WINDOW_S, WORST_WINDOWS = 2.0, 3


def smooth(t: np.ndarray, r: np.ndarray, window_s: float) -> np.ndarray:
    """Centred moving average over *window_s* seconds (edges shrink the window)."""
    if len(t) < 3:
        return r
    dt = float(np.median(np.diff(t)))
    h = max(1, int(round(window_s / dt / 2)))
    c = np.cumsum(np.vstack([np.zeros((1, r.shape[1])), r]), axis=0)
    idx = np.arange(len(r))
    lo = np.clip(idx - h, 0, len(r))
    hi = np.clip(idx + h + 1, 0, len(r))
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def measured_distance(t, r_mea, window_s: float = D_MEA_SMOOTH_S) -> float:
    """d_mea (m): the length of the measured path, smoothed over *window_s* so fix noise adds no length."""
    return M.path_length(smooth(np.asarray(t, float), np.asarray(r_mea, float), window_s))


def pair_positions(t_mea, r_mea, t_sim, r_sim):
    """(t, r_mea, r_sim at t): the measured fixes inside the simulated span, the simulation interpolated
    (linearly) at their stamps, and the mask of the fixes kept."""
    t_mea, t_sim = np.asarray(t_mea, float), np.asarray(t_sim, float)
    keep = (t_mea >= t_sim[0]) & (t_mea <= t_sim[-1])
    t = t_mea[keep]
    r_s = np.stack([np.interp(t, t_sim, np.asarray(r_sim)[:, i]) for i in range(2)], axis=1)
    return t, np.asarray(r_mea)[keep], r_s, keep


def position_metrics(r_mea, r_sim, d_mea: float, min_radius: float = EP_MIN_RADIUS) -> dict:
    """E, E_p and their companions of positions paired sample by sample (see the module's vocabulary)."""
    r_mea, r_sim = np.asarray(r_mea, float), np.asarray(r_sim, float)
    ep, n_used, n_excl = M.position_error_Ep(r_mea, r_sim, min_radius)
    err = np.linalg.norm(r_mea - r_sim, axis=1) if len(r_mea) else np.zeros(0)
    ok = np.isfinite(err)
    return {"E": M.final_error_E(r_mea, r_sim, d_mea), "E_p": ep, "d_mea_m": float(d_mea), "samples_used": n_used,
            "samples_excluded_near_origin": n_excl, "ep_min_radius_m": float(min_radius),
            "d_final_m": float(err[np.flatnonzero(ok)[-1]]) if ok.any() else math.nan,
            "pos_err_rms_m": M.rms(err), "pos_err_max_m": float(err[ok].max()) if ok.any() else math.nan}


def heading_metrics(psi_mea, psi_sim) -> dict:
    """E_psi (deg) of headings (rad) paired sample by sample."""
    return {"E_psi_deg": M.heading_error_Epsi(psi_mea, psi_sim)}


def _fluct_rms(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return M.rms(x - x.mean()) if x.size else math.nan


def vertical_acc_metrics(az_mea, az_sim) -> dict:
    """RMS of the vertical acceleration about its mean, measured and simulated, and their difference (%)."""
    a_m, a_s = _fluct_rms(az_mea), _fluct_rms(az_sim)
    return {"vertical_acc_rms_mea": a_m, "vertical_acc_rms_sim": a_s,
            "vertical_acc_rms_error_pct": 100.0 * abs(a_s - a_m) / a_m if a_m > 0 else math.nan}


def torque_metrics(T_est, T_sim) -> dict:
    """RMS error of the simulated against the Eq. (11) torque, N m and % (pairs with a NaN left out)."""
    a, b = np.asarray(T_est, float), np.asarray(T_sim, float)
    nm, pct = M.torque_rms_error(a, b)
    ok = np.isfinite(a) & np.isfinite(b)
    return {"torque_rms_error_Nm": nm, "torque_rms_error_pct": pct,
            "torque_mean_est_Nm": float(a[ok].mean()) if ok.any() else math.nan,
            "torque_mean_sim_Nm": float(b[ok].mean()) if ok.any() else math.nan}


def phase_metrics(t, phases, pos_err, head_err_deg) -> dict:
    """The error by manoeuvre phase and the worst windows of position error."""
    return {"phases": {"position_m": M.error_by_phase(phases, pos_err),
                       "heading_deg": M.error_by_phase(phases, head_err_deg)},
            "worst_windows_position": [list(w) for w in M.worst_windows(t, pos_err, WORST_WINDOW_S, WORST_WINDOWS)]}


@dataclass
class ValidationResult:
    """A field run against the twin: the paired series, the metrics (one vocabulary, module doc), the
    per-sample residuals the diagnosis fits on, and notes.

    ``t``, ``r_mea``, ``r_sim``: the fixes' stamps and ENU positions (m), measured and simulated;
    ``t_psi``, ``psi_mea``, ``psi_sim``: the IMU's stamps and headings (rad, unwrapped); ``phases``: the manoeuvre
    phase at each fix; optional ``t_T``/``T_est``/``T_sim`` (Eq. 11 torque, N m) and ``t_az``/``az_mea``/``az_sim``
    (vertical acceleration, m/s^2).  ``residuals``: ``t``, ``pos_err``, ``head_err_deg``, ``dx``, ``dy`` (at the
    fixes) and what the validation adds (``seg_*``, ``att_err_deg``, ``torque_err_series``...).
    """

    name: str
    metrics: dict
    t: np.ndarray
    r_mea: np.ndarray
    r_sim: np.ndarray
    t_psi: np.ndarray
    psi_mea: np.ndarray
    psi_sim: np.ndarray
    phases: np.ndarray
    sim: Any = None  # the SimTrace, when the run was simulated here
    residuals: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    t_T: np.ndarray | None = None
    T_est: np.ndarray | None = None
    T_sim: np.ndarray | None = None
    t_az: np.ndarray | None = None
    az_mea: np.ndarray | None = None
    az_sim: np.ndarray | None = None
    origin: tuple | None = None  # (lat, lon, alt) of the first valid fix: the ENU origin
    llh_mea: np.ndarray | None = None  # (N, 3) the measured fixes at t (lat, lon deg; alt m)
    clock_offset_s: float = 0.0  # the bag's recording time minus header time (see bags.reader)

    @classmethod
    def from_series(cls, name: str, t, r_mea, r_sim, psi_mea, psi_sim, *, t_psi=None, phases=None,
                    d_mea: float | None = None, min_radius: float = EP_MIN_RADIUS, yaw_rate=None, speed=None,
                    t_T=None, T_est=None, T_sim=None, t_az=None, az_mea=None, az_sim=None,
                    notes=(), metrics: dict | None = None) -> "ValidationResult":
        """The result of paired series, its metrics computed here.  Headings are at *t_psi* (default *t*);
        *phases* default to :func:`~.metrics.manoeuvre_phases` of *yaw_rate* and *speed* (default: from the
        measured heading and positions); *d_mea* defaults to :func:`measured_distance`.  *metrics*: extra
        values, merged over the computed ones.  Raises ValueError for series that do not fit together."""
        t, r_mea, r_sim = _arr(t, "t", 1), _arr(r_mea, "r_mea", 2), _arr(r_sim, "r_sim", 2)
        if len(t) < 2 or r_mea.shape != r_sim.shape or len(r_mea) != len(t) or r_mea.shape[1] not in (2, 3):
            raise ValueError(f"t {t.shape}, r_mea {r_mea.shape} and r_sim {r_sim.shape}: expected (N,), (N, 2|3) and "
                             "(N, 2|3) with N >= 2")
        t_psi = t if t_psi is None else _arr(t_psi, "t_psi", 1)
        psi_mea, psi_sim = _arr(psi_mea, "psi_mea", 1, len(t_psi)), _arr(psi_sim, "psi_sim", 1, len(t_psi))
        if phases is None:
            psi_t = np.interp(t, t_psi, psi_mea)
            yaw_rate = M.yaw_rate_from_heading(t, psi_t) if yaw_rate is None else yaw_rate
            speed = M.speed_from_positions(t, r_mea) if speed is None else speed
            phases = M.manoeuvre_phases(t, yaw_rate, speed)
        phases = np.asarray(phases).astype(str)
        if phases.shape != t.shape:
            raise ValueError(f"phases has shape {phases.shape}, expected {t.shape} like t")
        d_mea = measured_distance(t, r_mea) if d_mea is None else float(d_mea)
        m = {**position_metrics(r_mea, r_sim, d_mea, min_radius), **heading_metrics(psi_mea, psi_sim),
             "duration_s": float(t[-1] - t[0]), "gps_samples": int(len(t)), "imu_samples": int(len(t_psi))}
        pm, ps = np.interp(t, t_psi, psi_mea), np.interp(t, t_psi, psi_sim)  # the headings at the fixes
        pos_err = np.linalg.norm(r_mea - r_sim, axis=1)
        head_err = np.degrees(M.wrap_angle(pm - ps))
        m.update(phase_metrics(t, phases, pos_err, head_err))
        res = {"t": t, "pos_err": pos_err, "head_err_deg": head_err, "dx": r_mea[:, 0] - r_sim[:, 0],
               "dy": r_mea[:, 1] - r_sim[:, 1], "psi_mea_at_t": pm, "psi_sim_at_t": ps}
        v = cls(str(name), m, t, r_mea, r_sim, t_psi, psi_mea, psi_sim, phases, residuals=res, notes=list(notes))
        if T_est is not None or T_sim is not None or t_T is not None:
            v.t_T, v.T_est, v.T_sim = _together(t_T, T_est, T_sim, ("t_T", "T_est", "T_sim"))
            m.update(torque_metrics(v.T_est, v.T_sim))
        if az_mea is not None or az_sim is not None or t_az is not None:
            v.t_az, v.az_mea, v.az_sim = _together(t_az, az_mea, az_sim, ("t_az", "az_mea", "az_sim"))
            m.update(vertical_acc_metrics(v.az_mea, v.az_sim))
        m.update(metrics or {})
        return v

    def scalar_metrics(self) -> dict:
        """The metrics that are one number (or a string) each: the report's table and the batch rows."""
        return {k: x for k, x in self.metrics.items() if not isinstance(x, (list, dict, tuple))}

    def drop_undefined(self) -> None:
        """Leave out float metrics that came out NaN or infinite, with a note saying so."""
        for k in [k for k, x in self.metrics.items() if isinstance(x, float) and not math.isfinite(x)]:
            self.notes.append(f"note: {k} left out: it comes out {self.metrics.pop(k)} from this bag's data")


def _arr(x, name: str, ndim: int, n: int | None = None) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got shape {a.shape}")
    if n is not None and len(a) != n:
        raise ValueError(f"{name} has {len(a)} samples, its time base has {n}")
    return a


def _together(t, a, b, names):
    if t is None or a is None or b is None:
        raise ValueError(f"{', '.join(names[:2])} and {names[2]} go together: give all three or none")
    t = _arr(t, names[0], 1)
    return t, _arr(a, names[1], 1, len(t)), _arr(b, names[2], 1, len(t))
