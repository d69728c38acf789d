"""Effect units.  Physical effects change the Twin; measurement effects the sensor readings.

An effect declares what it changes and never writes into the Twin (the contract of
:mod:`polibot_sim.physics.contracts`): a config delta (:meth:`Effect.modify_config`), a terrain delta
(:meth:`Effect.modify_terrain`), a ground-law modifier (:meth:`Effect.modify_ground`, which every ground law,
firm shear, Coulomb pads or soil, maps onto its own parameters), or per control period an
:class:`~polibot_sim.physics.contracts.EffectAction` (belt scale, hull wrench) from a read-only view
(:meth:`Effect.control`).  ``changes`` names which, for tools and reports.
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..common import G, rotate_xy
from ..errors import UserError
from ..physics.contracts import ControlView, EffectAction, GroundModifiers
from ..physics.terramechanics import SOIL_LIMITS, uniform_track_pressure


@dataclass(frozen=True)
class Param:
    name: str
    unit: str
    lo: float
    hi: float
    off: float
    meaning: str = ""
    start: float | None = None  # where a fit starts (None: off); see Effect.linear


class Effect:
    """Base class.  Subclasses set ``name``, ``meaning``, ``kind`` and ``params``."""

    name: ClassVar[str] = ""
    meaning: ClassVar[str] = ""
    kind: ClassVar[str] = "physical"  # or "measurement"
    metric: ClassVar[str] = "E_p"  # the validation metric the effect mostly drives
    # the residuals it is fitted on: 'segment' (errors within each manoeuvre segment, from its start) or
    # 'world' (the accumulated errors), see polibot_sim.diagnosis.diagnose.residual_vector
    fit_frame: ClassVar[str] = "segment"
    # the metrics whose residuals it is fitted on (empty: its own metric); an effect whose own metric is
    # too erratic in the twin to fit on names the steadier signal it also drives
    fit_on: ClassVar[tuple[str, ...]] = ()
    params: ClassVar[tuple[Param, ...]] = ()
    # what it changes: any of 'config', 'terrain', 'ground', 'soil', 'belt_scale', 'wrench', 'measurement',
    # 'start' (the heading the simulation starts at, where the ground is not the same in every direction)
    changes: ClassVar[tuple[str, ...]] = ()
    # whether the effect's residuals are near-linear in its parameters from "off": False for an effect whose
    # "off" is another law (the soil's is firm ground): the diagnosis then judges it by a fit from its
    # parameters' ``start``, never by the sensitivity columns at off
    linear: ClassVar[bool] = True
    # effects that must be in the model before this one can enter it
    requires: ClassVar[tuple[str, ...]] = ()
    # its physical signature: the metrics where the effect must show if it is there at all (a CoG shift pitches
    # the hull off the turns, 'static_pitch'; a grade pitches and rolls it, 'attitude'), whatever else it
    # changes.  The diagnosis keeps it only where the residual on these alone asks for it
    # (polibot_sim.diagnosis.forward._signature_tests); an effect that improves the fit elsewhere but not where
    # it must show stands in for something else
    must_show_on: ClassVar[tuple[str, ...]] = ()

    def __init__(self, **values):
        self.values = {p.name: p.off for p in self.params}
        for k, v in values.items():
            self.set(k, v)

    def set(self, key: str, value: float) -> None:
        p = {q.name: q for q in self.params}.get(key)
        if p is None:
            raise UserError(f"effect '{self.name}' has no parameter '{key}'; it has "
                            f"{', '.join(q.name for q in self.params)}")
        v = float(value)
        if not (math.isfinite(v) and p.lo <= v <= p.hi):
            raise UserError(f"effect '{self.name}': {key} = {value!r} {p.unit} is out of range; allowed "
                            f"{p.lo:g} .. {p.hi:g} {p.unit}")
        self.values[key] = v

    def __getitem__(self, key: str) -> float:
        return self.values[key]

    @property
    def is_off(self) -> bool:
        return all(self.values[p.name] == p.off for p in self.params)

    def as_dict(self) -> dict:
        return {"name": self.name, "params": dict(self.values)}

    def __repr__(self) -> str:
        return f"{self.name}({', '.join(f'{k}={v:g}' for k, v in self.values.items())})"

    # hooks (defaults do nothing)
    def modify_config(self, cfg):
        return cfg

    def modify_terrain(self, name: str, params: dict):
        return name, params

    def shapes_run(self, terrain) -> bool:
        """Whether a simulation on *terrain* (as the physical effects leave it) must run with this effect: every
        physical effect; a measurement effect only where what the sensors read depends on the run itself."""
        return self.kind == "physical"

    def start_yaw(self, yaw0: float) -> float:
        """The heading the robot truly started at, given the one the model takes from its sensors (*yaw0*)."""
        return yaw0

    def modify_ground(self, mods: GroundModifiers) -> GroundModifiers:
        return mods

    def modify_soil(self, soil, cfg):
        """The soil under the belts (a :class:`~polibot_sim.physics.terramechanics.Soil`, or None: firm ground)
        with this effect: the Twin builds its ground law on the result."""
        return soil

    def control(self, view: ControlView) -> EffectAction | None:
        """This control period's change (belt scale, hull wrench) from the Twin's read-only view; None: none."""
        return None

    def measure(self, kind: str, t: np.ndarray, value: np.ndarray, extra: dict) -> tuple[np.ndarray, np.ndarray]:
        return t, value

    # state an effect keeps between control periods, one value per twin it acts on (the twin owns none of it;
    # a twin that is gone takes its entry with it).  Not pickled or copied: a copy starts without state.
    def twin_state(self, twin):
        """The value :meth:`set_twin_state` stored for *twin*, None before."""
        st = self.__dict__.get("_twin_state")
        return None if st is None else st.get(twin)

    def set_twin_state(self, twin, value) -> None:
        st = self.__dict__.get("_twin_state")
        if st is None:
            st = self.__dict__["_twin_state"] = weakref.WeakKeyDictionary()
        st[twin] = value

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k != "_twin_state"}

    def __setstate__(self, state):
        self.__dict__.update(state)


# ---------------------------------------------------------------- physical effects
class TrackSlip(Effect):
    name = "track_slip"
    meaning = ("longitudinal slip of the tracks growing with traction: the belt moves over the ground at "
               "r omega (1 - i), i = k F_x sign(omega) / (W/2) per track (slip ratio grows with the traction ratio). "
               "With the shear track law it is the law's K: Wong-Chiang's straight-line slip at small traction is "
               "i = (2 K / (mu l)) F_x / (W/2), so k adds k mu_s l / 2 to the shear modulus K")
    metric = "E"
    params = (Param("k", "-", 0.0, 0.5, 0.0, "slip ratio per unit traction ratio"),)
    changes = ("ground",)

    def modify_ground(self, mods):
        return mods if self.is_off else mods + GroundModifiers(slip_k=self.values["k"])


class SkidResistance(Effect):
    name = "skid_resistance"
    meaning = ("lateral resistance to skid steering (Wong's turning resistance moment M = mu_t W l / 4): the "
               "yaw rate falls short of the kinematic one, the tracks' centres of rotation spread outwards. With "
               "the shear track law the turning resistance emerges from the shear across the belt: mu_t adds to "
               "its coefficient (lateral mu = mu_s + mu_t; config track_ground.lateral_mu_factor)")
    metric = "E_psi"
    params = (Param("mu_t", "-", 0.0, 0.5, 0.0, "lateral resistance coefficient"),)
    changes = ("ground",)

    def modify_ground(self, mods):
        return mods if self.is_off else mods + GroundModifiers(lateral_mu_add=self.values["mu_t"])


class TrackRadiusAsymmetry(Effect):
    name = "track_radius_asymmetry"
    meaning = "left and right effective sprocket radii differ (wear, tension): r_l = r (1 - d/2), r_r = r (1 + d/2)"
    metric = "E_psi"
    params = (Param("d", "-", -0.03, 0.03, 0.0, "relative radius difference (right - left) / r"),)

    changes = ("belt_scale",)

    def control(self, view):
        d = self.values["d"]
        if d == 0.0:
            return None
        return EffectAction(belt_scale=(1.0 - d / 2, 1.0 + d / 2))


class RollingResistance(Effect):
    name = "rolling_resistance"
    meaning = ("internal (track, wheels) and terrain rolling resistance F = c_rr W opposing motion: "
               "seen in torque and current")
    metric = "torque"
    params = (Param("c_rr", "-", 0.0, 0.15, 0.0, "rolling resistance coefficient"),)

    changes = ("wrench",)

    def control(self, view):
        c = self.values["c_rr"]
        if c == 0.0:
            return None
        v = view.sensor("base_linvel")
        sp = math.hypot(v[0], v[1])
        if sp < 1e-6:
            return None
        W = view.cfg["inertia.mass"] * G
        w = np.zeros(6)
        w[0:2] = -c * W * math.tanh(sp / 0.02) * np.array([v[0], v[1]]) / sp
        return EffectAction(wrench=w)


class CogOffset(Effect):
    name = "cog_offset"
    meaning = ("the centre of gravity away from its nominal place (payload, battery position): the hull sits "
               "pitched on its suspension, and the pivot turns about a shifted centre")
    metric = "E_p"
    changes = ("config",)
    params = (Param("dx", "m", -0.15, 0.15, 0.0, "forward offset"), Param("dz", "m", -0.08, 0.08, 0.0, "upward offset"))
    must_show_on = ("static_pitch",)  # the hull's pitch on its suspension, off the turns (issue 25)

    def modify_config(self, cfg):
        """Move the hull's mass (payload, battery) so the robot's CoG moves by (dx, 0, dz); the hull keeps
        its own inertia (config ``inertia.hull_shift``), so the robot's moments change by parallel-axis terms."""
        if self.is_off:
            return cfg
        from ..model import templates as T
        m_h = T.hull_inertial(cfg).mass
        k = cfg["inertia.mass"] / m_h
        old = np.array(cfg["inertia.hull_shift"])
        new = cfg.copy()
        new.set("inertia.hull_shift", (old + k * np.array([self.values["dx"], 0.0, self.values["dz"]])).tolist(),
                source="effect cog_offset")
        return new


