"""Assemble the POLIBOT MJCF from the config's subsystem templates and a terrain.

``build_model(cfg, terrain, suspension)`` returns the compiled model and a
:class:`ModelInfo` with the ids the physics core needs.  Before the first
model of a config is built, a static analysis on flat ground (paper 4: "a
static analysis to evaluate the tensioner setup length that achieves an
initial track tension of 150 N") finds the tensioner reference length and
the settled pose; the locked suspension bakes that pose into rigid bodies
("the road wheels are fixed with respect to the chassis", paper 4).
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..errors import ConfigError
from ..terrain import Terrain, make_terrain
from . import templates as T
from ..physics.track import track_model
from .contact import map_contact

SUSPENSION_STATES = ("locked", "unlocked")
BELT_GEOMS = ("front_pad0", "front_pad1", "middle_front_pad0", "middle_rear_pad0", "rear_pad0", "front_run", "rear_run")
ROBOT_GEOM = 'contype="2" conaffinity="1"'


def _f(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in np.atleast_1d(v))


@dataclass
class ModelInfo:
    suspension: str
    terrain: Terrain
    hull_body: int
    sprocket_joints: dict[str, int]
    sprocket_dofs: dict[str, int]
    motor_actuators: dict[str, int]
    servo_actuators: dict[str, int]
    belt_geoms: dict[str, list[int]]  # per side: every geom that carries the belt surface
    belt_axes_sign: dict[int, float]  # geom id -> sign of surfacevel z for forward belt motion
    suspension_joints: list[str]
    belt_tendons: dict[str, int]
    shock_tendons: dict[str, int]
    sites: dict[str, int]
    sensors: dict[str, tuple[int, int]]  # name -> (adr, dim)
    contact_mapping: dict
    belt_stiffness: float
    tensioner_ref: dict[str, float]
    initial_qpos: np.ndarray = field(default=None)
    robot_geoms: set = field(default_factory=set)


def _sensor_table(m: mujoco.MjModel) -> dict[str, tuple[int, int]]:
    return {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, i): (int(m.sensor_adr[i]), int(m.sensor_dim[i]))
            for i in range(m.nsensor)}


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])  # acts on [x, z]; positive a lifts a point ahead of the pivot


def _quat_y(a: float) -> str:
    # rotation about +y by -a (so positive a lifts the front, matching _rot_y on [x, z])
    return _f([math.cos(-a / 2), 0.0, math.sin(-a / 2), 0.0])


def build_xml(cfg, terrain: Terrain, suspension: str = "unlocked", tensioner_ref: dict | None = None,
              locked_pose: dict | None = None, start=(None, 0.0, None), pad_ref: dict | None = None) -> str:
    """The MJCF text.  *locked_pose* maps '<side>_<unit>' to (angle, slide) for the locked build; *pad_ref*
    maps each pad joint to its settled angle (the rest angle of its rocking spring; None: no spring, as in
    the static analysis, where the pads settle flat on the ground)."""
    if suspension not in SUSPENSION_STATES:
        raise ConfigError(f"suspension '{suspension}' is unknown; expected one of {', '.join(SUSPENSION_STATES)}")
    locked = suspension == "locked"
    dt = cfg["simulation.timestep"]
    cm = map_contact(cfg, dt)
    shear = track_model(cfg) == "janosi"
    tc, dr = cm.solref()
    solimp = _f(cm.solimp)
    mu = cfg["contact.mu_static"]
    r_w = cfg["geometry.road_wheel_radius"]
    t_b = cfg["track.belt_thickness"]
    r_shoe = r_w + t_b
    r_s = cfg["geometry.sprocket_pitch_radius"]
    units = T.unit_layout(cfg)
    hull = T.hull_inertial(cfg)
    pm = "inertia.part_masses."
    k_shock = cfg["suspension.shock_stiffness"]
    c_shock = cfg["suspension.shock_damping"]
    arm_lo, arm_hi = cfg["suspension.arm_range"]
    jd = cfg["suspension.joint_damping"]
    tensioner_ref = tensioner_ref or {}
    locked_pose = locked_pose or {}

    x0 = terrain.start_x if start[0] is None else start[0]
    z0 = terrain.start_z + cfg["geometry.ground_depth"] + 0.002 if start[2] is None else start[2]
    yaw = start[1] or 0.0
    shoe_cls = (f'{ROBOT_GEOM} condim="3" friction="{mu} 0.005 0.0001" solref="{tc:.6g} {dr:.6g}" '
                f'solimp="{solimp}" priority="1"')
    # the belt geoms: with the shear law (polibot_sim.physics.track) MuJoCo gives their normal force only
    belt_cls = shoe_cls.replace('condim="3"', 'condim="1"') if shear else shoe_cls
    vis = 'contype="0" conaffinity="0" group="1" mass="0"'

    body: list[str] = []
    tendons: list[str] = []
    sites_hull: list[str] = []
    b = body.append

    b(f'<body name="hull" pos="{_f([x0, 0, z0])}" quat="{_f([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])}">')
    b('<freejoint name="root"/>')
    I = hull.inertia
    b(f'<inertial pos="{_f(hull.com)}" mass="{hull.mass:.6g}" '
      f'fullinertia="{_f([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>')
    fx, fy = cfg["geometry.footprint"]
    bx0, bx1, bz, bhw = cfg["geometry.hull_belly"]
    b(f'<geom name="hull_visual" type="box" size="{(bx1 - bx0) / 2:.4f} {bhw:.4f} 0.09" '
      f'pos="{(bx1 + bx0) / 2:.4f} 0 {bz + 0.09:.4f}" rgba="0.75 0.55 0.2 1" {vis}/>')
    b(f'<geom name="belly" type="box" size="{(bx1 - bx0) / 2:.4f} {bhw:.4f} 0.01" '
      f'pos="{(bx1 + bx0) / 2:.4f} 0 {bz + 0.01:.4f}" '
      f'{shoe_cls} rgba="0.3 0.3 0.3 1"/>')
    for name, pos in (("base_link", [0, 0, 0]), ("imu_link", cfg["sensors.imu_position"]),
                      ("gps_link", cfg["sensors.gps_position"]), ("gps_aux_link", cfg["sensors.gps_aux_position"]),
                      ("cog", cfg["inertia.cog"])):
        b(f'<site name="{name}" pos="{_f(pos)}" size="0.01"/>')

    belt_paths: dict[str, list[str]] = {}
    for side in T.SIDES:
        y = T.side_y(cfg, side)
        s = side
        arm = T.sprocket_armature(cfg)
        ms = cfg[pm + "sprocket"]
        ic = T.cyl_inertia_y(ms, r_s, 0.05)
        b(f'<body name="{s}_sprocket" pos="0 {y:.6g} 0">')
        b(f'<joint name="{s}_sprocket_joint" type="hinge" axis="0 1 0" armature="{arm:.6g}" damping="0.01"/>')
        b(f'<inertial pos="0 0 0" mass="{ms:.6g}" diaginertia="{_f(ic)}"/>')
        b(f'<geom type="cylinder" size="{r_s:.4f} 0.03" zaxis="0 1 0" rgba="0.2 0.2 0.2 1" {vis}/>')
        b(f'<geom type="box" size="0.01 0.031 {r_s * 0.9:.4f}" rgba="0.9 0.9 0.9 1" {vis}/>')
        b('</body>')

        # inclined belt runs on the hull (front: sprocket -> first wheel; rear: last wheel -> sprocket)
        wf = units["front"].wheels[0]
        wr = units["rear"].wheels[0]
        for run, a_pt, b_pt in (("front_run", np.array([0.0, 0.0]), wf), ("rear_run", wr, np.array([0.0, 0.0]))):
            d = b_pt - a_pt
            n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
            if n[1] < 0:
                n = -n
            ra = r_s if not a_pt.any() else r_w
            rb = r_s if not b_pt.any() else r_w
            p0 = a_pt + n * (ra + t_b / 2)
            p1 = b_pt + n * (rb + t_b / 2)
            b(f'<geom name="{s}_{run}" type="capsule" size="{t_b:.4f}" '
              f'fromto="{p0[0]:.5f} {y:.5f} {p0[1]:.5f} {p1[0]:.5f} {y:.5f} {p1[1]:.5f}" {belt_cls} '
              f'rgba="0.1 0.1 0.1 1"/>')
        pts = {"s0": np.array([r_s * 0.8, 0.0 - r_s * 0.6]), "s1": np.array([-r_s * 0.8, -r_s * 0.6])}
        sites_hull.append(f'<site name="{s}_belt_s0" pos="{pts["s0"][0]:.5f} {y:.5f} {pts["s0"][1]:.5f}" '
                          f'size="0.005"/>')
        sites_hull.append(f'<site name="{s}_belt_s1" pos="{pts["s1"][0]:.5f} {y:.5f} {pts["s1"][1]:.5f}" '
                          f'size="0.005"/>')
        path = [f"{s}_belt_s0"]

        for key in ("front", "middle_front", "middle_rear", "rear"):
            u = units[key]
            uname = f"{s}_{key}"
            ang, slide = locked_pose.get(uname, (0.0, 0.0))
            piv = u.pivot
            b(f'<body name="{uname}_arm" pos="{piv[0]:.6g} {y:.6g} {piv[1]:.6g}" '
              f'quat="{_quat_y(ang) if locked else "1 0 0 0"}">')
            if not locked:
                b(f'<joint name="{uname}_arm_joint" type="hinge" axis="0 -1 0" range="{arm_lo:.4f} {arm_hi:.4f}" '
                  f'damping="{jd:.6g}"/>')

            def rel(p):  # base_link [x, z] -> arm body frame [x, y, z]
                q = np.asarray(p) - piv
                return np.array([q[0], 0.0, q[1]])

            if key == "front":
                ma = cfg[pm + "front_arm"]
                base = (u.wheels[0] + u.wheels[1]) / 2
                c = (piv + base) / 2
                b(f'<inertial pos="{_f(rel(c))}" mass="{ma:.6g}" '
                  f'diaginertia="{_f(T.box_inertia(ma, 0.2, 0.04, 0.04))}"/>')
                b(f'<geom type="capsule" size="0.015" fromto="0 0 0 {_f(rel(base))}" rgba="0.5 0.5 0.55 1" {vis}/>')
                b(f'<site name="{uname}_shock_arm" pos="{_f(rel(cfg["suspension.front.shock_arm"]))}" size="0.008"/>')
                axis = base - piv
                axis = axis / np.linalg.norm(axis)
                sl = slide if locked else 0.0
                bp = rel(base) + np.array([axis[0], 0, axis[1]]) * sl
                b(f'<body name="{uname}_slider" pos="{_f(bp)}">')
                if not locked:
                    k_t = cfg["track.tensioner_stiffness"]
                    ref = tensioner_ref.get(s, 0.0)
                    b(f'<joint name="{uname}_tensioner_joint" type="slide" axis="{axis[0]:.6f} 0 {axis[1]:.6f}" '
                      f'range="-0.04 0.04" stiffness="{k_t:.6g}" springref="{ref:.6g}" damping="50"/>')
                msl = cfg[pm + "front_slider"] + 2 * cfg[pm + "road_wheel"]  # wheels lumped on the slider
                b(f'<inertial pos="0 0 0" mass="{msl:.6g}" diaginertia="{_f(T.box_inertia(msl, 0.25, 0.06, 0.1))}"/>')

                def rel2(p):
                    q = np.asarray(p) - base
                    return np.array([q[0], 0.0, q[1]])
                for wc in u.wheels:
                    b(f'<geom type="cylinder" size="{r_w:.4f} {cfg["geometry.road_wheel_width"] / 2:.4f}" '
                      f'zaxis="0 1 0" '
                      f'pos="{_f(rel2(wc))}" rgba="0.15 0.15 0.15 1" {vis}/>')
                for i, wc in enumerate(u.wheels):
                    b(_pad(cfg, f"{uname}_pad{i}", rel2(wc), wc[0], u.pads[i], belt_cls, r_shoe, pad_ref))
                w0, w1 = u.wheels
                d = w0 - np.array([0.0, 0.0])
                n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
                if n[1] < 0:
                    n = -n
                b(f'<site name="{s}_belt_f0" pos="{_f(rel2(w0 + n * r_w))}" size="0.005"/>')
                b(f'<site name="{s}_belt_f1" pos="{_f(rel2(w0 + np.array([0, -r_w])))}" size="0.005"/>')
                b(f'<site name="{s}_belt_f2" pos="{_f(rel2(w1 + np.array([0, -r_w])))}" size="0.005"/>')
                path += [f"{s}_belt_f0", f"{s}_belt_f1", f"{s}_belt_f2"]
                b('</body>')
            else:
                mkey = "rear_arm" if key == "rear" else "middle_arm"
                ma = cfg[pm + mkey] + cfg[pm + "road_wheel"]
                wc = u.wheels[0]
                c = (cfg[pm + mkey] * (piv + wc) / 2 + cfg[pm + "road_wheel"] * wc) / ma
                b(f'<inertial pos="{_f(rel(c))}" mass="{ma:.6g}" '
                  f'diaginertia="{_f(T.box_inertia(ma, 0.2, 0.06, 0.08))}"/>')
                b(f'<geom type="capsule" size="0.015" fromto="0 0 0 {_f(rel(wc))}" rgba="0.5 0.5 0.55 1" {vis}/>')
                b(f'<geom type="cylinder" size="{r_w:.4f} {cfg["geometry.road_wheel_width"] / 2:.4f}" zaxis="0 1 0" '
                  f'pos="{_f(rel(wc))}" rgba="0.15 0.15 0.15 1" {vis}/>')
                b(_pad(cfg, f"{uname}_pad0", rel(wc), wc[0], u.pads[0], belt_cls, r_shoe, pad_ref))
                if key == "rear":
                    b(f'<site name="{uname}_shock_arm" pos="{_f(rel(cfg["suspension.rear.shock_arm"]))}" '
                      f'size="0.008"/>')
                    b(f'<site name="{s}_belt_r0" pos="{_f(rel(wc + np.array([0, -r_w])))}" size="0.005"/>')
                    d = wc
                    n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
                    if n[1] < 0:
                        n = -n
                    b(f'<site name="{s}_belt_r1" pos="{_f(rel(wc + n * r_w))}" size="0.005"/>')
                    path += [f"{s}_belt_r0", f"{s}_belt_r1"]
                else:
                    lever = cfg["suspension.middle.lever"]
                    b(f'<site name="{uname}_lever" pos="0 0 {lever:.6g}" size="0.008"/>')
                    b(f'<site name="{s}_belt_{key}" pos="{_f(rel(wc + np.array([0, -r_w])))}" size="0.005"/>')
                    path.append(f"{s}_belt_{key}")
            b('</body>')
        path.append(f"{s}_belt_s1")
        belt_paths[s] = path
        for key in ("front", "rear"):
            hp = cfg[f"suspension.{key}.shock_hull"]
            sites_hull.append(f'<site name="{s}_{key}_shock_hull" pos="{hp[0]:.5f} {y:.5f} {hp[1]:.5f}" size="0.008"/>')

    body.extend(sites_hull)
    b('</body>')

    # spring-damper elements and the belt (unlocked only: locked bodies cannot move)
    if not locked:
        for side in T.SIDES:
            y = T.side_y(cfg, side)
            for key, a, c_ in (("front", f"{side}_front_shock_hull", f"{side}_front_shock_arm"),
                               ("middle", f"{side}_middle_front_lever", f"{side}_middle_rear_lever"),
                               ("rear", f"{side}_rear_shock_hull", f"{side}_rear_shock_arm")):
                pre = cfg[f"suspension.{key}.preload"]
                L_d = _design_length(cfg, units, key)
                L_top = L_d + cfg[f"suspension.{key}.static_compression"]
                L0 = L_top + pre / k_shock
                tendons.append(f'<spatial name="{side}_{key}_shock" stiffness="{k_shock:.6g}" damping="{c_shock:.6g}" '
                               f'springlength="{L0:.6g}" range="0.005 {L_top:.6g}" limited="true" width="0.006" '
                               f'rgba="0.9 0.2 0.2 1"><site site="{a}"/><site site="{c_}"/></spatial>')
            kb = T.belt_stiffness(cfg, _belt_length_estimate(cfg, units))
            L_b = _polyline_design(cfg, units, belt_paths[side])
            L0b = L_b - cfg["track.initial_tension"] / kb
            sites = "".join(f'<site site="{n}"/>' for n in belt_paths[side])
            tendons.append(f'<spatial name="{side}_belt" stiffness="{kb:.6g}" '
                           f'damping="{cfg["track.damping_ratio"] * kb:.6g}" springlength="{L0b:.6g}" width="0.003" '
                           f'rgba="0.1 0.1 0.1 1">{sites}</spatial>')

    g = cfg
    kt, ke, R = g["drive.motor_torque_constant"], g["drive.motor_back_emf"], g["drive.motor_resistance"]
    G_, eta = g["drive.gear_ratio"], g["drive.efficiency"]
    vmax = g["drive.battery_voltage"] * 1.05
    gain = eta * G_ * kt / R
    bias_v = -eta * G_ * G_ * kt * ke / R
    act = []
    for side in T.SIDES:
        act.append(f'<general name="{side}_motor" joint="{side}_sprocket_joint" ctrlrange="{-vmax:.4f} {vmax:.4f}" '
                   f'gainprm="{gain:.6g}" biastype="affine" biasprm="0 0 {bias_v:.6g}"/>')
        act.append(f'<velocity name="{side}_servo" joint="{side}_sprocket_joint" '
                   f'kv="{g["drive.speed_servo_gain"]:.6g}" '
                   f'ctrlrange="-100 100"/>')
    sens = ['<accelerometer name="imu_acc" site="imu_link"/>', '<gyro name="imu_gyro" site="imu_link"/>',
            '<framequat name="imu_quat" objtype="site" objname="imu_link"/>',
            '<framepos name="gps_pos" objtype="site" objname="gps_link"/>',
            '<framepos name="gps_aux_pos" objtype="site" objname="gps_aux_link"/>',
            '<framepos name="base_pos" objtype="site" objname="base_link"/>',
            '<framequat name="base_quat" objtype="site" objname="base_link"/>',
            '<framelinvel name="base_linvel" objtype="site" objname="base_link"/>',
            '<frameangvel name="base_angvel" objtype="site" objname="base_link"/>',
            '<framepos name="cog_pos" objtype="site" objname="cog"/>',
            '<framelinvel name="cog_linvel" objtype="site" objname="cog"/>',
            '<framelinacc name="cog_linacc" objtype="site" objname="cog"/>',
            '<frameangacc name="cog_angacc" objtype="site" objname="cog"/>']
    for side in T.SIDES:
        sens += [f'<jointpos name="{side}_sprocket_pos" joint="{side}_sprocket_joint"/>',
                 f'<jointvel name="{side}_sprocket_vel" joint="{side}_sprocket_joint"/>',
                 f'<actuatorfrc name="{side}_motor_frc" actuator="{side}_motor"/>',
                 f'<actuatorfrc name="{side}_servo_frc" actuator="{side}_servo"/>']

    grav = "0 0 -9.81"
    xml = f"""<mujoco model="polibot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{dt:.6g}" integrator="implicitfast" cone="pyramidal" jacobian="sparse" \
