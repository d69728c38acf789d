"""Dual GNSS: each antenna's world (ENU) position to WGS84 latitude, longitude and ellipsoidal height."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d

ANTENNAS = {"gps_link": "gps_pos", "gps_aux_link": "gps_aux_pos"}  # frame id -> twin sensor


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

    def to_geodetic(self, enu) -> tuple[float, float, float]:
        lat0, lon0, h0 = self.origin
        lat, lon, alt = pymap3d.enu2geodetic(float(enu[0]), float(enu[1]), float(enu[2]), lat0, lon0, h0, deg=True)
        return float(lat), float(lon), float(alt)

    def to_enu(self, lat: float, lon: float, alt: float) -> np.ndarray:
        lat0, lon0, h0 = self.origin
        return np.array(pymap3d.geodetic2enu(lat, lon, alt, lat0, lon0, h0, deg=True), dtype=float)

    def read(self, frame_id: str = "gps_link") -> GnssFix:
        return self.read_all((frame_id,))[0]

    def read_all(self, frames=tuple(ANTENNAS)) -> list[GnssFix]:
        """One fix per antenna in *frames*, converted in one vectorised pymap3d call."""
        enu = np.array([self.twin.sensor(ANTENNAS[f]) for f in frames])
        if self.rng is not None:
            enu = enu + self.rng.normal(0.0, 1.0, enu.shape) * self._sigma
        lat0, lon0, h0 = self.origin
        lat, lon, alt = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], lat0, lon0, h0, deg=True)
        t = self.twin.time
        return [GnssFix(t, f, float(lat[k]), float(lon[k]), float(alt[k]), enu[k], self.covariance.copy())
                for k, f in enumerate(frames)]
