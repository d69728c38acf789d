"""Assemble the POLIBOT model from the subsystem templates (:mod:`polibot_sim.model.templates`) and a terrain.

:func:`build_spec` emits the robot into a :class:`mujoco.MjSpec` (shared attributes as MJCF default classes);
:func:`build_model` compiles it with the settled pose as the keyframe ``settled`` and returns a :class:`ModelInfo`
with the ids the physics core needs; :func:`model_xml` is that model's MJCF (``polibot-sim model --xml``).  Before
the first model of a config is built, a static analysis on flat ground (paper 4: "a static analysis to evaluate
the tensioner setup length that achieves an initial track tension of 150 N") finds the tensioner reference length
and the settled pose; the locked suspension bakes that pose into rigid bodies ("the road wheels are fixed with
respect to the chassis", paper 4).
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from .. import common
from ..errors import ConfigError
from ..terrain import Terrain, make_terrain
from . import templates as T
from .contact import map_contact, track_model

SUSPENSION_STATES = ("locked", "unlocked")
BELT_GEOMS = ("front_pad0", "front_pad1", "middle_front_pad0", "middle_rear_pad0", "rear_pad0", "front_run", "rear_run")
ROBOT_CONTYPE = 2  # the robot's collision geoms: contype 2 (they do not collide with each other), conaffinity 1
KEYFRAME = "settled"  # the keyframe of build_model: the static analysis' settled pose at the start

# the world around the robot: fixed options, the terrain's MJCF (assets and world geoms); the robot is added through
# the MjSpec API.  Dense Jacobian (nv 28: 16 % less time per mj_step than sparse, measured on the shear track) and
# no island discovery: the same solution (one island)
_WORLD = """<mujoco model="polibot">
  <compiler angle="radian" autolimits="true"/>
  <option integrator="implicitfast" cone="pyramidal" jacobian="dense" gravity="0 0 -{gravity!r}">
    <flag energy="disable" island="disable"/>
  </option>
  <size memory="20M"/>
  <visual><global offwidth="1280" offheight="720"/></visual>
  <asset>{assets}</asset>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    {geoms}
  </worldbody>