class TerrainSlope(Effect):
    name = "terrain_slope"
    meaning = "the ground has a grade (along +x of the world): the hull tilts with it, the motors lift the robot up it"
    metric = "attitude"
    changes = ("terrain",)
    params = (Param("grade_deg", "deg", -10.0, 10.0, 0.0, "grade"),)
    must_show_on = ("attitude",)  # the hull's pitch and roll on the grade

    def modify_terrain(self, name, params):
        if self.values["grade_deg"] == 0.0 or name != "flat":
            return name, params
        p = dict(params)
        p["grade_deg"] = self.values["grade_deg"]
        return "slope", p


class SuspensionMismatch(Effect):
    name = "suspension_mismatch"
    meaning = ("shock-absorber stiffness and damping differ from nominal (seen in vertical acceleration, and in "
               "how far the hull pitches as the units ride over obstacles)")
    metric = "vertical_acceleration"
    # fitted on the hull's pitch and roll over the obstacles: the vertical acceleration of a tracked hull
    # crossing strips is impact-dominated and jumps with tiny input changes; the attitude is smooth in k
    fit_on = ("attitude",)
    changes = ("config",)
    params = (Param("k_factor", "-", 0.3, 3.0, 1.0, "stiffness / nominal"),
              Param("c_factor", "-", 0.3, 3.0, 1.0, "damping / nominal"))

    def modify_config(self, cfg):
        if self.is_off:
            return cfg
        new = cfg.copy()
        new.set("suspension.shock_stiffness", cfg["suspension.shock_stiffness"] * self.values["k_factor"],
                source="effect suspension_mismatch")
        new.set("suspension.shock_damping", cfg["suspension.shock_damping"] * self.values["c_factor"],
                source="effect suspension_mismatch")
        return new


