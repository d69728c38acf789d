"""Bekker-Wong terramechanics: the soil's laws in closed form (issue 22).  Pure numpy and math: no MuJoCo, no ROS.

Units are SI throughout: lengths in m, pressures and stresses in Pa, forces in N, angles in rad.

* **Pressure-sinkage** (Bekker): ``p = k_eq(b) z^n`` with ``k_eq(b) = k_c / b + k_phi`` for a plate (belt) of
  width ``b``; so ``k_c`` is in N/m^(n+1) and ``k_phi`` in N/m^(n+2).
* **Unloading and reloading** (Wong, Theory of Ground Vehicles, ch. 2): from the deepest sinkage ``z_u`` reached
  so far the soil rebounds, and is reloaded, along a nearly straight line of stiffness
  ``k_u = k0 + A_u z_u`` (k0 in N/m^3, A_u in N/m^4), back to the virgin curve at ``z_u``; past ``z_u`` it
  follows the virgin curve again.  A road wheel that follows another therefore loads compacted soil.
* **Compaction**: the work of sinking a unit area to ``z`` is ``W(z) = k_eq z^(n+1) / (n+1)`` (J/m^2, i.e. N/m);
  a track of width ``b`` that leaves a rut of depth ``z0`` does ``b W(z0)`` of work per metre travelled, which is
  its compaction (motion) resistance ``R_c = b k_eq z0^(n+1) / (n+1) = b p0 z0 / (n+1)`` (N).
* **Shear** (Mohr-Coulomb, Janosi-Hanamoto): strength ``tau_max = c + p tan(phi)``, developed over the shear
  displacement ``j`` as ``tau = tau_max (1 - exp(-|j| / K))``.
* **Wong's closed forms** for a track of uniform pressure ``p0 = W / (b l)`` at slip ``i``, where the shear
  displacement grows along the patch as ``j = i x``: tractive effort
  ``F = (A c + W tan(phi)) (1 - K / (i l) (1 - exp(-i l / K)))`` with ``A = b l``, and drawbar pull
  ``F - R_c``.

The named soils live in ``config/polibot.yaml`` under ``soils:`` with their sources; :func:`soil_from_config`
reads one, checked against :data:`SOIL_LIMITS`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ..common import G
from ..errors import ConfigError

# Allowed range (inclusive) and unit of each soil parameter.  Wong's table spans n 0.11 (heavy clay) .. 1.6 (snow);
# Chrono's SCM says "usually 0.6 .. 1.8".  phi stays below 90 deg, where tan(phi) is unbounded.
SOIL_LIMITS: dict[str, tuple[float, float, str]] = {
    "n": (0.1, 2.0, "-"),
    "k_c": (0.0, 1.0e7, "N/m^(n+1)"),
    "k_phi": (1.0e3, 1.0e9, "N/m^(n+2)"),
    "c": (0.0, 1.0e5, "Pa"),
    "phi": (0.0, 1.2, "rad"),
    "K": (1.0e-4, 0.5, "m"),
    "k0": (0.0, 1.0e10, "N/m^3"),
    "A_u": (0.0, 1.0e12, "N/m^4"),
}
SOIL_KEYS = tuple(SOIL_LIMITS)
FIRM_GROUND = "none"  # the soil name of firm ground: soil_from_config gives None


def _out(x):
    """A 0-d result as a Python float, an array as an array."""
    a = np.asarray(x, dtype=float)
    return float(a) if a.ndim == 0 else a


def _check(where: str, key: str, value, label: str | None = None) -> float:
    """*value* of the soil parameter *key* as a float, or ConfigError naming *where*, *label* (default: the key),
    the value and the allowed range."""
    lo, hi, unit = SOIL_LIMITS[key]
    name = label or key
    u = "" if unit == "-" else f" {unit}"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(f"{where}: '{name}' = {value!r} is not a number (allowed range {lo:g} .. {hi:g}{u})")
    x = float(value)
    if not math.isfinite(x):
        raise ConfigError(f"{where}: '{name}' = {value!r} is not finite (allowed range {lo:g} .. {hi:g}{u})")
    if not (lo <= x <= hi):
        deg = f" ({math.degrees(x):.4g} deg; allowed {math.degrees(lo):g} .. {math.degrees(hi):.4g} deg)" \
            if key == "phi" else ""
        raise ConfigError(f"{where}: '{name}' = {value!r} is out of range; allowed {lo:g} .. {hi:g}{u}{deg}")
    return x


@dataclass(frozen=True)
class Soil:
    """One soil's Bekker-Wong parameters (SI): see the module docstring for the laws.

    name: the soil's name; n (-): sinkage exponent; k_c (N/m^(n+1)): cohesive modulus; k_phi (N/m^(n+2)):
    frictional modulus; c (Pa): cohesion; phi (rad): angle of internal shearing resistance; K (m): Janosi-Hanamoto
    shear deformation modulus; k0 (N/m^3) and A_u (N/m^4): Wong's unloading stiffness k_u = k0 + A_u z_u.
    """

    name: str
    n: float
    k_c: float
    k_phi: float
    c: float
    phi: float
    K: float
    k0: float
    A_u: float

    def __post_init__(self):
        where = f"soil '{self.name}'"
        for key in SOIL_KEYS:
            object.__setattr__(self, key, _check(where, key, getattr(self, key)))
        if self.k0 == 0.0 and self.A_u == 0.0:
            raise ConfigError(f"{where}: 'k0' and 'A_u' are both 0, so the unloading stiffness k0 + A_u z_u would be "
                              "0 (a soil that never rebounds needs a large k0, not 0); give k0 > 0 or A_u > 0")

    # -- pressure-sinkage -------------------------------------------------------------------------------------
    def k_eq(self, b: float) -> float:
        """Bekker's modulus for a plate (belt) of width b (m): k_c / b + k_phi, in N/m^(n+2)."""
        return self.k_c / b + self.k_phi

    def pressure(self, b, z):
        """Virgin pressure (Pa) at sinkage z (m): k_eq(b) z^n; 0 where z <= 0.  Vectorised over z."""
        z = np.maximum(np.asarray(z, dtype=float), 0.0)
        return _out(self.k_eq(b) * z ** self.n)

    def static_sinkage(self, b, p0):
        """Sinkage (m) at which the virgin curve carries the pressure p0 (Pa): (p0 / k_eq(b))^(1/n); 0 where p0 <= 0."""
        p0 = np.maximum(np.asarray(p0, dtype=float), 0.0)
        return _out((p0 / self.k_eq(b)) ** (1.0 / self.n))

    # -- unloading and reloading ------------------------------------------------------------------------------
    def unloading_stiffness(self, z_u):
        """Wong's rebound stiffness k_u = k0 + A_u z_u (Pa/m) after loading to the sinkage z_u (m)."""
        z_u = np.maximum(np.asarray(z_u, dtype=float), 0.0)
        return _out(self.k0 + self.A_u * z_u)

    def pressure_with_history(self, b, z, z_u):
        """Pressure (Pa) at sinkage z (m) of soil already loaded to the sinkage z_u (m), and the new z_u.

        At or past z_u the soil yields along the virgin curve and z_u follows z.  Short of z_u it unloads and
        reloads along Wong's rebound line p(z_u) - k_u (z_u - z), never below 0 and never above the virgin curve
        (the line could rise above it just short of z_u only where k_u is below the curve's own slope there, as
        near z = 0 with n < 1 or k0 = 0: there the soil is taken as virgin).  Continuous and non-decreasing in z.
        Vectorised over z and z_u (broadcast).
        """
        z = np.asarray(z, dtype=float)
        z_u = np.maximum(np.asarray(z_u, dtype=float), 0.0)
        k = self.k_eq(b)
        zp = np.maximum(z, 0.0)
        virgin = k * zp ** self.n
        line = k * z_u ** self.n - (self.k0 + self.A_u * z_u) * (z_u - z)
        p = np.where(z >= z_u, virgin, np.maximum(0.0, np.minimum(virgin, line)))
        return _out(p), _out(np.maximum(z_u, z))

    def rut_depth(self, b, z_u):
        """Permanent sinkage (m) left after full unloading from z_u (m): z_u - p(z_u) / k_u, at least 0."""
        z_u = np.maximum(np.asarray(z_u, dtype=float), 0.0)
        k_u = self.k0 + self.A_u * z_u
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(k_u > 0.0, z_u - self.k_eq(b) * z_u ** self.n / np.where(k_u > 0.0, k_u, 1.0), 0.0)
        return _out(np.clip(r, 0.0, z_u))

    # -- compaction -------------------------------------------------------------------------------------------
    def compaction_work(self, b, z):
        """Work (J/m^2 = N/m) of sinking a unit area of soil from 0 to z (m) along the virgin curve:
        integral_0^z p dz = k_eq(b) z^(n+1) / (n+1)."""
        z = np.maximum(np.asarray(z, dtype=float), 0.0)
        return _out(self.k_eq(b) * z ** (self.n + 1.0) / (self.n + 1.0))

    def compaction_resistance(self, b, z0):
        """Compaction (motion) resistance (N) of one track of width b (m) leaving a rut of depth z0 (m): the
        compaction work per metre travelled, b k_eq z0^(n+1) / (n+1) = b p0 z0 / (n+1)."""
        return _out(b * np.asarray(self.compaction_work(b, z0)))

    # -- shear --------------------------------------------------------------------------------------------------
    def shear_strength(self, p):
        """Mohr-Coulomb strength (Pa) at normal pressure p (Pa): c + p tan(phi)."""
        return _out(self.c + np.asarray(p, dtype=float) * math.tan(self.phi))

    def janosi(self, j):
        """Janosi-Hanamoto development of the shear stress at shear displacement j (m): 1 - exp(-|j| / K)."""
        return _out(-np.expm1(-np.abs(np.asarray(j, dtype=float)) / self.K))