</mujoco>"""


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
    window: object = None  # a 2-D world's height-field window (terrain.window.HeightWindow), bound to this model
    posts: object = None  # a 2-D world's posts near the robot (model.posts.PostPool), bound to this model


def _sensor_table(m: mujoco.MjModel) -> dict[str, tuple[int, int]]:
    return {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, i): (int(m.sensor_adr[i]), int(m.sensor_dim[i]))
            for i in range(m.nsensor)}


def _put(element, **values) -> None:
    """Set attributes of a spec element; a number given for an array attribute (MuJoCo 4's polynomial damping
    and stiffness) fills its first coefficient."""
    for k, v in values.items():
        cur = getattr(element, k)
        if np.ndim(cur) == 1 and np.ndim(v) == 0:
            arr = np.zeros_like(cur)
            arr[0] = v
            v = arr
        setattr(element, k, v)


def add_defaults(spec: mujoco.MjSpec, cfg, shear: bool) -> None:
    """The MJCF default classes of the attributes the templates share (see polibot_sim.model.templates)."""
    main = spec.default
    cm = map_contact(cfg, cfg["simulation.timestep"])
    visual = spec.add_default("visual", main)
    _put(visual.geom, contype=0, conaffinity=0, group=1, mass=0.0)
    wheel = spec.add_default("wheel", visual)
    _put(wheel.geom, type=mujoco.mjtGeom.mjGEOM_CYLINDER, rgba=[0.15, 0.15, 0.15, 1],
         size=[cfg["geometry.road_wheel_radius"], cfg["geometry.road_wheel_width"] / 2, 0])
    shoe = spec.add_default("shoe", main)  # the robot's contact surfaces: Eqs. (9)-(10) mapped by model.contact
    _put(shoe.geom, contype=ROBOT_CONTYPE, conaffinity=1, condim=3, priority=1, solref=list(cm.solref()),
         solimp=list(cm.solimp), friction=[cfg["contact.mu_static"], 0.005, 0.0001])
    # the belt's surfaces: with the shear law (polibot_sim.physics.track) MuJoCo gives their normal force only
    _put(spec.add_default("belt", shoe).geom, condim=1 if shear else 3)
    _put(spec.add_default("sprocket", main).joint, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0],
         armature=T.sprocket_armature(cfg), damping=0.01)
    _put(spec.add_default("arm", main).joint, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, -1, 0],
         range=list(cfg["suspension.arm_range"]), damping=cfg["suspension.joint_damping"])
    _put(spec.add_default("tensioner", main).joint, type=mujoco.mjtJoint.mjJNT_SLIDE, damping=50.0,
         range=[-T.TENSIONER_TRAVEL, T.TENSIONER_TRAVEL], stiffness=cfg["track.tensioner_stiffness"])
    _put(spec.add_default("pad", main).joint, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0],
         range=[-T.PAD_RANGE, T.PAD_RANGE], damping=0.3, armature=0.002)
    _put(spec.add_default("shock", main).tendon, stiffness=cfg["suspension.shock_stiffness"],
         damping=cfg["suspension.shock_damping"], limited=mujoco.mjtLimited.mjLIMITED_TRUE, width=0.006,
         rgba=[0.9, 0.2, 0.2, 1])
    _put(spec.add_default("mount", main).site, size=[0.008, 0.005, 0.005])  # spring-damper attachment points
    _put(spec.add_default("path", main).site, size=[0.005, 0.005, 0.005])  # the belt tendon's path


def _add_drive(spec: mujoco.MjSpec, cfg) -> None:
    """Per sprocket: the DC motor (voltage in; back-EMF as an affine bias) and the ideal speed servo."""
    kt, ke, R = cfg["drive.motor_torque_constant"], cfg["drive.motor_back_emf"], cfg["drive.motor_resistance"]
    G, eta = cfg["drive.gear_ratio"], cfg["drive.efficiency"]
    vmax = cfg["drive.battery_voltage"] * 1.05
    for side in T.SIDES:
        joint = f"{side}_sprocket_joint"
        bias = -eta * G * G * kt * ke / R  # back-EMF: torque per sprocket rad/s
        spec.add_actuator(name=f"{side}_motor", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          ctrlrange=[-vmax, vmax], gainprm=[eta * G * kt / R] + [0.0] * 9,
                          biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=[0.0, 0.0, bias] + [0.0] * 7)
        servo = spec.add_actuator(name=f"{side}_servo", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                                  ctrlrange=[-100.0, 100.0])
        servo.set_to_velocity(kv=cfg["drive.speed_servo_gain"])


S, O = mujoco.mjtSensor, mujoco.mjtObj
_SITE_SENSORS = (("imu_acc", S.mjSENS_ACCELEROMETER, "imu_link"), ("imu_gyro", S.mjSENS_GYRO, "imu_link"),
                 ("imu_quat", S.mjSENS_FRAMEQUAT, "imu_link"), ("gps_pos", S.mjSENS_FRAMEPOS, "gps_link"),
                 ("gps_aux_pos", S.mjSENS_FRAMEPOS, "gps_aux_link"), ("base_pos", S.mjSENS_FRAMEPOS, "base_link"),
                 ("base_quat", S.mjSENS_FRAMEQUAT, "base_link"), ("base_linvel", S.mjSENS_FRAMELINVEL, "base_link"),
                 ("base_angvel", S.mjSENS_FRAMEANGVEL, "base_link"), ("cog_pos", S.mjSENS_FRAMEPOS, "cog"),
                 ("cog_linvel", S.mjSENS_FRAMELINVEL, "cog"), ("cog_linacc", S.mjSENS_FRAMELINACC, "cog"),
                 ("cog_angacc", S.mjSENS_FRAMEANGACC, "cog"))
_SIDE_SENSORS = (("sprocket_pos", S.mjSENS_JOINTPOS, O.mjOBJ_JOINT, "sprocket_joint"),
                 ("sprocket_vel", S.mjSENS_JOINTVEL, O.mjOBJ_JOINT, "sprocket_joint"),
                 ("motor_frc", S.mjSENS_ACTUATORFRC, O.mjOBJ_ACTUATOR, "motor"),
                 ("servo_frc", S.mjSENS_ACTUATORFRC, O.mjOBJ_ACTUATOR, "servo"))


def _add_sensors(spec: mujoco.MjSpec) -> None:
    for name, kind, site in _SITE_SENSORS:
        spec.add_sensor(name=name, type=kind, objtype=O.mjOBJ_SITE, objname=site)
    for side in T.SIDES:
        for name, kind, objtype, obj in _SIDE_SENSORS:
            spec.add_sensor(name=f"{side}_{name}", type=kind, objtype=objtype, objname=f"{side}_{obj}")


def build_spec(cfg, terrain: Terrain, suspension: str = "unlocked", tensioner_ref: dict | None = None,
               locked_pose: dict | None = None, start=(None, 0.0, None), pad_ref: dict | None = None,
               window=None, start_y: float = 0.0) -> mujoco.MjSpec:
    """The robot on *terrain* as an MjSpec.  *locked_pose* maps '<side>_<unit>' to (angle, slide) for the locked
    build; *pad_ref* maps each pad joint to its settled angle (the rest angle of its rocking spring; None: no spring,
    as in the static analysis, where the pads settle flat on the ground); *start*: hull (x, yaw, z), None: the
    terrain's start; *start_y* the hull's y.  *window*: a 2-D world's height-field window (terrain.window), whose
    MJCF stands for the terrain's."""
    if suspension not in SUSPENSION_STATES:
        raise ConfigError(f"suspension '{suspension}' is unknown; expected one of {', '.join(SUSPENSION_STATES)}")
    assets, geoms = (terrain.assets, terrain.geoms) if window is None else window.mjcf(terrain.world.mu)
    spec = mujoco.MjSpec.from_string(_WORLD.format(gravity=common.G, assets=assets, geoms=geoms))
    spec.option.timestep = cfg["simulation.timestep"]
    spec.option.iterations = int(cfg["simulation.solver_iterations"])
    shear = track_model(cfg) == "janosi"
    add_defaults(spec, cfg, shear)
    x0 = terrain.start_x if start[0] is None else start[0]
    z0 = terrain.start_z + cfg["geometry.ground_depth"] + 0.002 if start[2] is None else start[2]
    yaw = start[1] or 0.0
    b = T.Build(spec, suspension == "locked", locked_pose or {}, tensioner_ref or {}, pad_ref, shear)
    T.assemble(cfg, b, [x0, float(start_y), z0], [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    _add_drive(spec, cfg)
    _add_sensors(spec)
    return spec


def build_xml(cfg, terrain: Terrain, suspension: str = "unlocked", tensioner_ref: dict | None = None,
              locked_pose: dict | None = None, start=(None, 0.0, None), pad_ref: dict | None = None) -> str:
    """The MJCF text of :func:`build_spec` (MjSpec.to_xml)."""
    return build_spec(cfg, terrain, suspension, tensioner_ref, locked_pose, start, pad_ref).to_xml()


def _compile(spec: mujoco.MjSpec) -> mujoco.MjModel:
    try:
        return spec.compile()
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
        m = _compile(build_spec(cfg, terrain, "unlocked", tensioner_ref=ref, start=(0.0, 0.0, None)))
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


def _model_spec(cfg, terrain: Terrain | str, suspension: str, start: tuple | None):
    """The spec build_model compiles, with the settled pose at the start as its keyframe (and a 2-D world's
    height-field window around the start, or None)."""
    if isinstance(terrain, str):
        terrain = make_terrain(terrain, mu=cfg["contact.mu_static"])
    if suspension not in SUSPENSION_STATES:
        raise ConfigError(f"suspension '{suspension}' is unknown; expected one of {', '.join(SUSPENSION_STATES)}")
    st = static_setup(cfg)
    if terrain.world is not None:
        return _world_model_spec(cfg, terrain, suspension, start, st)
    x0 = terrain.start_x if start is None or start[0] is None else start[0]
    yaw = 0.0 if start is None else (start[1] or 0.0)
    z0 = st["hull_z"] + terrain.start_z + (0.0 if start is None or start[2] is None else start[2]) + 1e-4
    spec = build_spec(cfg, terrain, suspension, tensioner_ref=st["tensioner_ref"], locked_pose=st["pose"],
                      start=(x0, yaw, z0), pad_ref=st["joint_q"])
    m = _compile(spec)
    # the settled pose of the static analysis, moved to the start
    q = m.qpos0.copy()
    for j in range(m.njnt):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        if name in st["joint_q"] and m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE:
            q[m.jnt_qposadr[j]] = st["joint_q"][name]
    q[3:7] = _yaw_tilt_quat(st["qpos"][3:7], yaw)
    if terrain.slope:
        q[2] += math.tan(terrain.slope) * x0
        q[3:7] = _yaw_tilt_quat(_pitch_quat(-terrain.slope), yaw)
    spec.add_key(name=KEYFRAME, qpos=q)
    return spec, terrain, st, None, None


def _settled_joints(m, st) -> np.ndarray:
    q = m.qpos0.copy()
    for j in range(m.njnt):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        if name in st["joint_q"] and m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE:
            q[m.jnt_qposadr[j]] = st["joint_q"][name]
    return q


def _world_model_spec(cfg, terrain: Terrain, suspension: str, start: tuple | None, st: dict):
    """_model_spec on a 2-D world: the start (x, y, yaw) is the world's (*start* may give x, yaw and a z offset),
    the hull on the plane fitted to the ground under its footprint, raised so no belt point starts below it."""
    from ..terrain.window import HeightWindow, ground_pose
    wx, wy, wyaw = terrain.world.start
    x0 = wx if start is None or start[0] is None else start[0]
    yaw = wyaw if start is None or start[1] is None else start[1]
    y0 = wy
    zg, grade, cross, clear = ground_pose(terrain.world, x0, y0, yaw)
    window = HeightWindow(terrain.lattice, (x0, y0), terrain.lattice.spec)
    z0 = st["hull_z"] + zg + clear + (0.0 if start is None or start[2] is None else start[2]) + 1e-4
    spec = build_spec(cfg, terrain, suspension, tensioner_ref=st["tensioner_ref"], locked_pose=st["pose"],
                      start=(x0, yaw, z0), pad_ref=st["joint_q"], window=window, start_y=y0)
    m0 = _compile(spec)
    q = _settled_joints(m0, st)
    posts = _add_posts(spec, cfg, terrain.world, m0, q)
    tilt = np.zeros(4)
    mujoco.mju_mulQuat(tilt, _pitch_quat(-math.atan(grade)), _roll_quat(math.atan(cross)))
    q3 = np.zeros(4)
    mujoco.mju_mulQuat(q3, tilt, np.asarray(st["qpos"][3:7], dtype=float))
    q[3:7] = _yaw_tilt_quat(q3, yaw)
    spec.add_key(name=KEYFRAME, qpos=q)
    return spec, terrain, st, window, posts


def _add_posts(spec, cfg, world, m0, q):
    """A world's posts: the pool of post geoms near the robot and the hull's bumper that they stop
    (:mod:`.posts`); None for a world without posts (the model unchanged)."""
    if not world.posts:
        return None
    from . import posts as P
    pool = P.PostPool(world)
    P.add_defaults(spec, spec.find_default("shoe"))
    lo, hi = P.robot_box(m0, q, mujoco.mj_name2id(m0, mujoco.mjtObj.mjOBJ_BODY, "hull"))
    P.add_bumper(spec, lo, hi)
    pool.add_to_spec(spec)
    return pool


def build_model(cfg, terrain: Terrain | str = "flat", suspension: str = "unlocked",
                start: tuple | None = None) -> tuple[mujoco.MjModel, ModelInfo]:
    """Compile the robot on *terrain* with the suspension locked or unlocked; its initial state is the keyframe
    'settled' (the static analysis' pose at the start), also in ``info.initial_qpos``."""
    spec, terrain, st, window, posts = _model_spec(cfg, terrain, suspension, start)
    m = _compile(spec)
    info = _make_info(m, cfg, terrain, suspension, st)
    info.initial_qpos = m.key_qpos[m.key(KEYFRAME).id].copy()
    if window is not None:
        window.attach(m)
        info.window = window
    if posts is not None:
        posts.attach(m)
        info.posts = posts
    return m, info


def model_xml(cfg, terrain: Terrain | str = "flat", suspension: str = "unlocked", start: tuple | None = None) -> str:
    """The MJCF of the model :func:`build_model` compiles (MjSpec.to_xml), keyframe included."""
    return _model_spec(cfg, terrain, suspension, start)[0].to_xml()


def _pitch_quat(a: float) -> np.ndarray:
    return np.array([math.cos(a / 2), 0.0, math.sin(a / 2), 0.0])


def _roll_quat(a: float) -> np.ndarray:
    return np.array([math.cos(a / 2), math.sin(a / 2), 0.0, 0.0])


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
        belt_stiffness=T.Track(cfg, T.SIDES[0]).stiffness(),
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