iterations="{int(g['simulation.solver_iterations'])}" gravity="{grav}">
    <!-- sparse Jacobian and no island discovery: the same solution (one island), 14 % less time per step -->
    <flag energy="disable" island="disable"/>
  </option>
  <size memory="20M"/>
  <visual><global offwidth="1280" offheight="720"/></visual>
  <asset>{terrain.assets}</asset>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    {terrain.geoms}
    {''.join(body)}
  </worldbody>
  <tendon>{''.join(tendons)}</tendon>
  <actuator>{''.join(act)}</actuator>
  <sensor>{''.join(sens)}</sensor>
</mujoco>"""
    return xml


PAD_RANGE = 0.5  # rad, pad pitch travel relative to its arm (assumed: belt wrap limit)


def _pad(cfg, name: str, pos: np.ndarray, xw: float, span: tuple, shoe_cls: str, r_shoe: float,
         pad_ref: dict | None = None) -> str:
    """A belt pad hinged at a road-wheel axle: capsule along x from span[0] to span[1] (base_link x)."""
    mp = T.pad_mass(cfg)
    a, c = span[0] - xw, span[1] - xw
    ip = T.box_inertia(mp, c - a, 0.12, 0.02)
    # with the shear law no contact friction holds a pad's rocking about its axle; the belt's tension does, by
    # keeping the belt straight between the wheels: a restoring moment of about T0 x the pad's length per rad
    spring = pad_ref is not None and 'condim="1"' in shoe_cls
    k = cfg["track.initial_tension"] * (c - a) * cfg["track_ground.pad_tension_lever"] if spring else 0.0
    ref = pad_ref.get(f"{name}_joint", 0.0) if spring else 0.0
    return (f'<body name="{name}" pos="{_f(pos)}">'
            f'<joint name="{name}_joint" type="hinge" axis="0 1 0" range="{-PAD_RANGE} {PAD_RANGE}" damping="0.3" '
            f'armature="0.002" stiffness="{k:.6g}" springref="{ref:.6g}"/>'
            f'<inertial pos="{(a + c) / 2:.5f} 0 0" mass="{mp:.6g}" diaginertia="{_f(ip)}"/>'
            f'<geom name="{name}" type="capsule" size="{r_shoe:.5f}" fromto="{a:.5f} 0 0 {c:.5f} 0 0" {shoe_cls} '
            f'rgba="0.05 0.05 0.05 0.7"/></body>')


def _design_length(cfg, units, key: str) -> float:
    if key == "middle":
        lever = cfg["suspension.middle.lever"]
        a = units["middle_front"].pivot + np.array([0.0, lever])
        c = units["middle_rear"].pivot + np.array([0.0, lever])
        return float(np.linalg.norm(a - c))
    return float(np.linalg.norm(np.array(cfg[f"suspension.{key}.shock_hull"])
                                - np.array(cfg[f"suspension.{key}.shock_arm"])))


def _belt_length_estimate(cfg, units) -> float:
    """Belt loop length for the stiffness E A / L: perimeter of the wheel/sprocket polygon plus wrap."""
    pts = [np.array([0.0, 0.0]), units["front"].wheels[0], units["rear"].wheels[0]]
    per = sum(np.linalg.norm(pts[i] - pts[(i + 1) % 3]) for i in range(3))
    return float(per + 2 * math.pi * cfg["geometry.road_wheel_radius"])


def _polyline_design(cfg, units, path: list[str]) -> float:
    r_w = cfg["geometry.road_wheel_radius"]
    r_s = cfg["geometry.sprocket_pitch_radius"]
    w0, w1 = units["front"].wheels
    wr = units["rear"].wheels[0]
    n_f = np.array([-(w0[1]), w0[0]]) / np.linalg.norm(w0)
    n_f = n_f if n_f[1] > 0 else -n_f
    n_r = np.array([-(wr[1]), wr[0]]) / np.linalg.norm(wr)
    n_r = n_r if n_r[1] > 0 else -n_r
    down = np.array([0.0, -r_w])
    pts = {"s0": np.array([r_s * 0.8, -r_s * 0.6]), "s1": np.array([-r_s * 0.8, -r_s * 0.6]),
           "f0": w0 + n_f * r_w, "f1": w0 + down, "f2": w1 + down,
           "middle_front": units["middle_front"].wheels[0] + down, "middle_rear": units["middle_rear"].wheels[0] + down,
           "r0": wr + down, "r1": wr + n_r * r_w}
    seq = [pts[name.split("_belt_")[1]] for name in path]
    return float(sum(np.linalg.norm(a - c) for a, c in zip(seq, seq[1:])))


def _compile(xml: str) -> mujoco.MjModel:
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise ConfigError(f"the robot model does not compile with this config: {str(exc).splitlines()[0]}") from None


# the shear law's parameters act in the Twin only, not in the static analysis (bare MuJoCo settling): a fit of
# K or of the lateral mu reuses one analysis
_NOT_STATIC = ("shear_modulus_K", "shear_damping_ratio", "shear_limit", "sample_spacing", "lateral_mu_factor",
               "unload_relaxation", "unload_load", "pad_tension_lever")


def _cfg_key(cfg) -> str:
    # json, not yaml: the same canonical text for this purpose, 20x faster (the key is made per Twin)
    doc = cfg.to_yaml_dict()
    tg = doc.get("track_ground")
    if tg is not None:
        doc["track_ground"] = {k: v for k, v in tg.items() if k not in _NOT_STATIC}
    return hashlib.sha1(json.dumps(doc, sort_keys=True, default=repr).encode()).hexdigest()


_STATIC_CACHE: dict[str, dict] = {}


def static_setup(cfg) -> dict:
    """Static analysis on flat ground: tensioner reference giving the initial belt tension, settled pose.

    Returns {'tensioner_ref': {side: m}, 'pose': {'<side>_<unit>': (angle, slide)}, 'qpos': settled
    unlocked qpos, 'locked_z': hull height, 'belt_tension': {side: N}}.
    """
    key = _cfg_key(cfg)
    if key in _STATIC_CACHE:
        return _STATIC_CACHE[key]
    terrain = make_terrain("flat", mu=cfg["contact.mu_static"])
    T0 = cfg["track.initial_tension"]
    ref = {s: 0.0 for s in T.SIDES}
    m = d = None
    tension = {}
    for it in range(4):
        m = _compile(build_xml(cfg, terrain, "unlocked", tensioner_ref=ref, start=(0.0, 0.0, None)))
        d = mujoco.MjData(m)
        _settle(m, d, 1.5 if it == 0 else 1.0)
        tension = {}
        for s in T.SIDES:
            tid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, f"{s}_belt")
            tension[s] = float(m.tendon_stiffness[tid] * (d.ten_length[tid] - m.tendon_lengthspring[tid, 0]))
        err = max(abs(tension[s] - T0) for s in T.SIDES)
        if err < 2.0:
            break
        for s in T.SIDES:
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{s}_front_tensioner_joint")
            tid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, f"{s}_belt")
            dof = m.jnt_dofadr[jid]
            dLdq = float(_ten_jac(m, d)[tid, dof])
            k_t = float(m.jnt_stiffness[jid])
            kb = float(m.tendon_stiffness[tid])
            if abs(dLdq) < 1e-6:
                raise ConfigError("the tensioner slide does not change the belt length; check the front unit geometry")
            # raising springref by r moves the slider by k_t r / (k_t + kb dLdq^2): tension rises kb dLdq times that
            ref[s] += (T0 - tension[s]) * (k_t + kb * dLdq * dLdq) / (k_t * kb * dLdq)
    pose = {}
    for s in T.SIDES:
        for key_u in ("front", "middle_front", "middle_rear", "rear"):
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{s}_{key_u}_arm_joint")
            ang = float(d.qpos[m.jnt_qposadr[jid]])
            sl = 0.0
            if key_u == "front":
                sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{s}_front_tensioner_joint")
                sl = float(d.qpos[m.jnt_qposadr[sid]])
            pose[f"{s}_{key_u}"] = (ang, sl)
    hull_z = float(d.qpos[2])
    joint_q = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j): float(d.qpos[m.jnt_qposadr[j]])
               for j in range(m.njnt) if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE}
    out = {"tensioner_ref": ref, "pose": pose, "joint_q": joint_q, "qpos": d.qpos.copy(), "hull_z": hull_z,
           "belt_tension": tension,
           "ground_depth_settled": hull_z}
    _STATIC_CACHE[key] = out
    return out


def _settle(m, d, duration: float) -> None:
    d.ctrl[:] = 0.0  # sprocket servos hold zero speed
    mujoco.mj_step(m, d, nstep=int(duration / m.opt.timestep))


def build_model(cfg, terrain: Terrain | str = "flat", suspension: str = "unlocked",
                start: tuple | None = None) -> tuple[mujoco.MjModel, ModelInfo]:
    """Compile the robot on *terrain* with the suspension locked or unlocked."""
    if isinstance(terrain, str):
        terrain = make_terrain(terrain, mu=cfg["contact.mu_static"])
    if suspension not in SUSPENSION_STATES:
        raise ConfigError(f"suspension '{suspension}' is unknown; expected one of {', '.join(SUSPENSION_STATES)}")
    st = static_setup(cfg)
    x0 = terrain.start_x if start is None or start[0] is None else start[0]
    yaw = 0.0 if start is None else (start[1] or 0.0)
    z0 = st["hull_z"] + terrain.start_z + (0.0 if start is None or start[2] is None else start[2])
    xml = build_xml(cfg, terrain, suspension, tensioner_ref=st["tensioner_ref"], locked_pose=st["pose"],
                    start=(x0, yaw, z0 + 1e-4), pad_ref=st["joint_q"])
    m = _compile(xml)
    info = _make_info(m, cfg, terrain, suspension, st)
    # initial state: the settled pose of the static analysis, moved to the start
    d = mujoco.MjData(m)
    q = d.qpos.copy()
    for j in range(m.njnt):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        if name in st["joint_q"] and m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE:
            q[m.jnt_qposadr[j]] = st["joint_q"][name]
    q[3:7] = _yaw_tilt_quat(st["qpos"][3:7], yaw)
    q[0], q[1], q[2] = x0, 0.0, z0 + 1e-4
    if terrain.slope:
        q[2] += math.tan(terrain.slope) * x0
        q[3:7] = _yaw_tilt_quat(_pitch_quat(-terrain.slope), yaw)
    info.initial_qpos = q
    return m, info


def _pitch_quat(a: float) -> np.ndarray:
    return np.array([math.cos(a / 2), 0.0, math.sin(a / 2), 0.0])


def _yaw_tilt_quat(q_tilt: np.ndarray, yaw: float) -> np.ndarray:
    qy = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, qy, np.asarray(q_tilt, dtype=float))
    return out


def _make_info(m, cfg, terrain, suspension, st) -> ModelInfo:
    def jid(n):
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)

    def aid(n):
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n)

    def tid(n):
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, n)

    belt_geoms: dict[str, list[int]] = {}
    signs: dict[int, float] = {}
    robot = set()
    hull = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hull")
    for gi in range(m.ngeom):
        if m.geom_contype[gi] == 2:
            robot.add(gi)
    units = T.unit_layout(cfg)
    wf, wr = units["front"].wheels[0], units["rear"].wheels[0]
    run_dir = {"front_run": wf / np.linalg.norm(wf), "rear_run": -wr / np.linalg.norm(wr)}
    for side in T.SIDES:
        ids = []
        for suffix in BELT_GEOMS:
            gi = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{side}_{suffix}")
            # geom z axis in its body frame; the belt surface must move backward on the pads
            # (x_body, pads do not rotate about z) and along the run on the inclined runs
            zloc = np.zeros(9)
            mujoco.mju_quat2Mat(zloc, m.geom_quat[gi])
            z = zloc.reshape(3, 3)[:, 2]
            want = np.array([-1.0, 0.0, 0.0]) if "pad" in suffix else np.array([run_dir[suffix][0], 0.0,
                                                                                   run_dir[suffix][1]])
            ids.append(gi)
            signs[gi] = float(np.sign(z @ want))
        belt_geoms[side] = ids
    susp = [n for n in (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)
                        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE)
            if "sprocket" not in n and "_pad" not in n]
    sites = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i): i for i in range(m.nsite)}
    return ModelInfo(
        suspension=suspension, terrain=terrain, hull_body=hull,
        sprocket_joints={s: jid(f"{s}_sprocket_joint") for s in T.SIDES},
        sprocket_dofs={s: int(m.jnt_dofadr[jid(f"{s}_sprocket_joint")]) for s in T.SIDES},
        motor_actuators={s: aid(f"{s}_motor") for s in T.SIDES},
        servo_actuators={s: aid(f"{s}_servo") for s in T.SIDES},
        belt_geoms=belt_geoms, belt_axes_sign=signs, suspension_joints=susp,
        belt_tendons={s: tid(f"{s}_belt") for s in T.SIDES if tid(f"{s}_belt") >= 0},
        shock_tendons={mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_TENDON, i): i for i in range(m.ntendon)
                       if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_TENDON, i).endswith("_shock")},
        sites=sites, sensors=_sensor_table(m), contact_mapping=map_contact(cfg, m.opt.timestep).as_dict(),
        belt_stiffness=T.belt_stiffness(cfg, _belt_length_estimate(cfg, T.unit_layout(cfg))),
        tensioner_ref=dict(st["tensioner_ref"]), robot_geoms=robot)


def _ten_jac(m, d) -> np.ndarray:
    """Dense tendon Jacobian (ntendon x nv), whatever MuJoCo's storage."""
    J = np.asarray(d.ten_J)
    if J.ndim == 2 and J.shape == (m.ntendon, m.nv):
        return J
    if J.size == m.ntendon * m.nv:
        return J.reshape(m.ntendon, m.nv)
    dense = np.zeros((m.ntendon, m.nv))
    mujoco.mju_sparse2dense(dense, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
    return dense