def _development(x):
    """Mean Janosi development along a patch whose far end has sheared by x = i l / K:
    1 - (1 - exp(-x)) / x, continuous at x = 0 (series there); odd in x (a braking track pulls backwards)."""
    x = np.asarray(x, dtype=float)
    a = np.abs(x)
    small = a < 1e-4
    safe = np.where(small, 1.0, a)
    f = np.where(small, a / 2.0 - a * a / 6.0 + a ** 3 / 24.0, 1.0 + np.expm1(-safe) / safe)
    return np.sign(x) * f


PATCH_LENGTH = 1.1  # m: each belt's ground patch, front to rear road wheel (scenarios/soil.py's Wong forms)


def uniform_track_pressure(cfg) -> float:
    """The robot's weight over its two belts' ground patches, W / (2 b l) (Pa)."""
    return cfg["inertia.mass"] * G / (2 * cfg["track.belt_width"] * PATCH_LENGTH)


def uniform_pressure(b: float, l: float, W):
    """Mean pressure (Pa) of a track of width b (m) and patch length l (m) carrying the normal load W (N)."""
    return _out(np.asarray(W, dtype=float) / (b * l))


def wong_tractive_effort(soil: Soil, b: float, l: float, W, i):
    """Wong's tractive effort (N) of one track of uniform pressure: belt width b (m), patch length l (m), normal load
    W (N) on that track, slip i (-, 0 < i <= 1 driving):

        F = (A c + W tan(phi)) (1 - K / (i l) (1 - exp(-i l / K))),  A = b l.

    F = 0 at i = 0 exactly, continuous there; F -> A c + W tan(phi) for i l / K >> 1.  A negative i (a braking,
    skidding track) gives -F(|i|).  Vectorised over W and i.
    """
    W = np.asarray(W, dtype=float)
    F_max = b * l * soil.c + W * math.tan(soil.phi)
    return _out(F_max * _development(np.asarray(i, dtype=float) * l / soil.K))


