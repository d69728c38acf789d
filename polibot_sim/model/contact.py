"""The paper's track-ground contact laws and their mapping onto MuJoCo.

Paper, Section 3.2.1:

* normal force, Eq. (9):  F_n = K delta^e - STEP(delta; 0, 0, delta_max, c_max) d(delta)/dt
* damping ramp, Eq. (10): cubic STEP from 0 at delta = 0 to c_max at delta_max
* tangential force: modified Coulomb friction with mu_s, mu_d and the
  stiction / friction transition velocities v_s, v_d.

MuJoCo's contacts are soft constraints described by ``solref = (timeconst,
dampratio)`` and ``solimp = (d0, dwidth, width, ...)``, plus one friction
coefficient per geom.  The mapping, computed by :func:`map_contact` and printed
by ``polibot-sim model --info``:

1. Linearise Eq. (9) at the static penetration delta_0 of one contact point
   carrying its share N_0 of the weight: delta_0 = (N_0/K)^(1/e),
   k_lin = e K delta_0^(e-1).  With the mass m_c that the contact carries, the
   contact's natural period is 2 pi sqrt(m_c/k_lin).
2. MuJoCo's ``timeconst`` is 1/omega_n of that linear spring.  The paper's K
   is far stiffer than a millisecond step can resolve (its own text warns of
   integrator trouble), so timeconst is clamped to 2 * timestep, the stiffest
   value MuJoCo integrates stably.  The resulting static penetration
   (about g * timeconst^2 per unit impedance) is reported.
3. ``dampratio``: Eq. (10) evaluated at delta_0 gives the paper's damping
   ratio zeta = c(delta_0) / (2 sqrt(k_lin m_c)).  Below 1 the clamped, softer
   contact would ring at an artificial frequency, so dampratio = max(zeta, 1).
4. ``solimp`` width = delta_max: the impedance ramps up over the same first
   millimetre over which Eq. (10) ramps the damping in, from
   ``contact.touch_impedance`` at delta = 0 (Eqs. (9)-(10) give no force at
   touch: K delta^e and the STEP-ramped damping both vanish there; MuJoCo's
   impedance cannot be 0, its floor is 1e-4) to 0.95 at delta_max; the paper
   ramps the damping 'thus preventing the damping force from being
   discontinuous at the onset of the contact' (3.2.1).  With the full impedance
   at touch (0.9, before) a pad met the ground with its whole damping force
   b v at once, a force that jumped with the step in which the contact began:
   the scenario RMS values moved 0.2-0.3 % (1.25 ms) to 1 % (2.5 ms, the bump's
   BV) for a 1e-6 change of the speed; with 1e-4 under 0.05 %.  The belt's rest
   penetration is 0.56-0.69 mm with the ramp (0.16-0.20 mm with 0.9 at touch).
5. Friction cone: pyramidal (MuJoCo's default), measured 1.5x faster than the
   elliptic cone on the ISO profile here (bench/rtf.py); its limit is exact
   along the contact frame's tangent axes and up to ~30 % off between them.
6. Friction: MuJoCo's cone holds true stiction, so below v_s the coefficient
   is mu_s (Adams' regularising ramp to zero at v = 0 is not needed); above,
   :func:`polibot_sim.physics.friction.coulomb_mu` blends to mu_d with the same STEP as Adams.  The core
   updates each belt geom's coefficient from its slip speed every control
   period.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..common import G


def step_cubic(x: float | np.ndarray, x0: float, h0: float, x1: float, h1: float):
    """Adams' STEP(x; x0, h0, x1, h1): cubic blend with zero slope at both ends."""
    x = np.asarray(x, dtype=float)
    s = np.clip((x - x0) / (x1 - x0), 0.0, 1.0)
    out = h0 + (h1 - h0) * s * s * (3.0 - 2.0 * s)
    return out if out.ndim else float(out)


def paper_normal_force(delta, delta_dot, K, e, c_max, delta_max):
    """Eq. (9) with Eq. (10): penetration delta (m, >0 inside), its rate (m/s, >0 closing)."""
    delta = np.asarray(delta, dtype=float)
    pen = np.maximum(delta, 0.0)
    c = step_cubic(pen, 0.0, 0.0, delta_max, c_max)
    f = K * pen ** e + c * np.asarray(delta_dot, dtype=float)
    return np.where(delta > 0, np.maximum(f, 0.0), 0.0)


@dataclass
class ContactMapping:
    n_contacts: int
    load_per_contact: float
    delta_0: float
    k_lin: float
    paper_timeconst: float
    paper_dampratio: float
    timeconst: float
    dampratio: float
    solimp: tuple
    static_penetration_mujoco: float
    clamped: bool

    def solref(self) -> tuple[float, float]:
        return (self.timeconst, self.dampratio)

    def as_dict(self) -> dict:
        return asdict(self)


def map_contact(cfg, timestep: float, n_contacts: int = 8) -> ContactMapping:
    """Map Eqs. (9)-(10) onto MuJoCo's solref/solimp (see module docstring)."""
    K = cfg["contact.stiffness_K"]
    e = cfg["contact.exponent_e"]
    c_max = cfg["contact.c_max"]
    d_max = cfg["contact.delta_max"]
    mass = cfg["inertia.mass"]
    n0 = mass * G / n_contacts
    m_c = mass / n_contacts
    delta0 = (n0 / K) ** (1.0 / e)
    k_lin = e * K * delta0 ** (e - 1.0)
    omega = math.sqrt(k_lin / m_c)
    c0 = step_cubic(delta0, 0.0, 0.0, d_max, c_max)
    zeta = c0 / (2.0 * math.sqrt(k_lin * m_c))
    tc_paper = 1.0 / omega
    # the stiffest contact MuJoCo integrates stably is timeconst = 2 x timestep.  The shear track model
    # (issue 10) fixes the floor in the config instead, so the contact law does not change with the step.
    floor = 2.0 * timestep
    if "track_ground.model" in cfg and int(round(cfg["track_ground.model"])) == 1:
        floor = max(floor, cfg["track_ground.contact_timeconst"])
    tc = max(tc_paper, floor)
    dr = max(zeta, 1.0)
    d_touch = float(cfg["contact.touch_impedance"])
    if not (1e-4 <= d_touch < 0.95):
        from ..errors import ConfigError
        raise ConfigError(f"contact.touch_impedance = {d_touch!r} is out of range; expected 1e-4 <= it < 0.95 "
                          "(MuJoCo's impedance at zero penetration, below its value 0.95 at delta_max)")
    solimp = (d_touch, 0.95, d_max, 0.5, 2.0)
    # MuJoCo's reference acceleration a = -b v - k x with k = 1/(dmax^2 tc^2 dr^2);
    # at rest a = g, so x = g / k (impedance d ~ dmax).
    k_ref = 1.0 / (solimp[1] ** 2 * tc ** 2 * dr ** 2)
    pen = G / k_ref
    return ContactMapping(n_contacts, n0, delta0, k_lin, tc_paper, zeta, tc, dr, solimp, pen, tc > tc_paper)