# ---------------------------------------------------------------- soil effects (issue 22)
# The soil the effects build starts from SOIL_BASE: Wong's unloading line of the named loams (config soils:
# sandy_loam / clayey_soil: k0 4e7 Pa/m, A_u 5.03e8 Pa/m^2, both assumed there), a near-rigid linear
# pressure-sinkage (0.02 mm at the robot's own uniform pressure: the clayey soil's) and, where soil_shear is
# absent, a cohesionless shear at the firm ground's friction.  Each effect replaces only its own fields.
SOIL_Z0_MIN = 2e-5  # m: the stiffest sinkage soil_sinkage can name, and its "off"


def _soil_base(soil, cfg):
    from ..physics.terramechanics import Soil
    if soil is not None:
        return soil
    p0 = uniform_track_pressure(cfg)
    return Soil("fitted", n=1.0, k_c=0.0, k_phi=p0 / SOIL_Z0_MIN, c=0.0, phi=math.atan(cfg["contact.mu_static"]),
                K=float(cfg["track_ground.shear_modulus_K"]), k0=4.0e7, A_u=5.03e8)


class SoilShear(Effect):
    name = "soil_shear"
    meaning = ("the belts shear a soil, not firm ground: Mohr-Coulomb strength c + p tan(phi) developed over the "
               "shear displacement by Janosi-Hanamoto's K (Bekker-Wong soil under each belt, physics/soil.py). "
               "The pivots show it first: the turning resistance is the soil's lateral strength, with a cohesive "
               "part that does not scale with the load")
    metric = "E_psi"
    changes = ("soil",)
    linear = False  # its off is the firm law; the fit starts from a loam (vineyard_loam of config soils:)
    params = (Param("c", "kPa", 0.0, 20.0, 0.0, "cohesion", start=3.1),
              Param("phi", "deg", 0.0, 45.0, 0.0, "angle of internal shearing resistance", start=29.8),
              Param("K", "mm", 1.0, 60.0, 1.0, "shear deformation modulus", start=10.0))

    def modify_soil(self, soil, cfg):
        if self.is_off:
            return soil
        import dataclasses
        v = self.values
        return dataclasses.replace(_soil_base(soil, cfg), c=1e3 * v["c"], phi=math.radians(v["phi"]),
                                   K=1e-3 * v["K"])


