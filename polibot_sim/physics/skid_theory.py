"""Steady skid steering on firm ground: Wong and Chiang's theory (Proc. IMechE D 215, 2001; Wong, Theory of
Ground Vehicles, ch. 4), for checking the twin's track model against the theory with the model's own numbers.

Each track's ground contact is a row of cells (the twin's belt sample points, in the hull frame, with the
normal load each carries).  A belt element enters a patch (a run of loaded cells) at its front face, moving
backward at the belt speed V relative to the hull; its slip velocity at hull-frame (x, y), for a hull moving
at (u, v) at its centre of gravity and yawing at Omega, is

    v_sx = u - Omega (y - y_g) - V,   v_sy = v + Omega (x - x_g),

and its shear displacement is the integral of that along its path, j = int v_s dx' / V (closed form: v_s is
linear in x').  The shear stress is Janosi-Hanamoto's, tau = mu(|v_s|) p (1 - exp(-|j|/K)), against the slip
velocity.  In a steady turn the forces balance the centripetal acceleration and the moment about the centre
of gravity vanishes; :func:`steady_turn` solves for (u, v, Omega).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import fsolve

from ..common import G
from .friction import coulomb_mu


@dataclass
class TrackRow:
    """One track's cells in flow order (front to rear): hull-frame x, y (m), load N (N), cell length ds (m)."""

    x: np.ndarray
    y: np.ndarray
    N: np.ndarray
    ds: np.ndarray


@dataclass
class Law:
    K: float
    mu_s: float
    mu_d: float
    v_s: float
    v_d: float
    N_r: float = 1.0  # a cell below this load ends a patch (the twin's unload_load)
    sub: int = 8  # sub-points per cell for the integrals


def _cells(row: TrackRow, sub: int):
    """Sub-points of every cell: x, y, load share, patch id (-1 unloaded) and the distance from the patch front."""
    xs, ys, ns, pid, dist = [], [], [], [], []
    patch, front = -1, None
    for i in range(len(row.x)):
        loaded = row.N[i] >= 1e-12
        if not loaded:
            patch_i = -1
            front = None
        else:
            if front is None:
                patch += 1
                front = row.x[i] + row.ds[i] / 2  # the patch begins at the front face of its first cell
            patch_i = patch
        off = (np.arange(sub) + 0.5) / sub - 0.5  # cell-relative places, front to rear
        xx = row.x[i] - off * row.ds[i]
        xs.append(xx)
        ys.append(np.full(sub, row.y[i]))
        ns.append(np.full(sub, row.N[i] / sub))
        pid.append(np.full(sub, patch_i))
        dist.append(front - xx if front is not None else np.zeros(sub))
    return (np.concatenate(xs), np.concatenate(ys), np.concatenate(ns), np.concatenate(pid), np.concatenate(dist))


def track_forces(row: TrackRow, V: float, u: float, v: float, om: float, xg: float, yg: float, law: Law):
    """(F_x, F_y, M_z about the CoG, M_lat: the lateral forces' moment alone) of one track in the hull frame."""
    x, y, N, pid, s = _cells(row, law.sub)
    if V < 0:  # the belt runs forward under the hull: elements enter at the rear of each patch
        rev = TrackRow(row.x[::-1], row.y[::-1], row.N[::-1], -row.ds[::-1])
        x, y, N, pid, s = _cells(rev, law.sub)
        s = -s
    vsx = u - om * (y - yg) - V
    vsy = v + om * (x - xg)
    Vabs = max(abs(V), 1e-9)
    # j = int v_s dt along the path from the entry xe (s behind it in flow), dt = |dx'| / |V|: v_sx is constant
    # along the path, v_sy linear in x'
    sg = 1.0 if V >= 0 else -1.0
    xe = x + sg * s
    jx = vsx * s / Vabs
    jy = (v * s + sg * om * ((xe - xg) ** 2 - (x - xg) ** 2) / 2) / Vabs
    jm = np.hypot(jx, jy)
    sp = np.hypot(vsx, vsy)
    mu = coulomb_mu(sp, law.mu_s, law.mu_d, law.v_s, law.v_d)
    tau = np.where(pid >= 0, N * mu * -np.expm1(-jm / law.K), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        fx = np.where(sp > 0, -tau * vsx / sp, 0.0)
        fy = np.where(sp > 0, -tau * vsy / sp, 0.0)
    mz = (x - xg) * fy - (y - yg) * fx
    return fx.sum(), fy.sum(), mz.sum(), ((x - xg) * fy).sum()


def steady_turn(rows: tuple[TrackRow, TrackRow], V: tuple[float, float], mass: float, cog: tuple[float, float],
                law: Law, guess=None) -> dict:
    """The steady motion for belt speeds V = (left, right): u, v at the CoG, yaw rate, radius, the lateral
    forces' turning-resistance moment and each track's thrust."""
    xg, yg = cog

    def res(z):
        u, v, om = z
        f = [track_forces(r, Vs, u, v, om, xg, yg, law) for r, Vs in zip(rows, V)]
        Fx, Fy, Mz = (sum(t[i] for t in f) for i in range(3))
        scale = mass * G
        return [(Fx + mass * v * om) / scale, (Fy - mass * u * om) / scale, Mz / scale]

    B = float(np.mean(rows[0].y) - np.mean(rows[1].y))
    if guess is None:
        guess = ((V[0] + V[1]) / 2, 0.0, 0.6 * (V[1] - V[0]) / B)
    z, info, ok, msg = fsolve(res, guess, full_output=True, xtol=1e-12)
    if ok != 1:
        raise RuntimeError(f"steady_turn did not converge: {msg}")
    u, v, om = z
    f = [track_forces(r, Vs, u, v, om, xg, yg, law) for r, Vs in zip(rows, V)]
    return {"u": u, "v": v, "yaw_rate": om, "radius": (np.hypot(u, v) / om) if om != 0 else np.inf,
            "turning_moment": sum(t[3] for t in f), "thrust": (f[0][0], f[1][0]),
            "residual": float(np.abs(res(z)).max())}
