"""Virtual static tests of paper Section 3.1: the suspension-and-ground-reaction method on the model.

The suspension is locked ("after locking the suspension to avoid internal
configuration variations").  The robot rests on flat scale plates; each
plate's reading is the vertical contact force on it.  A plate touches only
the belt pad under one road wheel; the pad is hinged at the wheel's axle, so
its reaction passes through the wheel centre, as a real wheel's does.

* x_G, Eq. (6): level robot, front plate under the first road wheel, rear
  plate under the last: x_G = x_R + l F_F / (F_F + F_R), l = x_F - x_R
  (the paper's b' - F_F l / W with its x measured backwards from b').
* y_G, Eq. (7): two long plates, one under each track:
  y_G = (F_left / (F_left + F_right) - 1/2) t   (y to the left, REP-103).
* z_G, Eq. (8): front plate raised so the belt is at an angle alpha (read
  from the hull's inclinometer); the rear plate is the scale.  With the
  vertical reactions through the wheel centres P_F, P_R (body frame, x, z):
  (x_F - x_G) cos a - (z_F - z_G) sin a = F_R [(x_F - x_R) cos a - (z_F - z_R) sin a] / W,
  solved for z_G (Eq. (8) with R_F, h_O, a, l_1 written in these coordinates).

Wheel centres come from the model's geometry (what a tape measure gives on
the real robot); the forces come only from the simulated contacts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ..common import G
from ..config import RobotConfig, load_config
from ..model import templates as T
from ..model.builder import build_model
from ..terrain.terrains import Terrain, _ground


@dataclass
class StaticResult:
    mass_model: float
    mass_scale: float
    x_G: float
    y_G: float
    z_G: float
    alpha_deg: float
    inertia: np.ndarray  # 3x3 about the CoG, base_link axes
    cog_model: np.ndarray
    readings: dict

    def as_json(self) -> dict:
        return {"mass_kg": self.mass_model, "mass_scale_kg": self.mass_scale,
                "cog_mm": {"x_G": self.x_G * 1e3, "y_G": self.y_G * 1e3, "z_G": self.z_G * 1e3},
                "alpha_deg": self.alpha_deg,
                "inertia_kg_m2": {"Ixx": float(self.inertia[0, 0]), "Iyy": float(self.inertia[1, 1]),
                                  "Izz": float(self.inertia[2, 2]), "Ixy": float(self.inertia[0, 1]),
                                  "Ixz": float(self.inertia[0, 2]), "Iyz": float(self.inertia[1, 2])},
                "scale_readings_N": self.readings}


def _plates(cfg, plates: list[tuple[str, float, float, float, float, float]]) -> Terrain:
    """plates: (name, x0, x1, y_centre, half_width_y, top_z) in world coordinates."""
    g = _ground(cfg["contact.mu_static"], "0.7 0.7 0.75 1")
    geoms = []
    for name, x0, x1, yc, hw, top in plates:
        geoms.append(f'<geom name="{name}" type="box" size="{(x1 - x0) / 2:.5f} {hw:.5f} 0.02" '
                     f'pos="{(x0 + x1) / 2:.5f} {yc:.5f} {top - 0.02:.5f}" {g}/>')
    return Terrain("static", "scale plates", geoms="".join(geoms))


def _settle_and_read(cfg, terrain: Terrain, plate_names: list[str], pitch: float = 0.0, z_lift: float = 0.0,
                     duration: float = 2.0) -> tuple[dict, float]:
    m, info = build_model(cfg, terrain, "locked", start=(0.0, 0.0, z_lift))
    d = mujoco.MjData(m)
    q = info.initial_qpos.copy()
    if pitch:
        qp = np.array([math.cos(-pitch / 2), 0.0, math.sin(-pitch / 2), 0.0])
        q[3:7] = qp
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d, nstep=int(duration / m.opt.timestep))
    ids = {n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in plate_names}
    forces = {n: 0.0 for n in plate_names}
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        for n, gid in ids.items():
            if gid in (c.geom[0], c.geom[1]):
                mujoco.mj_contactForce(m, d, i, f6)
                fw = c.frame.reshape(3, 3).T @ f6[:3]
                forces[n] += abs(fw[2])
    w, x, y, z = d.qpos[3:7]
    pitch_meas = -math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))  # nose-up positive
    return forces, pitch_meas


def composite_inertia(m: mujoco.MjModel, d: mujoco.MjData) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, CoG (base_link frame) and inertia tensor about the CoG (base_link axes) of the whole robot."""
    hull = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hull")
    R = d.xmat[hull].reshape(3, 3)
    p0 = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "base_link")]
    bodies = [b for b in range(1, m.nbody)]
    M = sum(m.body_mass[b] for b in bodies)
    com_w = sum(m.body_mass[b] * d.xipos[b] for b in bodies) / M
    I = np.zeros((3, 3))
    for b in bodies:
        Rb = d.ximat[b].reshape(3, 3)
        Ib = Rb @ np.diag(m.body_inertia[b]) @ Rb.T
        r = d.xipos[b] - com_w
        I += Ib + m.body_mass[b] * (r @ r * np.eye(3) - np.outer(r, r))
    return float(M), R.T @ (com_w - p0), R.T @ I @ R


