"""Dual GNSS: each antenna's world (ENU) position to WGS84 latitude, longitude and ellipsoidal height."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

ANTENNAS = {"gps_link": "gps_pos", "gps_aux_link": "gps_aux_pos"}  # frame id -> twin sensor


def _checked(fast, ref, *samples):
    """*fast* if it gives exactly numpy's *ref* on the samples (the values pymap3d computes with), else *ref*
    on Python floats.  The fast ones are the C library's functions reached without numpy's per-call cost."""
    want = ref(*(np.asarray(s) for s in samples)).tolist()
    if [fast(*a) for a in zip(*(s.tolist() for s in samples))] == want:
        return fast
    return lambda *a: float(ref(*a))


def _fast_functions():
    rng = np.random.default_rng(0)
    ang = rng.uniform(-1.6, 1.6, 4000)  # reduced / geodetic latitudes, rad
    big = rng.uniform(-7e6, 7e6, (2, 4000)) * rng.choice([1.0, 1e-3, 1e-6], (2, 4000))  # ECEF-sized, and smaller
    wide = rng.uniform(-1e3, 1e3, 4000) * rng.choice([1.0, 1e-3], 4000)  # tangents
    return (_checked(math.sin, np.sin, ang), _checked(math.cos, np.cos, ang), _checked(math.tan, np.tan, ang),
            _checked(math.atan, np.arctan, wide), _checked(math.atan2, np.arctan2, *big),
            # CPython's complex abs is the C library's hypot(), as numpy's is
            _checked(lambda x, y: abs(complex(x, y)), np.hypot, *big))


_sin, _cos, _tan, _atan, _atan2, _hypot = _fast_functions()


class LocalGeodesy:
    """``pymap3d.enu2geodetic`` (WGS84, degrees) for one fixed ENU origin, some 30x faster (6 us a point).

    The same arithmetic as pymap3d 3.x in the same order -- enu2uvw plus the origin's ECEF position, then
    You (2000)'s ecef2geodetic -- on Python floats, with the per-origin constants computed once by pymap3d
    and numpy themselves; the transcendental functions are the C library's where they equal numpy's
    (checked at import; numpy's otherwise).  So the results are pymap3d's to the last bit (the tests
    compare them over +-2 km); degenerate or non-finite input goes to pymap3d itself.
    """

    def __init__(self, origin):
        self.origin = tuple(float(v) for v in origin)
        lat0, lon0, h0 = self.origin
        ell = pymap3d.Ellipsoid.from_name("wgs84")
        self._ell = ell
        a, b = ell.semimajor_axis, ell.semiminor_axis
        self._a, self._b = a, b
        x0, y0, z0 = pymap3d.geodetic2ecef(lat0, lon0, h0, ell, deg=True)
        self._x0, self._y0, self._z0 = float(x0), float(y0), float(z0)
        la, lo = np.radians(lat0), np.radians(lon0)
        self._cl, self._sl, self._co, self._so = (float(f(v)) for f, v in ((np.cos, la), (np.sin, la),
                                                                          (np.cos, lo), (np.sin, lo)))
        E = np.sqrt(a**2 - b**2)
        self._E, self._E2, self._2E = float(E), float(E**2), float(2 * E)
        self._a2, self._b2, self._ab = a**2, b**2, a / b
        self._lim = math.pi / 2 - float(np.finfo(np.float64).eps)

    def enu2geodetic(self, e: float, n: float, u: float) -> tuple[float, float, float]:
        """One ENU point (m) to (lat deg, lon deg, alt m)."""
        e, n, u = float(e), float(n), float(u)
        # enu2ecef
        t = self._cl * u - self._sl * n
        z = self._z0 + (self._sl * u + self._cl * n)
        x = self._x0 + (self._co * t - self._so * e)
        y = self._y0 + (self._so * t + self._co * e)
        # ecef2geodetic
        a, b, E, E2 = self._a, self._b, self._E, self._E2
        r = math.sqrt(x * x + y * y + z * z)
        q = r * r - E2
        uu = math.sqrt(0.5 * q + 0.5 * _hypot(q, self._2E * z))
        hxy = _hypot(x, y)
        if not (uu > 1e-8 and hxy > 1e-8 and math.isfinite(r)):  # the poles, the centre, NaN: pymap3d's branches
            lat, lon, alt = pymap3d.enu2geodetic(e, n, u, *self.origin, self._ell, deg=True)
            return float(lat), float(lon), float(alt)
        huE = _hypot(uu, E)
        beta = _atan(huE / uu * z / hxy)
        sb, cb = _sin(beta), _cos(beta)
        beta = beta + ((b * uu - a * huE + E2) * sb) / (a * huE * 1 / cb - E2 * cb)
        lim = self._lim
        if beta >= lim:
            lat, cb = math.pi / 2, 0.0
        elif beta <= -lim:
            lat, cb = -math.pi / 2, 0.0
        else:
            lat, cb = _atan(self._ab * _tan(beta)), _cos(beta)
        alt = _hypot(z - b * _sin(beta), hxy - a * cb)
        if x * x / self._a2 + y * y / self._a2 + z * z / self._b2 < 1:  # inside the ellipsoid
            alt = -alt
        return math.degrees(lat), math.degrees(_atan2(y, x)), alt


@dataclass
class GnssFix:
    stamp: float  # simulation time, s
    frame_id: str
    latitude: float  # deg
    longitude: float  # deg
    altitude: float  # m above the WGS84 ellipsoid
    enu: np.ndarray  # the (noisy) antenna position in the local ENU frame, m
    covariance: np.ndarray  # 3x3, m^2, ENU (NavSatFix convention)


class Gnss:
    """One fix per antenna from the twin's ``gps_pos`` / ``gps_aux_pos`` sensors.

    World frame = ENU with its origin at the geodetic *origin* (lat deg, lon deg, alt m).
    Noise: N(0, sigma_h^2) on east and north, N(0, sigma_v^2) on up, independent per antenna and fix.
    """

    rate = 10.0  # Hz, the robot's receivers (the simulator's default; it owns the schedule)

    def __init__(self, twin, cfg, rng: np.random.Generator | None, origin=None):
        self.twin = twin
        self.rng = rng
        self.origin = tuple(float(v) for v in (origin if origin is not None else cfg["sensors.geodetic_origin"]))
        self.sigma_h = float(cfg["sensors.gps_horizontal_noise"])
        self.sigma_v = float(cfg["sensors.gps_vertical_noise"])
        self._sigma = np.array([self.sigma_h, self.sigma_h, self.sigma_v])
        self.covariance = np.diag(self._sigma ** 2)
        self._geo = LocalGeodesy(self.origin)
        self._sensors = twin.info.sensors
        self._idx = {}  # frames -> sensordata indices of their antennas' positions

    def _geodesy(self) -> LocalGeodesy:
        if self._geo.origin != self.origin:  # the origin was changed after construction
            self._geo = LocalGeodesy(self.origin)
        return self._geo

    def to_geodetic(self, enu) -> tuple[float, float, float]:
        return self._geodesy().enu2geodetic(enu[0], enu[1], enu[2])

    def to_enu(self, lat: float, lon: float, alt: float) -> np.ndarray:
        lat0, lon0, h0 = self.origin
        return np.array(pymap3d.geodetic2enu(lat, lon, alt, lat0, lon0, h0, deg=True), dtype=float)

    def read(self, frame_id: str = "gps_link") -> GnssFix:
        return self.read_all((frame_id,))[0]

    def read_all(self, frames=tuple(ANTENNAS)) -> list[GnssFix]:
        """One fix per antenna in *frames* (one noise draw for all of them)."""
        idx = self._idx.get(frames)
        if idx is None:
            idx = self._idx[frames] = np.array([self._sensors[ANTENNAS[f]][0] + i for f in frames for i in range(3)])
        enu = self.twin.data.sensordata[idx].reshape(-1, 3)
        if self.rng is not None:
            enu = enu + self.rng.normal(0.0, 1.0, enu.shape) * self._sigma
        geo = self._geodesy().enu2geodetic
        t = self.twin.time
        cov = self.covariance
        return [GnssFix(t, f, *geo(*p), e, cov.copy()) for f, p, e in zip(frames, enu.tolist(), enu)]