class SoilSinkage(Effect):
    name = "soil_sinkage"
    meaning = ("the belts sink into the soil by Bekker's p = k z^n: z0 is the static sinkage under the robot's "
               "uniform track pressure W / (2 b l) (so k = p0 / z0^n), n its exponent; the compaction resistance "
               "b p0 z0 / (n + 1) per track follows from it (in torque), the hull sits lower by about z0")
    metric = "torque"
    changes = ("soil",)
    linear = False
    requires = ("soil_shear",)  # a soil that sinks but shears as firm ground is not one of the named soils
    params = (Param("z0", "mm", 1e3 * SOIL_Z0_MIN, 30.0, 1e3 * SOIL_Z0_MIN, "static sinkage at the uniform pressure",
                    start=1.0),
              Param("n", "-", 0.3, 1.6, 1.0, "sinkage exponent", start=1.0))

    def modify_soil(self, soil, cfg):
        if self.is_off:
            return soil
        import dataclasses
        z0, n = 1e-3 * self.values["z0"], self.values["n"]
        # held at the soil's own upper bound: the box's stiff corner (z0 0.02 mm at n 1.6: k 1.2e11) is past it,
        # and a refused soil ended a whole diagnosis there (bench/coverage.py case 1); any k past 1e9 is near-rigid
        k_phi = min(uniform_track_pressure(cfg) / z0 ** n, SOIL_LIMITS["k_phi"][1])
        return dataclasses.replace(_soil_base(soil, cfg), n=n, k_c=0.0, k_phi=k_phi)


# ---------------------------------------------------------------- measurement effects
class GpsLatency(Effect):
    name = "gps_latency"
    kind = "measurement"
    meaning = "GNSS fixes report the position of delay seconds earlier (receiver and link latency)"
    metric = "E_p"
    changes = ("measurement",)
    params = (Param("delay", "s", 0.0, 0.5, 0.0, "latency"),)

    def measure(self, kind, t, value, extra):
        if kind != "gps" or self.values["delay"] == 0.0:
            return t, value
        tt = t - self.values["delay"]
        out = np.stack([np.interp(tt, t, value[:, i]) for i in range(value.shape[1])], axis=1)
        return t, out


class GpsAntennaOffset(Effect):
    name = "gps_antenna_offset"
    kind = "measurement"
    meaning = "the primary antenna sits away from its nominal place on the hull (lever arm)"
    metric = "E_p"
    changes = ("measurement",)
    params = (Param("dx", "m", -0.4, 0.4, 0.0, "forward offset"), Param("dy", "m", -0.4, 0.4, 0.0, "leftward offset"))

    def measure(self, kind, t, value, extra):
        if kind != "gps" or self.is_off:
            return t, value
        yaw = extra["yaw"]
        dx, dy = self.values["dx"], self.values["dy"]
        out = value.copy()
        out[:, 0] += dx * np.cos(yaw) - dy * np.sin(yaw)
        out[:, 1] += dx * np.sin(yaw) + dy * np.cos(yaw)
        return t, out


