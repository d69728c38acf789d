"""The built-in 2-D worlds of :func:`polibot_sim.terrain.world.make_world`.

Every height function here is a :class:`Ground`: a sum of terms (a plane, an ISO 2-D field, a left/right pair of
profiles, a 1-D profile along x), callable on (x, y) and with ``grid(xs, ys)`` for a lattice block (the physics
window's tiles), so a field of plane waves is summed through one matrix product there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import TerrainError
from ..limits import WORLD_RESOLUTION
from .iso2d import DEFAULT_BAND, iso_field
from .iso8608 import iso_waves
from .world import World

DEFAULT_RESOLUTION = 0.04  # m: the live ISO terrain's sample step (ISO_DX; 6 samples on a 0.25 m wave)
TRACK_GAUGE = 0.615  # m: config geometry.track_gauge, the coherent profiles' left/right distance by default
MAX_GRADE_DEG = 35.0


@dataclass(frozen=True)
class Plane:
    """z = tan(grade) x + tan(cross) y: rising along +x by *grade*, along +y by *cross* (rad)."""
    grade: float = 0.0
    cross: float = 0.0

    def __call__(self, x, y):
        return math.tan(self.grade) * x + math.tan(self.cross) * y

    def grid(self, xs, ys):
        return self(np.asarray(xs, dtype=float)[None, :], np.asarray(ys, dtype=float)[:, None])


@dataclass(frozen=True)
class AlongX:
    """A 1-D profile z = f(x), the same at every y (a 1-D terrain extruded along y)."""
    f: Callable[[np.ndarray], np.ndarray]

    def __call__(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return self.f(x)

    def grid(self, xs, ys):
        return np.broadcast_to(self.f(np.asarray(xs, dtype=float))[None, :], (len(ys), len(xs)))


@dataclass(frozen=True)
class LeftRight:
    """Two profiles along x, *left* at y >= +gauge/2 and *right* at y <= -gauge/2, linear across between them (each
    track rides on its own profile: the half-vehicle case)."""
    left: Callable[[np.ndarray], np.ndarray]
    right: Callable[[np.ndarray], np.ndarray]
    gauge: float

    def _mix(self, y):
        return np.clip(np.asarray(y, dtype=float) / self.gauge + 0.5, 0.0, 1.0)

    def __call__(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        u = self._mix(y)
        return u * self.left(x) + (1.0 - u) * self.right(x)

    def grid(self, xs, ys):
        xs = np.asarray(xs, dtype=float)
        u = self._mix(ys)[:, None]
        return u * self.left(xs)[None, :] + (1.0 - u) * self.right(xs)[None, :]


@dataclass(frozen=True)
class Ground:
    """A sum of height terms; each has ``__call__(x, y)`` and ``grid(xs, ys)``."""
    terms: tuple

    def __call__(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        out = np.zeros(x.shape)
        for t in self.terms:
            out = out + t(x, y)
        return out

    def grid(self, xs, ys):
        out = np.zeros((len(ys), len(xs)))
        for t in self.terms:
            out = out + t.grid(xs, ys)
        return out

    def block(self, x0: float, y0: float, n: int, d: float):
        """The heights at (x0 + i d, y0 + j d), i, j < n: (n, n), rows along y (the physics window's tiles)."""
        out = np.zeros((n, n))
        ax = x0 + np.arange(n) * d
        ay = y0 + np.arange(n) * d
        for t in self.terms:
            out = out + (t.block(x0, y0, n, d) if hasattr(t, "block") else t.grid(ax, ay))
        return out


def _plane(grade_deg: float, cross_deg: float) -> Plane:
    for what, v in (("grade", grade_deg), ("cross-slope", cross_deg)):
        if not (math.isfinite(v) and -MAX_GRADE_DEG <= v <= MAX_GRADE_DEG):
            raise TerrainError(f"world {what} {v!r} deg is out of range; allowed -{MAX_GRADE_DEG:g} .. "
                               f"{MAX_GRADE_DEG:g} deg")
    return Plane(math.radians(grade_deg), math.radians(cross_deg))


def _resolution(r: float) -> float:
    lo, hi = WORLD_RESOLUTION
    if not (isinstance(r, (int, float)) and math.isfinite(r) and lo <= r <= hi):
        raise TerrainError(f"world resolution {r!r} m is out of range; allowed {lo:g} .. {hi:g} m")
    return float(r)


def _slope_text(grade_deg: float, cross_deg: float) -> str:
    parts = [f"grade {grade_deg:g} deg"] if grade_deg else []
    parts += [f"cross-slope {cross_deg:g} deg"] if cross_deg else []
    return (", " + ", ".join(parts)) if parts else ""


def flat(mu: float = 0.9, grade_deg: float = 0.0, cross_deg: float = 0.0, resolution: float = 0.25,
         start=(0.0, 0.0, 0.0), **_) -> World:
    """Flat ground (tilted by *grade_deg* along x and *cross_deg* along y), unbounded."""
    plane = _plane(grade_deg, cross_deg)
    return World("flat", "flat ground" + _slope_text(grade_deg, cross_deg), Ground((plane,)),
                 _resolution(resolution), start=tuple(start), mu=mu)


def slope(mu: float = 0.9, grade_deg: float = 10.0, cross_deg: float = 0.0, resolution: float = 0.25,
          start=(0.0, 0.0, 0.0), **_) -> World:
    """A plane rising by *grade_deg* along +x and *cross_deg* along +y, unbounded."""
    w = flat(mu, grade_deg, cross_deg, resolution, start)
    return World("slope", "plane" + _slope_text(grade_deg, cross_deg), w.height, w.resolution, start=w.start, mu=mu)


def iso(mu: float = 0.9, iso_class: str = "F", seed: int = 0, band: tuple[float, float] | None = None,
        grade_deg: float = 0.0, cross_deg: float = 0.0, resolution: float = DEFAULT_RESOLUTION,
        start=(0.0, 0.0, 0.0), **kw) -> World:
    """ISO 8608 2-D isotropic field of *iso_class* (:mod:`.iso2d`), unbounded, on a plane of *grade_deg* /
    *cross_deg*.  Its heights are relative to the field's mean (0)."""
    f = iso_field(iso_class, seed=seed, band=tuple(band) if band is not None else DEFAULT_BAND, **kw)
    n1, n2 = f.band
    return World(f"iso_{f.iso_class.lower()}", f"ISO 8608 class {f.iso_class} 2-D isotropic field, band "
                 f"{n1:.3g}-{n2:.3g} cycles/m, seed {f.seed}, band RMS {f.rms_band_theory * 1e3:.1f} mm"
                 + _slope_text(grade_deg, cross_deg),
                 Ground((f, _plane(grade_deg, cross_deg))), _resolution(resolution), start=tuple(start), mu=mu)


# Chrono's RandomSurfaceTerrain (vehicle/terrain/RandomSurfaceTerrain.cpp) presets for the left/right coherence
# gamma(omega) = (1 + (omega b^a / omega_p)^w)^-p, omega = 2 pi n rad/m, b the track gauge, by ISO class A-E; F-H
# (not in Chrono) take E's: assumed.
CHRONO_COHERENCE = {"A": (8.5, 3.5, 1.0), "B": (5.3, 2.2, 1.0), "C": (3.0, 1.3, 1.0), "D": (1.6, 0.8, 1.0),
                    "E": (0.8, 0.5, 1.0)}


def coherence(n, gauge: float, omega_p: float, p: float, a: float = 1.0, waviness: float = 2.0) -> np.ndarray:
    """Chrono's left/right coherence at *n* cycles/m for tracks *gauge* metres apart."""
    om = 2 * np.pi * np.asarray(n, dtype=float)
    return (1.0 + (om * gauge ** a / omega_p) ** waviness) ** (-p)


def coherent(mu: float = 0.9, iso_class: str = "F", seed: int = 0, length: float = 10.0, top_frequency: float = 4.0,
             gauge: float = TRACK_GAUGE, coherence_params: tuple[float, float, float] | None = None,
             grade_deg: float = 0.0, cross_deg: float = 0.0, resolution: float = DEFAULT_RESOLUTION,
             start=(0.0, 0.0, 0.0), **_) -> World:
    """Left and right ISO 8608 profiles with Chrono's coherence between them (the paper's half-vehicle case with
    two tracks).  The left profile is the 1-D profile of (*iso_class*, *seed*, band 1/*length* .. *top_frequency*),
    a closed form of x (periodic every 2 *length*); the right one has each wave's amplitude and its phase shifted
    by +-acos(gamma(n)), so each profile has the class's PSD exactly and their coherence (the real part of the
    normalised cross-spectrum) is gamma(n) wave by wave."""
    if not (0.05 <= gauge <= 5.0):
        raise TerrainError(f"coherent world: gauge {gauge!r} m is out of range; allowed 0.05 .. 5 m")
    w = iso_waves(iso_class, length=length, dx=min(0.01, 0.5 / top_frequency), seed=seed,
                  band=(1.0 / length, top_frequency))
    om_p, p, a = coherence_params or CHRONO_COHERENCE.get(w.iso_class, CHRONO_COHERENCE["E"])
    gam = coherence(w.n, gauge, om_p, p, a)
    sign = np.where(np.random.default_rng([int(seed), 1]).uniform(size=w.n.size) < 0.5, -1.0, 1.0)
    right = type(w)(w.n, w.amp, w.phi + sign * np.arccos(np.clip(gam, -1.0, 1.0)), w.iso_class, w.gd_n0, w.band,
                    w.var)
    return World(f"coherent_{w.iso_class.lower()}", f"ISO 8608 class {w.iso_class} left/right profiles "
                 f"{gauge:g} m apart, Chrono coherence (omega_p {om_p:g}, p {p:g}), band {w.band[0]:.3g}-"
                 f"{w.band[1]:.3g} cycles/m, seed {seed}" + _slope_text(grade_deg, cross_deg),
                 Ground((LeftRight(w, right, gauge), _plane(grade_deg, cross_deg))), _resolution(resolution),
                 start=tuple(start), mu=mu)


def profile(mu: float = 0.9, terrain: str = "iso", resolution: float = 0.01, start=None, **params) -> World:
    """A 1-D terrain of :func:`polibot_sim.terrain.make_terrain` (its exact profile, ``Terrain.height``) extruded
    along y, starting where that terrain starts.  Box-built terrains (strips, ditch, step) become their profile,
    sampled on the window's lattice (a vertical edge becomes a slope one sample wide)."""
    from .terrains import make_terrain
    t = make_terrain(terrain, mu=mu, **params)
    if t.profile_x is None:  # a plane (slope): its grade
        f = AlongX(lambda x, a=t.slope: math.tan(a) * x)
    else:
        f = AlongX(t.height)
    bounds = None
    if t.profile_x is not None and t.profile_x[0] > -99.0:
        bounds = (float(t.profile_x[0]), float(t.profile_x[-1]), -1e9, 1e9)
    return World(f"profile_{t.name}", f"{t.description}, extruded along y", Ground((f,)), _resolution(resolution),
                 bounds=bounds, start=tuple(start) if start is not None else (t.start_x, 0.0, 0.0), mu=mu)


WORLDS: dict[str, Callable[..., World]] = {"flat": flat, "slope": slope, "iso": iso, "coherent": coherent,
                                           "profile": profile}
