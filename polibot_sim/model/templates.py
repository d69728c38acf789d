"""Subsystem templates of the POLIBOT assembly (paper 2.1, in the manner of Adams/ATV and Chrono::Vehicle).

Each template turns the config into a small description (bodies, joints,
geoms, sites and the spring-damper elements between them) in base_link
coordinates; :mod:`polibot_sim.model.builder` assembles them into MJCF.

* :class:`Hull`: the body, with the inertia that closes the robot's totals.
* :class:`Sprocket`: drive sprocket on a revolute joint (speed or torque input).
* :class:`FrontUnit`: swing arm in two parts - a hinged arm and a sliding
  part joined by a translational joint that carries the track tensioner -
  with two road wheels and a shock absorber to the hull.
* :class:`MiddleUnit`: two swing arms with one road wheel each and one
  spring-damper between their upward levers (load sharing between wheels).
* :class:`RearUnit`: one swing arm, one road wheel, a shock to the hull.
* Track: the belt.  Its ground-side run is a chain of rocking "pads", one
  under each road wheel, hinged at the wheel's axle and spanning half-way
  to the neighbouring wheels: capsules of radius road wheel + belt
  thickness whose surface moves at the belt speed (MuJoCo
  ``geom/surfacevel``).  The belt has no longitudinal degrees of freedom;
  each pad pitches to lie on the ground, so the belt bridges any gap
  shorter than a pad (0.1-0.35 m, more than the 100 mm between the paper's
  strips) and the ground reaction on a pad passes through its wheel's
  axle, as it does through a real road wheel.  The front and rear inclined runs towards the sprocket are thin
  capsules on the hull.  The belt's tension is a spatial tendon through the
  wheel tangent points with the belt's longitudinal stiffness (E A x 100 / L,
  paper 2.1) in series with the tensioner spring of the front unit.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SIDES = ("left", "right")


def side_y(cfg, side: str) -> float:
    g = cfg["geometry.track_gauge"] / 2.0
    return g if side == "left" else -g


@dataclass
class Part:
    """A rigid part in base_link coordinates at the design pose."""

    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray  # principal moments about its own COM, base_link axes

    def inertia_about(self, point: np.ndarray) -> np.ndarray:
        d = self.com - point
        return np.diag(self.inertia) + self.mass * (d @ d * np.eye(3) - np.outer(d, d))


def box_inertia(m: float, sx: float, sy: float, sz: float) -> np.ndarray:
    return m / 12.0 * np.array([sy ** 2 + sz ** 2, sx ** 2 + sz ** 2, sx ** 2 + sy ** 2])


def cyl_inertia_y(m: float, r: float, w: float) -> np.ndarray:
    ix = m * (3 * r ** 2 + w ** 2) / 12.0
    return np.array([ix, m * r ** 2 / 2.0, ix])


@dataclass
class Unit:
    """One suspension unit of one side: a chain of bodies hinged to the hull."""

    key: str
    pivot: np.ndarray  # [x, z]
    wheels: list[np.ndarray]  # [x, z] wheel centres (design pose)
    pads: list[tuple[float, float]]  # x range of the belt pad under each wheel
    parts: list[Part] = field(default_factory=list)


PAD_MASS_FRACTION = 0.4  # assumed: share of the belt mass on the ground-side run


def pad_mass(cfg) -> float:
    return cfg["track.belt_mass"] * PAD_MASS_FRACTION / 5.0


def wheel_centre_z(cfg) -> float:
    return -cfg["geometry.ground_depth"] + cfg["track.belt_thickness"] + cfg["geometry.road_wheel_radius"]


def unit_layout(cfg) -> dict[str, Unit]:
    """Design-pose layout of the suspension units of one side (x, z in base_link)."""
    zw = wheel_centre_z(cfg)
    fw = cfg["suspension.front.wheels_x"]
    mw = cfg["suspension.middle.wheels_x"]
    rw = cfg["suspension.rear.wheel_x"]
    xs = [fw[0], fw[1], mw[0], mw[1], rw]
    if not all(a > b for a, b in zip(xs, xs[1:])):
        from ..errors import ConfigError
        raise ConfigError(f"road wheel x positions {xs} must decrease from front to rear")
    mid = [(a + b) / 2 for a, b in zip(xs, xs[1:])]
    units = {
        "front": Unit("front", np.array(cfg["suspension.front.pivot"]), [np.array([fw[0], zw]), np.array([fw[1], zw])],
                      [(mid[0], fw[0]), (mid[1], mid[0])]),
        "middle_front": Unit("middle_front",
                             np.array([cfg["suspension.middle.pivots_x"][0], cfg["suspension.middle.pivot_z"]]),
                             [np.array([mw[0], zw])], [(mid[2], mid[1])]),
        "middle_rear": Unit("middle_rear",
                            np.array([cfg["suspension.middle.pivots_x"][1], cfg["suspension.middle.pivot_z"]]),
                            [np.array([mw[1], zw])], [(mid[3], mid[2])]),
        "rear": Unit("rear", np.array(cfg["suspension.rear.pivot"]), [np.array([rw, zw])], [(rw, mid[3])]),
    }
    return units


def wheelbase(cfg) -> float:
    return cfg["suspension.front.wheels_x"][0] - cfg["suspension.rear.wheel_x"]


def belt_stiffness(cfg, length: float) -> float:
    """Longitudinal belt stiffness E A multiplier / L (paper 2.1 and Table I)."""
    area = cfg["track.belt_width"] * cfg["track.belt_thickness"]
    return cfg["track.rubber_E"] * area * cfg["track.longitudinal_multiplier"] / length


def sprocket_armature(cfg) -> float:
    """Rotor inertia reflected through the gear plus the belt's mass on the pitch radius."""
    g = cfg["drive.gear_ratio"]
    r = cfg["geometry.sprocket_pitch_radius"]
    return cfg["drive.motor_rotor_inertia"] * g * g + cfg["track.belt_mass"] * r * r