class ImuHeadingBias(Effect):
    name = "imu_heading_bias"
    kind = "measurement"
    fit_frame = "world"  # a rotation of the whole run: no segment shows it
    meaning = ("the IMU's absolute heading is offset by a constant bias (magnetometer, mounting); since the "
               "simulation takes its initial heading from the IMU, the simulated path comes out rotated")
    metric = "E_p"
    changes = ("measurement", "start")
    params = (Param("bias_deg", "deg", -15.0, 15.0, 0.0, "heading bias"),)

    def shapes_run(self, terrain) -> bool:
        """On flat ground (the same in every direction) the run started at the biased heading is the true one
        rotated by the bias, so the model rotates its path back (:meth:`measure`) and needs no simulation of its
        own; on any other ground (a grade along x, strips, a 2-D world) the robot meets the ground at another
        angle, so the simulation must start at the true heading (:meth:`start_yaw`)."""
        return self.values["bias_deg"] != 0.0 and terrain != "flat"

    def start_yaw(self, yaw0: float) -> float:
        return yaw0 - math.radians(self.values["bias_deg"])

    def measure(self, kind, t, value, extra):
        b = math.radians(self.values["bias_deg"])
        if b == 0.0:
            return t, value
        if extra.get("role", "model") == "field":  # the sensor reads the true heading plus the bias
            return (t, value + b) if kind == "yaw" else (t, value)
        # the model started at the IMU's (biased) heading: its true path is the simulated one rotated by -b
        # about the start; its IMU prediction (true + b) is the simulated heading itself.  (A run simulated
        # from the true heading, where the ground needs it, comes rotated by +b into this frame: simulate_bag.)
        if kind == "gps":
            return t, rotate_xy(value, -b)
        return t, value


CATALOG: dict[str, type[Effect]] = {c.name: c for c in (
    TrackSlip, SkidResistance, TrackRadiusAsymmetry, RollingResistance, CogOffset, TerrainSlope,
    SuspensionMismatch, SoilShear, SoilSinkage, GpsLatency, GpsAntennaOffset, ImuHeadingBias)}


def catalog() -> dict[str, type[Effect]]:
    """The built-in effects plus those of the ``polibot_sim.effects`` entry-point group."""
    from importlib.metadata import entry_points
    out = dict(CATALOG)
    for ep in entry_points(group="polibot_sim.effects"):
        try:
            cls = ep.load()
        except (ImportError, AttributeError, SyntaxError) as exc:  # not installed, moved or unparsable: skip it
            import warnings
            warnings.warn(f"effect plug-in '{ep.name}' failed to load: {exc}")
            continue
        if isinstance(cls, type) and issubclass(cls, Effect) and cls.name:
            out.setdefault(cls.name, cls)
    return out


def make_effect(name: str, **values) -> Effect:
    cat = catalog()
    if name not in cat:
        raise UserError(f"unknown effect '{name}'; expected one of {', '.join(cat)}")
    return cat[name](**values)


def effect_from_dict(d: dict) -> Effect:
    return make_effect(d["name"], **d.get("params", {}))


def simulated_effects(effects, terrain, terrain_params: dict | None = None) -> list[Effect]:
    """The effects a simulation of *effects* on *terrain* runs with: the physical ones, in their order, then each
    measurement effect that shapes the run on the terrain as the physical ones leave it (:meth:`Effect.shapes_run`:
    a heading bias where a grade makes the ground differ by direction)."""
    phys = [e for e in effects if e.kind == "physical"]
    t, p = terrain, dict(terrain_params or {})
    if isinstance(t, str):
        for e in phys:
            t, p = e.modify_terrain(t, p)
    return phys + [e for e in effects if e.kind != "physical" and e.shapes_run(t)]


def changes_run(effects, base, terrain, terrain_params: dict | None = None) -> bool:
    """Whether *effects*, added to the model's *base* effects, change the simulated run on *terrain* (a physical
    effect not at off, or a measurement effect that shapes the run there), so it must be simulated again."""
    return any(e in effects and not e.is_off
               for e in simulated_effects(list(base) + list(effects), terrain, terrain_params))


def apply_measurement(effects, kind: str, t: np.ndarray, value: np.ndarray, extra: dict | None = None):
    """Apply every measurement effect to a measured stream ('gps': (N,2+) ENU, 'yaw': (N,) rad).  An effect of the
    whole run's frame (fit_frame 'world': the heading bias's rotation of the model's path about its start) comes
    last, so that one on the hull (an antenna's lever arm, taken with the simulated heading) is applied in the
    frame the simulation ran in, whatever the order the effects are listed in."""
    for e in sorted(effects, key=lambda e: getattr(e, "fit_frame", "segment") == "world"):
        if e.kind == "measurement":
            t, value = e.measure(kind, t, value, extra or {})
    return t, value