def wong_drawbar_pull(soil: Soil, b: float, l: float, W, i):
    """Wong's drawbar pull (N) of one track: the tractive effort less the compaction resistance R_c = b p0 z0 / (n+1)
    of the rut z0 that the uniform pressure p0 = W / (b l) sinks.  Vectorised over W and i."""
    z0 = soil.static_sinkage(b, uniform_pressure(b, l, W))
    return _out(np.asarray(wong_tractive_effort(soil, b, l, W, i)) - np.asarray(soil.compaction_resistance(b, z0)))


# -- soils from the config ----------------------------------------------------------------------------------------
def soil_names(cfg) -> list[str]:
    """The named soils of a config (``soils.<name>.<key>``), in the file's order."""
    out: list[str] = []
    for key in cfg.keys():
        parts = key.split(".")
        if len(parts) == 3 and parts[0] == "soils" and parts[1] not in out:
            out.append(parts[1])
    return out


def soil_from_config(cfg, name: str) -> Soil | None:
    """The soil *name* of the config's ``soils:`` section, checked (:data:`SOIL_LIMITS`); ``"none"`` is firm
    ground, None.  A bad value or an unknown name raises ConfigError with one line naming it."""
    if name == FIRM_GROUND:
        return None
    names = soil_names(cfg)
    if name not in names:
        raise ConfigError(f"unknown soil '{name}'; known soils: {', '.join([FIRM_GROUND, *names])}")
    prefix = f"soils.{name}"
    path = getattr(cfg, "path", "config")
    values = {}
    for key in SOIL_KEYS:
        full = f"{prefix}.{key}"
        if full not in cfg:
            raise ConfigError(f"{path}: soil '{name}' lacks '{full}' (a soil gives {', '.join(SOIL_KEYS)})")
        values[key] = _check(f"{path}: soil '{name}'", key, cfg[full], label=full)
    known = {f.name for f in fields(Soil)} - {"name"}
    extra = sorted(k.split(".", 2)[2] for k in cfg.keys() if k.startswith(prefix + ".")
                   and k.split(".", 2)[2] not in known)
    if extra:
        raise ConfigError(f"{path}: soil '{name}' has an unknown parameter '{prefix}.{extra[0]}' "
                          f"(a soil gives {', '.join(SOIL_KEYS)})")
    try:
        return Soil(name=name, **values)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
