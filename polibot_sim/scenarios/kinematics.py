"""The locked robot's quasi-static reference: its rigid hull resting on its road-wheel circles over a profile.

With the suspension locked the hull and its road wheels are one rigid body.  Driven slowly over a profile it
rests, at each position, on the wheels that give its CoG the lowest height with no wheel below the ground: a
linear programme in the hull's height z_b and its nose-up slope s (small angles), minimise z_b + x_G s subject to
z_b + x_i s >= c(X + x_i) for every road wheel i at x_i, where c(X) is the lowest centre height of a circle of
the wheel's radius plus the belt's thickness above the profile at X, less its height on flat ground.  The rise
of the CoG and the slope it gives are what the wheel layout alone imposes; the twin's locked bump is compared
with them (test_scenarios.py) before its bounce is compared with the paper's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from ..model.templates import unit_layout


@dataclass(frozen=True)
class RestPoses:
    x_base: np.ndarray  # base_link x over the profile (m)
    rise: np.ndarray  # CoG height above its flat-ground height (m)
    pitch_up: np.ndarray  # nose-up pitch (rad)

    def extremes(self) -> dict:
        """Largest CoG rise (mm) and the largest nose-up and nose-down pitch (deg)."""
        return {"rise_mm": 1e3 * float(self.rise.max()),
                "nose_up_deg": math.degrees(float(self.pitch_up.max())),
                "nose_down_deg": math.degrees(float(-self.pitch_up.min()))}


def wheel_circles(cfg) -> tuple[np.ndarray, float]:
    """Road-wheel x positions of one side (base_link, front first) and the circle radius the ground sees."""
    xs = np.array([float(w[0]) for u in unit_layout(cfg).values() for w in u.wheels])
    return xs, float(cfg["geometry.road_wheel_radius"] + cfg["track.belt_thickness"])


def circle_lift(profile_x: np.ndarray, profile_h: np.ndarray, r: float, x: np.ndarray, n: int = 401) -> np.ndarray:
    """Lowest centre height of a circle of radius *r* at each *x* clearing the profile, above its flat height."""
    u = np.linspace(-r, r, n)
    arc = np.sqrt(np.maximum(r * r - u * u, 0.0)) - r
    h = np.interp(np.asarray(x)[:, None] + u[None, :], profile_x, profile_h)
    return np.max(h + arc[None, :], axis=1)


def locked_rest_poses(cfg, profile_x, profile_h, x_base) -> RestPoses:
    """The locked hull's rest pose at each base_link x in *x_base* over the profile (*profile_x*, *profile_h*).

    The programme has two unknowns, so its optimum is a vertex where two wheels touch: every pair is tried, the
    feasible ones kept (no wheel below its lift), and the lowest CoG taken.  It is bounded because the CoG lies
    between the front and the rear wheel."""
    xs, r = wheel_circles(cfg)
    x_g = float(cfg["inertia.cog"][0])
    if not xs.min() < x_g < xs.max():
        raise ValueError(f"the CoG x {x_g} m must lie between the rear and the front road wheel {xs.min()}..{xs.max()}")
    x_base = np.asarray(x_base, dtype=float)
    lift = circle_lift(np.asarray(profile_x, float), np.asarray(profile_h, float), r,
                       (x_base[:, None] + xs[None, :]).ravel()).reshape(len(x_base), len(xs))
    best = np.full(len(x_base), np.inf)
    slope = np.zeros(len(x_base))
    for i, j in combinations(range(len(xs)), 2):
        s = (lift[:, i] - lift[:, j]) / (xs[i] - xs[j])
        z_b = lift[:, i] - xs[i] * s
        ok = np.all(z_b[:, None] + xs[None, :] * s[:, None] >= lift - 1e-12, axis=1)
        cog = np.where(ok, z_b + x_g * s, np.inf)
        take = cog < best
        best[take], slope[take] = cog[take], s[take]
    return RestPoses(x_base, best, np.arctan(slope))