def part_list(cfg) -> list[Part]:
    """Every part except the hull, both sides, at the design pose (for the inertia balance)."""
    pm = "inertia.part_masses."
    r_w = cfg["geometry.road_wheel_radius"]
    w_w = cfg["geometry.road_wheel_width"]
    parts: list[Part] = []
    units = unit_layout(cfg)
    for side in SIDES:
        y = side_y(cfg, side)
        m = cfg[pm + "sprocket"]
        parts.append(Part(f"{side}_sprocket", m, np.array([0.0, y, 0.0]),
                          cyl_inertia_y(m, cfg["geometry.sprocket_pitch_radius"], 0.05)))
        for u in units.values():
            for i, wc in enumerate(u.wheels):
                mw = cfg[pm + "road_wheel"]
                parts.append(Part(f"{side}_{u.key}_wheel{i}", mw, np.array([wc[0], y, wc[1]]),
                                  cyl_inertia_y(mw, r_w, w_w)))
                x0, x1 = u.pads[i]
                mp = pad_mass(cfg)
                parts.append(Part(f"{side}_{u.key}_pad{i}", mp, np.array([(x0 + x1) / 2, y, wc[1]]),
                                  box_inertia(mp, x1 - x0, 0.12, 0.02)))
            if u.key == "front":
                ma = cfg[pm + "front_arm"]
                slide_base = (u.wheels[0] + u.wheels[1]) / 2
                c = (u.pivot + slide_base) / 2
                parts.append(Part(f"{side}_front_arm", ma, np.array([c[0], y, c[1]]), box_inertia(ma, 0.2, 0.04, 0.04)))
                ms = cfg[pm + "front_slider"]
                parts.append(Part(f"{side}_front_slider", ms, np.array([slide_base[0], y, slide_base[1]]),
                                  box_inertia(ms, 0.25, 0.04, 0.04)))
            else:
                ma = cfg[pm + ("rear_arm" if u.key == "rear" else "middle_arm")]
                c = (u.pivot + u.wheels[0]) / 2
                parts.append(Part(f"{side}_{u.key}_arm", ma, np.array([c[0], y, c[1]]),
                                  box_inertia(ma, 0.2, 0.04, 0.04)))
    return parts


def hull_inertial(cfg) -> Part:
    """The hull's mass, COM and inertia so the assembly has the config's totals (paper Tables II-III)."""
    from ..errors import ConfigError

    parts = part_list(cfg)
    total = cfg["inertia.mass"]
    cog = np.array(cfg["inertia.cog"])
    m_parts = sum(p.mass for p in parts)
    m_h = total - m_parts
    if m_h <= 0.2 * total:
        raise ConfigError(f"part masses sum to {m_parts:.2f} kg, leaving {m_h:.2f} kg for the hull of a "
                          f"{total:.1f} kg robot; expected the hull to carry at least 20 %")
    c_h = (total * cog - sum(p.mass * p.com for p in parts)) / m_h
    I_target = np.diag(cfg["inertia.moments"])
    I_parts = sum(p.inertia_about(cog) for p in parts)
    d = c_h - cog
    I_h = I_target - I_parts - m_h * (d @ d * np.eye(3) - np.outer(d, d))
    w, _ = np.linalg.eigh(I_h)
    if w.min() <= 0 or w[0] + w[1] < w[2] - 1e-9:
        raise ConfigError(f"inertia.moments {list(cfg['inertia.moments'])} cannot be met: the hull would need "
                          f"principal moments {np.round(w, 3).tolist()} kg m^2 (must be positive and satisfy the "
                          f"triangle inequality)")
    shift = np.array(cfg["inertia.hull_shift"]) if "inertia.hull_shift" in cfg else np.zeros(3)
    return Part("hull", m_h, c_h + shift, I_h)  # inertia here is a full 3x3 matrix about its COM
