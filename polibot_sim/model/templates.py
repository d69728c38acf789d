"""Subsystem templates of the POLIBOT assembly (paper 2.1), one class per subsystem of one side, in the manner of
Chrono::Vehicle's tracked-vehicle templates.

Each template describes its rigid parts once (:class:`Part`) and emits its bodies (:class:`Link`) into a
:class:`mujoco.MjSpec`; the bodies' inertials and the hull's inertia balance both come from those parts.
Templates: :class:`Hull`, :class:`Sprocket`, :class:`FrontUnit`, :class:`MiddleUnit`, :class:`RearUnit`,
:class:`Track`; the shared attributes are the builder's MJCF default classes.  What each unit holds and how
the belt is modelled: docs/design.md, "model.templates".
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ..errors import ConfigError

SIDES = ("left", "right")
PAD_MASS_FRACTION = 0.4  # assumed: share of the belt mass on the ground-side run
PAD_RANGE = 0.5  # rad, pad pitch travel relative to its arm (assumed: belt wrap limit)
BAR_SECTION = (0.04, 0.04)  # m (y, z): assumed cross-section of every swing-arm part
ARM_LENGTH = 0.2  # m: assumed length of the box standing for a swing arm (and the front unit's hinged part)
SLIDER_LENGTH = 0.25  # m: assumed length of the front unit's sliding part (it spans both road wheels)
SPROCKET_WIDTH = 0.05  # m: assumed
PAD_SECTION = (0.12, 0.02)  # m (y, z): the belt's width and a slab of it
TENSIONER_TRAVEL = 0.04  # m: assumed, either way
PM = "inertia.part_masses."
_CAPSULE, _CYLINDER, _BOX = mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_BOX


def side_y(cfg, side: str) -> float:
    g = cfg["geometry.track_gauge"] / 2.0
    return g if side == "left" else -g


def box_inertia(m: float, sx: float, sy: float, sz: float) -> np.ndarray:
    return m / 12.0 * np.array([sy ** 2 + sz ** 2, sx ** 2 + sz ** 2, sx ** 2 + sy ** 2])


def cyl_inertia_y(m: float, r: float, w: float) -> np.ndarray:
    ix = m * (3 * r ** 2 + w ** 2) / 12.0
    return np.array([ix, m * r ** 2 / 2.0, ix])


def quat_y(a: float) -> np.ndarray:
    """Rotation about +y by -a: positive *a* lifts a point ahead of the pivot (nose-up in base_link [x, z])."""
    return np.array([math.cos(-a / 2), 0.0, math.sin(-a / 2), 0.0])


def _up_normal(d: np.ndarray) -> np.ndarray:
    """Unit normal of direction *d* ([x, z]) pointing up."""
    n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    return n if n[1] > 0 else -n


@dataclass
class Part:
    """A rigid part in base_link coordinates at the design pose."""

    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray  # principal moments about its own COM, base_link axes (the hull's: a full 3x3 matrix)

    def inertia_about(self, point: np.ndarray) -> np.ndarray:
        d = self.com - point
        I = self.inertia if np.ndim(self.inertia) == 2 else np.diag(self.inertia)
        return I + self.mass * (d @ d * np.eye(3) - np.outer(d, d))


@dataclass
class Link:
    """One body a template emits: its frame's origin (base_link, design pose, base_link axes) and its parts."""

    name: str
    origin: np.ndarray  # [x, y, z]
    parts: list[Part]

    def mass_properties(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Mass, COM (base_link) and inertia tensor about the COM of the link's parts together."""
        if len(self.parts) == 1:
            p = self.parts[0]
            return p.mass, p.com, p.inertia if np.ndim(p.inertia) == 2 else np.diag(p.inertia)
        m = sum(p.mass for p in self.parts)
        c = sum(p.mass * p.com for p in self.parts) / m
        return m, c, sum(p.inertia_about(c) for p in self.parts)

    def set_inertial(self, body) -> None:
        m, c, I = self.mass_properties()
        body.mass, body.ipos, body.explicitinertial = m, c - self.origin, True
        if np.any(I - np.diag(np.diag(I))):
            body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        else:
            body.inertia = np.diag(I)


@dataclass
class Unit:
    """The design-pose layout of one suspension unit of one side."""

    key: str
    pivot: np.ndarray  # [x, z]
    wheels: list[np.ndarray]  # [x, z] wheel centres
    pads: list[tuple[float, float]]  # x range of the belt pad under each wheel


@dataclass
class Build:
    """What the templates emit into: the spec, the suspension state and the static analysis' results."""

    spec: mujoco.MjSpec
    locked: bool
    pose: dict  # '<side>_<unit>' -> (arm angle, tensioner slide) of the settled pose (locked build)
    tensioner_ref: dict  # side -> tensioner spring reference, m
    pad_ref: dict | None  # pad joint -> settled angle (the rest angle of its rocking spring); None: no spring
    shear: bool  # the belt's friction comes from the shear law (polibot_sim.physics.track), not MuJoCo

    def cls(self, name: str):
        d = self.spec.find_default(name)
        if d is None:
            raise KeyError(f"default class '{name}' is not declared (polibot_sim.model.builder.add_defaults)")
        return d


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
        raise ConfigError(f"road wheel x positions {xs} must decrease from front to rear")
    mid = [(a + b) / 2 for a, b in zip(xs, xs[1:])]
    mp = np.array
    px, pz = cfg["suspension.middle.pivots_x"], cfg["suspension.middle.pivot_z"]
    return {
        "front": Unit("front", mp(cfg["suspension.front.pivot"]), [mp([fw[0], zw]), mp([fw[1], zw])],
                      [(mid[0], fw[0]), (mid[1], mid[0])]),
        "middle_front": Unit("middle_front", mp([px[0], pz]), [mp([mw[0], zw])], [(mid[2], mid[1])]),
        "middle_rear": Unit("middle_rear", mp([px[1], pz]), [mp([mw[1], zw])], [(mid[3], mid[2])]),
        "rear": Unit("rear", mp(cfg["suspension.rear.pivot"]), [mp([rw, zw])], [(rw, mid[3])]),
    }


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


class Subsystem:
    """A subsystem of one side: the links (bodies with their parts) it emits."""

    def __init__(self, cfg, side: str):
        self.cfg, self.side, self.y = cfg, side, side_y(cfg, side)
        self._links: list[Link] | None = None

    def at(self, xz) -> np.ndarray:
        """A base_link [x, z] point of this side as [x, y, z]."""
        return np.array([xz[0], self.y, xz[1]])

    def links(self) -> list[Link]:
        """The bodies this subsystem emits, with their parts (made once per template)."""
        if self._links is None:
            self._links = self._make_links()
        return self._links

    def _make_links(self) -> list[Link]:
        raise NotImplementedError

    def parts(self) -> list[Part]:
        return [p for link in self.links() for p in link.parts]


class Sprocket(Subsystem):
    """The drive sprocket on a revolute joint about y at the base_link origin of its side."""

    def _make_links(self) -> list[Link]:
        m, c = self.cfg[PM + "sprocket"], self.at([0.0, 0.0])
        inertia = cyl_inertia_y(m, self.cfg["geometry.sprocket_pitch_radius"], SPROCKET_WIDTH)
        return [Link(f"{self.side}_sprocket", c, [Part(f"{self.side}_sprocket", m, c, inertia)])]

    def add_to(self, hull, b: Build) -> None:
        link, = self.links()
        r_s = self.cfg["geometry.sprocket_pitch_radius"]
        body = hull.add_body(name=link.name, pos=link.origin)
        body.add_joint(b.cls("sprocket"), name=f"{self.side}_sprocket_joint")
        link.set_inertial(body)
        body.add_geom(b.cls("visual"), type=_CYLINDER, size=[r_s, 0.03, 0], zaxis=[0, 1, 0], rgba=[0.2, 0.2, 0.2, 1])
        body.add_geom(b.cls("visual"), type=_BOX, size=[0.01, 0.031, r_s * 0.9], rgba=[0.9, 0.9, 0.9, 1])


class Track(Subsystem):
    """The belt of one side: pads under the wheels, inclined runs on the hull, the tension tendon."""

    def __init__(self, cfg, side: str):
        super().__init__(cfg, side)
        self.units = unit_layout(cfg)
        self._path = self._make_path()

    def _make_links(self) -> list[Link]:
        return []  # the pads hang on the units' bodies and are listed there (pad_link)

    def pad_link(self, name: str, wheel: np.ndarray, span: tuple[float, float]) -> Link:
        mp = pad_mass(self.cfg)
        part = Part(name, mp, self.at([(span[0] + span[1]) / 2, wheel[1]]),
                    box_inertia(mp, span[1] - span[0], *PAD_SECTION))
        return Link(name, self.at(wheel), [part])

    def add_pad(self, parent, parent_link: Link, pad: Link, span: tuple[float, float], b: Build) -> None:
        """The pad body hinged at its wheel's axle: a capsule along x over *span* (base_link x)."""
        cfg = self.cfg
        a, c = span[0] - pad.origin[0], span[1] - pad.origin[0]
        # with the shear law no contact friction holds a pad's rocking about its axle; the belt's tension does, by
        # keeping the belt straight between the wheels: a restoring moment of about T0 x the pad's length per rad
        spring = b.pad_ref is not None and b.shear
        k = cfg["track.initial_tension"] * (c - a) * cfg["track_ground.pad_tension_lever"] if spring else 0.0
        body = parent.add_body(name=pad.name, pos=pad.origin - parent_link.origin)
        body.add_joint(b.cls("pad"), name=f"{pad.name}_joint", stiffness=k,
                       springref=b.pad_ref.get(f"{pad.name}_joint", 0.0) if spring else 0.0)
        pad.set_inertial(body)
        r_shoe = cfg["geometry.road_wheel_radius"] + cfg["track.belt_thickness"]
        body.add_geom(b.cls("belt"), name=pad.name, type=_CAPSULE, size=[r_shoe, 0, 0], fromto=[a, 0, 0, c, 0, 0],
                      rgba=[0.05, 0.05, 0.05, 0.7])

    def path(self) -> list[tuple[str, str, np.ndarray]]:
        """The belt tendon's sites in order: (site, the link that carries it, [x, z] at the design pose)."""
        return self._path

    def _make_path(self) -> list[tuple[str, str, np.ndarray]]:
        r_w, r_s, s = self.cfg["geometry.road_wheel_radius"], self.cfg["geometry.sprocket_pitch_radius"], self.side
        u = self.units
        (w0, w1), wr, down = u["front"].wheels, u["rear"].wheels[0], np.array([0.0, -r_w])
        return [(f"{s}_belt_s0", "hull", np.array([r_s * 0.8, -r_s * 0.6])),
                (f"{s}_belt_f0", f"{s}_front_slider", w0 + _up_normal(w0) * r_w),
                (f"{s}_belt_f1", f"{s}_front_slider", w0 + down),
                (f"{s}_belt_f2", f"{s}_front_slider", w1 + down),
                (f"{s}_belt_middle_front", f"{s}_middle_front_arm", u["middle_front"].wheels[0] + down),
                (f"{s}_belt_middle_rear", f"{s}_middle_rear_arm", u["middle_rear"].wheels[0] + down),
                (f"{s}_belt_r0", f"{s}_rear_arm", wr + down),
                (f"{s}_belt_r1", f"{s}_rear_arm", wr + _up_normal(wr) * r_w),
                (f"{s}_belt_s1", "hull", np.array([-r_s * 0.8, -r_s * 0.6]))]

    def design_length(self) -> float:
        pts = [p for _, _, p in self.path()]
        return float(sum(np.linalg.norm(a - c) for a, c in zip(pts, pts[1:])))

    def loop_length(self) -> float:
        """Belt loop length for the stiffness E A / L: perimeter of the wheel/sprocket polygon plus wrap."""
        pts = [np.zeros(2), self.units["front"].wheels[0], self.units["rear"].wheels[0]]
        per = sum(np.linalg.norm(pts[i] - pts[(i + 1) % 3]) for i in range(3))
        return float(per + 2 * math.pi * self.cfg["geometry.road_wheel_radius"])

    def stiffness(self) -> float:
        return belt_stiffness(self.cfg, self.loop_length())

    def add_sites(self, body, link: Link, b: Build) -> None:
        for name, owner, p in self.path():
            if owner == link.name:
                body.add_site(b.cls("path"), name=name, pos=self.at(p) - link.origin)

    def add_to_hull(self, hull, hull_link: Link, b: Build) -> None:
        """The inclined runs (front: sprocket -> first wheel; rear: last wheel -> sprocket) and the hull's sites."""
        r_w, r_s, t_b = (self.cfg[k] for k in ("geometry.road_wheel_radius", "geometry.sprocket_pitch_radius",
                                               "track.belt_thickness"))
        wf, wr, o = self.units["front"].wheels[0], self.units["rear"].wheels[0], np.zeros(2)
        for run, (p, ra), (q, rb) in (("front_run", (o, r_s), (wf, r_w)), ("rear_run", (wr, r_w), (o, r_s))):
            n = _up_normal(q - p)
            p0, p1 = self.at(p + n * (ra + t_b / 2)), self.at(q + n * (rb + t_b / 2))
            hull.add_geom(b.cls("belt"), name=f"{self.side}_{run}", type=_CAPSULE, size=[t_b, 0, 0],
                          fromto=[*p0, *p1], rgba=[0.1, 0.1, 0.1, 1])
        self.add_sites(hull, hull_link, b)

    def add_tendon(self, b: Build) -> None:
        kb = self.stiffness()
        L0 = self.design_length() - self.cfg["track.initial_tension"] / kb
        t = b.spec.add_tendon(name=f"{self.side}_belt", stiffness=kb, damping=self.cfg["track.damping_ratio"] * kb,
                              springlength=[L0, L0], width=0.003, rgba=[0.1, 0.1, 0.1, 1])
        for name, _, _ in self.path():
            t.wrap_site(name)


class SuspensionUnit(Subsystem):
    """Swing arms hinged to the hull, each carrying road wheels and their belt pads."""

    def __init__(self, cfg, side: str, track: Track):
        super().__init__(cfg, side)
        self.track, self.layout = track, track.units

    def _wheel(self, key: str, i: int, wc: np.ndarray) -> Part:
        m = self.cfg[PM + "road_wheel"]
        inertia = cyl_inertia_y(m, self.cfg["geometry.road_wheel_radius"], self.cfg["geometry.road_wheel_width"])
        return Part(f"{self.side}_{key}_wheel{i}", m, self.at(wc), inertia)

    def _bar(self, name: str, mass_key: str, a: np.ndarray, c: np.ndarray, length: float = ARM_LENGTH) -> Part:
        m = self.cfg[PM + mass_key]
        return Part(name, m, self.at((a + c) / 2), box_inertia(m, length, *BAR_SECTION))

    def _arm(self, hull, key: str, link: Link, end: np.ndarray, b: Build):
        """The arm body at its pivot (locked: turned to its settled angle, no joint) with its visual to *end*."""
        ang = b.pose.get(f"{self.side}_{key}", (0.0, 0.0))[0]
        body = hull.add_body(name=link.name, pos=link.origin, quat=quat_y(ang) if b.locked else [1, 0, 0, 0])
        if not b.locked:
            body.add_joint(b.cls("arm"), name=f"{self.side}_{key}_arm_joint")
        link.set_inertial(body)
        body.add_geom(b.cls("visual"), type=_CAPSULE, size=[0.015, 0, 0],
                      fromto=[0, 0, 0, *(self.at(end) - link.origin)], rgba=[0.5, 0.5, 0.55, 1])
        return body

    def _wheel_visual(self, body, link: Link, wc: np.ndarray, b: Build) -> None:
        body.add_geom(b.cls("wheel"), pos=self.at(wc) - link.origin, zaxis=[0, 1, 0])

    def _shock(self, b: Build, key: str, site_a: str, site_b: str, design_length: float) -> None:
        """A shock absorber: preloaded against its top-out limit (the design length plus the static compression)."""
        top = design_length + self.cfg[f"suspension.{key}.static_compression"]
        rest = top + self.cfg[f"suspension.{key}.preload"] / self.cfg["suspension.shock_stiffness"]
        t = b.spec.add_tendon(b.cls("shock"), name=f"{self.side}_{key}_shock", springlength=[rest, rest],
                              range=[0.005, top])
        t.wrap_site(site_a)
        t.wrap_site(site_b)

    def _hull_shock_length(self, key: str) -> float:
        return float(np.linalg.norm(np.array(self.cfg[f"suspension.{key}.shock_hull"])
                                    - np.array(self.cfg[f"suspension.{key}.shock_arm"])))


class FrontUnit(SuspensionUnit):
    """Hinged arm + sliding part on the tensioner's translational joint, two road wheels, a shock to the hull."""

    def _make_links(self) -> list[Link]:
        s, u = self.side, self.layout["front"]
        base = (u.wheels[0] + u.wheels[1]) / 2  # the sliding part's origin, between its wheels
        arm = Link(f"{s}_front_arm", self.at(u.pivot), [self._bar(f"{s}_front_arm", "front_arm", u.pivot, base)])
        slider = Link(f"{s}_front_slider", self.at(base),
                      [self._bar(f"{s}_front_slider", "front_slider", base, base, SLIDER_LENGTH),
                       *(self._wheel("front", i, wc) for i, wc in enumerate(u.wheels))])
        pads = [self.track.pad_link(f"{s}_front_pad{i}", wc, u.pads[i]) for i, wc in enumerate(u.wheels)]
        return [arm, slider, *pads]

    def add_to(self, hull, hull_link: Link, b: Build) -> None:
        s, u, cfg = self.side, self.layout["front"], self.cfg
        arm, slider, *pads = self.links()
        body = self._arm(hull, "front", arm, (u.wheels[0] + u.wheels[1]) / 2, b)
        body.add_site(b.cls("mount"), name=f"{s}_front_shock_arm", pos=self.at(cfg["suspension.front.shock_arm"])
                      - arm.origin)
        axis = (slider.origin - arm.origin) / np.linalg.norm(slider.origin - arm.origin)
        slide = b.pose.get(f"{s}_front", (0.0, 0.0))[1] if b.locked else 0.0
        sb = body.add_body(name=slider.name, pos=slider.origin - arm.origin + axis * slide)
        if not b.locked:
            sb.add_joint(b.cls("tensioner"), name=f"{s}_front_tensioner_joint", axis=axis,
                         springref=b.tensioner_ref.get(s, 0.0))
        slider.set_inertial(sb)
        for wc in u.wheels:
            self._wheel_visual(sb, slider, wc, b)
        for pad, span in zip(pads, u.pads):
            self.track.add_pad(sb, slider, pad, span, b)
        self.track.add_sites(sb, slider, b)
        hull.add_site(b.cls("mount"), name=f"{s}_front_shock_hull", pos=self.at(cfg["suspension.front.shock_hull"]))

    def add_tendons(self, b: Build) -> None:
        self._shock(b, "front", f"{self.side}_front_shock_hull", f"{self.side}_front_shock_arm",
                    self._hull_shock_length("front"))


class _SingleWheelArms(SuspensionUnit):
    """Swing arms with one road wheel and one pad each."""

    keys: tuple[str, ...] = ()

    def _make_links(self) -> list[Link]:
        out = []
        for key in self.keys:
            u, name = self.layout[key], f"{self.side}_{key}"
            mass_key = "rear_arm" if key == "rear" else "middle_arm"
            out += [Link(f"{name}_arm", self.at(u.pivot),
                         [self._bar(f"{name}_arm", mass_key, u.pivot, u.wheels[0]), self._wheel(key, 0, u.wheels[0])]),
                    self.track.pad_link(f"{name}_pad0", u.wheels[0], u.pads[0])]
        return out

    def _add_arms(self, hull, b: Build) -> list:
        links, bodies = self.links(), []
        for key, arm, pad in zip(self.keys, links[0::2], links[1::2]):
            u = self.layout[key]
            body = self._arm(hull, key, arm, u.wheels[0], b)
            self._wheel_visual(body, arm, u.wheels[0], b)
            self.track.add_pad(body, arm, pad, u.pads[0], b)
            bodies.append((body, arm))
        return bodies


class MiddleUnit(_SingleWheelArms):
    """Two swing arms, one road wheel each, one spring-damper between their upward levers."""

    keys = ("middle_front", "middle_rear")

    def add_to(self, hull, hull_link: Link, b: Build) -> None:
        lever = self.cfg["suspension.middle.lever"]
        for key, (body, arm) in zip(self.keys, self._add_arms(hull, b)):
            body.add_site(b.cls("mount"), name=f"{self.side}_{key}_lever", pos=[0, 0, lever])
            self.track.add_sites(body, arm, b)

    def add_tendons(self, b: Build) -> None:
        # the lever tips stand the same height above their pivots: the design length is the pivots' distance
        length = float(np.linalg.norm(self.layout["middle_front"].pivot - self.layout["middle_rear"].pivot))
        self._shock(b, "middle", f"{self.side}_middle_front_lever", f"{self.side}_middle_rear_lever", length)


class RearUnit(_SingleWheelArms):
    """One swing arm, one road wheel, a shock absorber to the hull."""

    keys = ("rear",)

    def add_to(self, hull, hull_link: Link, b: Build) -> None:
        s, cfg = self.side, self.cfg
        (body, arm), = self._add_arms(hull, b)
        body.add_site(b.cls("mount"), name=f"{s}_rear_shock_arm", pos=self.at(cfg["suspension.rear.shock_arm"])
                      - arm.origin)
        self.track.add_sites(body, arm, b)
        hull.add_site(b.cls("mount"), name=f"{s}_rear_shock_hull", pos=self.at(cfg["suspension.rear.shock_hull"]))

    def add_tendons(self, b: Build) -> None:
        self._shock(b, "rear", f"{self.side}_rear_shock_hull", f"{self.side}_rear_shock_arm",
                    self._hull_shock_length("rear"))


def side_subsystems(cfg, side: str) -> tuple[Sprocket, Track, list[SuspensionUnit]]:
    track = Track(cfg, side)
    return Sprocket(cfg, side), track, [FrontUnit(cfg, side, track), MiddleUnit(cfg, side, track),
                                        RearUnit(cfg, side, track)]


def part_list(cfg, sides=None) -> list[Part]:
    """Every part except the hull, both sides, at the design pose (for the inertia balance).  *sides*: the
    templates of each side (side_subsystems), made here if not given."""
    parts = []
    for sprocket, track, units in sides or [side_subsystems(cfg, side) for side in SIDES]:
        for sub in (sprocket, track, *units):
            parts += sub.parts()
    return parts


class Hull:
    """The hull: the robot's mass, CoG and inertia (config, paper Tables II-III) less every other part's."""

    SENSOR_SITES = (("imu_link", "sensors.imu_position"), ("gps_link", "sensors.gps_position"),
                    ("gps_aux_link", "sensors.gps_aux_position"), ("cog", "inertia.cog"))

    def __init__(self, cfg, sides=None):
        self.cfg, self.sides = cfg, sides

    def part(self) -> Part:
        """The hull's mass, COM and inertia (a full 3x3 matrix about its COM) closing the config's totals."""
        cfg, parts = self.cfg, part_list(self.cfg, self.sides)
        total, cog = cfg["inertia.mass"], np.array(cfg["inertia.cog"])
        m_parts = sum(p.mass for p in parts)
        m_h = total - m_parts
        if m_h <= 0.2 * total:
            raise ConfigError(f"part masses sum to {m_parts:.2f} kg, leaving {m_h:.2f} kg for the hull of a "
                              f"{total:.1f} kg robot; expected the hull to carry at least 20 %")
        c_h = (total * cog - sum(p.mass * p.com for p in parts)) / m_h
        d = c_h - cog
        I_h = np.diag(cfg["inertia.moments"]) - sum(p.inertia_about(cog) for p in parts) \
            - m_h * (d @ d * np.eye(3) - np.outer(d, d))
        w, _ = np.linalg.eigh(I_h)
        if w.min() <= 0 or w[0] + w[1] < w[2] - 1e-9:
            raise ConfigError(f"inertia.moments {list(cfg['inertia.moments'])} cannot be met: the hull would need "
                              f"principal moments {np.round(w, 3).tolist()} kg m^2 (must be positive and satisfy the "
                              f"triangle inequality)")
        shift = np.array(cfg["inertia.hull_shift"]) if "inertia.hull_shift" in cfg else np.zeros(3)
        return Part("hull", m_h, c_h + shift, I_h)

    def link(self) -> Link:
        return Link("hull", np.zeros(3), [self.part()])

    def add_to(self, world, b: Build, pos, quat):
        """The hull body on a free joint at *pos*, *quat* (world), with the belly and the sensor frames."""
        cfg, link = self.cfg, self.link()
        body = world.add_body(name="hull", pos=pos, quat=quat)
        body.add_freejoint(name="root")
        link.set_inertial(body)
        bx0, bx1, bz, bhw = cfg["geometry.hull_belly"]
        body.add_geom(b.cls("visual"), name="hull_visual", type=_BOX, size=[(bx1 - bx0) / 2, bhw, 0.09],
                      pos=[(bx1 + bx0) / 2, 0, bz + 0.09], rgba=[0.75, 0.55, 0.2, 1])
        body.add_geom(b.cls("shoe"), name="belly", type=_BOX, size=[(bx1 - bx0) / 2, bhw, 0.01],
                      pos=[(bx1 + bx0) / 2, 0, bz + 0.01], rgba=[0.3, 0.3, 0.3, 1])
        body.add_site(name="base_link", pos=[0, 0, 0], size=[0.01, 0, 0])
        for name, key in self.SENSOR_SITES:
            body.add_site(name=name, pos=cfg[key], size=[0.01, 0, 0])
        return body, link


def hull_inertial(cfg) -> Part:
    """The hull's mass, COM and inertia so the assembly has the config's totals (paper Tables II-III)."""
    return Hull(cfg).part()


def assemble(cfg, b: Build, pos, quat) -> None:
    """Every subsystem of the robot into *b*'s spec: the hull at *pos*, *quat*, then each side's."""
    sides = [side_subsystems(cfg, side) for side in SIDES]
    hull, hull_link = Hull(cfg, sides).add_to(b.spec.worldbody, b, pos, quat)
    for sprocket, track, units in sides:
        sprocket.add_to(hull, b)
        track.add_to_hull(hull, hull_link, b)
        for unit in units:
            unit.add_to(hull, hull_link, b)
    if not b.locked:  # spring-dampers and the belt (a locked build has no joints for them to act on)
        for _, track, units in sides:
            for unit in units:
                unit.add_tendons(b)
            track.add_tendon(b)