def run_static_tests(cfg: RobotConfig | None = None, alpha_deg: float = 15.0) -> StaticResult:
    cfg = cfg if cfg is not None else load_config()
    if "track_ground.model" in cfg and cfg["track_ground.model"] != 0:
        # the plates hold the robot by contact friction (the belt's shear law lives in the Twin, which these
        # bare MuJoCo settles do not run); mass, CoG and inertia do not depend on the track-ground law
        cfg = cfg.copy()
        cfg.set("track_ground.model", 0, source="static tests: MuJoCo contact friction on the plates")
    units = T.unit_layout(cfg)
    g = cfg["geometry.track_gauge"]
    # locked pose: wheel centres in base_link, from the model's geometry
    m0, info0 = build_model(cfg, "flat", "locked", start=(0.0, 0.0, None))
    d0 = mujoco.MjData(m0)
    d0.qpos[:] = info0.initial_qpos
    mujoco.mj_forward(m0, d0)
    hull = info0.hull_body
    R0 = d0.xmat[hull].reshape(3, 3)
    p_base = d0.site_xpos[mujoco.mj_name2id(m0, mujoco.mjtObj.mjOBJ_SITE, "base_link")]

    def centre(body: str) -> np.ndarray:
        bid = mujoco.mj_name2id(m0, mujoco.mjtObj.mjOBJ_BODY, body)
        return R0.T @ (d0.xpos[bid] - p_base)

    PF = centre("left_front_pad0")  # first road wheel axle
    PR = centre("left_rear_pad0")   # last road wheel axle
    xF, zF, xR, zR = PF[0], PF[2], PR[0], PR[2]
    l = xF - xR
    mass_model, cog_model, inertia = composite_inertia(m0, d0)

    # world x of base_link is 0 at the start, hull level: wheel centres at world xF, xR
    span_f = units["front"].pads[0]
    span_r = units["rear"].pads[0]
    plate_front = (xF - (span_f[1] - span_f[0]) - 0.01 + 0.0, xF + 0.06)
    plate_rear = (xR - 0.06, xR + (span_r[1] - span_r[0]) + 0.01)
    hw = 0.12
    # --- x_G: level, front and rear plates
    ter = _plates(cfg, [(f"front_{s}", *plate_front, T.side_y(cfg, s), hw, 0.0) for s in T.SIDES]
                  + [(f"rear_{s}", *plate_rear, T.side_y(cfg, s), hw, 0.0) for s in T.SIDES])
    names = [f"{p}_{s}" for p in ("front", "rear") for s in T.SIDES]
    f, _ = _settle_and_read(cfg, ter, names)
    FF = f["front_left"] + f["front_right"]
    FR = f["rear_left"] + f["rear_right"]
    W = FF + FR
    x_G = xR + l * FF / W
    # --- y_G: plates under each track
    ter = _plates(cfg, [(f"track_{s}", -1.0, 1.0, T.side_y(cfg, s), 0.08, 0.0) for s in T.SIDES])
    f2, _ = _settle_and_read(cfg, ter, ["track_left", "track_right"])
    Fl, Fr = f2["track_left"], f2["track_right"]
    y_G = (Fl / (Fl + Fr) - 0.5) * g
    # --- z_G: front raised; the robot starts pitched nose-up by alpha about base_link with its
    # rear pad on the rear plate (top z = 0) and the front plate raised to meet the front pad
    a = math.radians(alpha_deg)
    r_shoe = cfg["geometry.road_wheel_radius"] + cfg["track.belt_thickness"]
    h = r_shoe - xR * math.sin(a) - zR * math.cos(a)
    XF, XR = xF * math.cos(a) - zF * math.sin(a), xR * math.cos(a) - zR * math.sin(a)
    top_f = h + xF * math.sin(a) + zF * math.cos(a) - r_shoe
    pf = (XF - (span_f[1] - span_f[0]) - 0.01, XF + 0.06)
    pr = (XR - 0.06, XR + (span_r[1] - span_r[0]) + 0.01)
    ter = _plates(cfg, [(f"front_{s}", *pf, T.side_y(cfg, s), hw, top_f) for s in T.SIDES]
                  + [(f"rear_{s}", *pr, T.side_y(cfg, s), hw, 0.0) for s in T.SIDES])
    f3, a_meas = _settle_and_read(cfg, ter, names, pitch=a, z_lift=h - _settled_height(cfg) + 0.001)
    FR3 = f3["rear_left"] + f3["rear_right"]
    W3 = FR3 + f3["front_left"] + f3["front_right"]
    ca, sa = math.cos(a_meas), math.sin(a_meas)
    if W3 < 0.5 * W or sa < math.sin(math.radians(2.0)):
        from ..errors import UserError
        raise UserError(f"tilt test failed: the robot did not rest on both plates at alpha = {alpha_deg} deg "
                        f"(plates carry {W3:.0f} N of {W:.0f} N, measured alpha {math.degrees(a_meas):.1f} deg)")
    z_G = zF - ((xF - x_G) * ca - FR3 * ((xF - xR) * ca - (zF - zR) * sa) / W3) / sa
    readings = {"level": {"F_F": FF, "F_R": FR}, "lateral": {"F_left": Fl, "F_right": Fr},
                "tilted": {"F_R": FR3, "W": W3}}
    return StaticResult(mass_model, W / G, x_G, y_G, z_G, math.degrees(a_meas), inertia, cog_model, readings)


def _settled_height(cfg) -> float:
    from ..model.builder import static_setup
    return float(static_setup(cfg)["hull_z"])
