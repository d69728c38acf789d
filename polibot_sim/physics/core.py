"""The physics core: one POLIBOT on one terrain, stepped at a fixed step.  No ROS here.

:class:`Twin` owns the MuJoCo model and data.  Each *control period*
(config ``simulation.control_period``) it

1. sets every belt geom's surface velocity from its sprocket's speed
   (belt speed = omega * pitch radius),
2. sets each belt geom's friction coefficient from its slip speed with the
   modified Coulomb law (:func:`polibot_sim.physics.friction.coulomb_mu`),
3. feeds the belt's traction back to the sprocket as a load torque
   (-F_traction * r): with a belt of no degrees of freedom the ground's pull
   on the belt must reach the sprocket this way, so torque, current and
   Eq. (11) come out of the physics,
4. steps MuJoCo ``n_sub`` times in C.

Drive inputs: ``set_sprocket_speed`` (prescribed speed, as the paper drives
its model with the measured encoder speeds; an ideal stiff servo) or
``set_voltage`` / ``set_duty`` (torque through the DC motor model).
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import mujoco
import numpy as np

from ..config import RobotConfig, load_config
from ..model.builder import build_model, static_setup
from ..terrain import Terrain, make_terrain
from .friction import coulomb_mu, friction_law
from .motor import Battery, MotorConstants
from .track import ShearTrack, track_model

SIDES = ("left", "right")
_NO_SENSORS = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)


class _BeltCache(NamedTuple):
    """What :meth:`Twin._belt_update` reads every control period: flat views of MuJoCo's arrays (fixed for the
    life of model and data) and the indices of the belt geoms' entries in them.  Valid while ``model``,
    ``data`` and ``ids`` are the twin's."""
    model: Any
    data: Any
    ids: np.ndarray  # belt geom ids
    surfacevel: np.ndarray  # m.geom_surfacevel, flat
    surfacevel_z: np.ndarray  # indices of the belt geoms' surfacevel z
    friction: np.ndarray  # m.geom_friction, flat
    friction_slide: np.ndarray  # indices of their sliding friction
    xmat: np.ndarray  # d.geom_xmat, flat
    zaxis: np.ndarray  # (n_belt, 3) indices of their z axes (third columns)
    xpos: np.ndarray  # d.geom_xpos, flat
    centre: np.ndarray  # (n_belt, 3) indices of their centres
    sensordata: np.ndarray  # d.sensordata
    sensors: np.ndarray  # indices of base_linvel, base_angvel, base_pos (3 each)
    qvel: np.ndarray  # d.qvel
    dof: np.ndarray  # the sprocket dofs
    side_sign: list  # (side index, sign of surfacevel z for forward belt motion) per belt geom


class _TractionCache(NamedTuple):
    """The belt maps of :meth:`Twin._traction` as Python lists, with the arrays they were made from."""
    geom_to_belt: np.ndarray
    belt_side: np.ndarray
    belt_sign: np.ndarray
    g2b: list  # geom id -> belt index (-1: not a belt geom)
    side: list  # belt index -> side index
    sign: list  # belt index -> sign of its forward motion


def effective_config(cfg: RobotConfig, effects=()) -> RobotConfig:
    """The config a Twin with these effects is built from (each physical effect may change it)."""
    for e in effects:
        if getattr(e, "kind", "physical") == "physical":
            cfg = e.modify_config(cfg)
    return cfg


def prepare(cfg: RobotConfig, effects=()) -> None:
    """Run (and cache) the static analysis a Twin of this config needs, ahead of building it.  Its time
    is MuJoCo stepping, which releases the GIL: run it in a thread while other work (reading a bag) goes on."""
    static_setup(effective_config(cfg, effects))


class Twin:
    """POLIBOT on a terrain.  ``Twin(terrain='bump', suspension='locked')``."""

    def __init__(self, cfg: RobotConfig | None = None, terrain: Terrain | str = "flat", suspension: str = "unlocked",
                 start: tuple | None = None, terrain_params: dict | None = None, effects=()):
        # physical effects (polibot_sim.effects) may change the config and the terrain before the build
        self.effects = [e for e in effects if getattr(e, "kind", "physical") == "physical"]
        self.cfg = effective_config(cfg if cfg is not None else load_config(), self.effects)
        if isinstance(terrain, str):
            for e in self.effects:
                terrain, terrain_params = e.modify_terrain(terrain, dict(terrain_params or {}))
        if isinstance(terrain, str):
            terrain = make_terrain(terrain, mu=self.cfg["contact.mu_static"], **(terrain_params or {}))
        self.terrain = terrain
        self.model, self.info = build_model(self.cfg, terrain, suspension, start=start)
        self.data = mujoco.MjData(self.model)
        m = self.model
        m.flg_surfacevel = True
        self.dt = float(m.opt.timestep)
        self.n_sub = max(1, int(round(self.cfg["simulation.control_period"] / self.dt)))
        self.control_period = self.n_sub * self.dt
        self.r_s = self.cfg["geometry.sprocket_pitch_radius"]
        self.motor = MotorConstants.from_config(self.cfg)
        self.battery = Battery.from_config(self.cfg)
        self._mu = friction_law(self.cfg)
        # belt geoms: ids, side index, sign of surfacevel z for forward belt motion
        ids, side_idx, sign = [], [], []
        for k, s in enumerate(SIDES):
            for g in self.info.belt_geoms[s]:
                ids.append(g)
                side_idx.append(k)
                sign.append(self.info.belt_axes_sign[g])
        self._belt_ids = np.array(ids)
        self._belt_side = np.array(side_idx)
        self._belt_sign = np.array(sign)
        self._geom_to_belt = -np.ones(m.ngeom, dtype=int)
        self._geom_to_belt[self._belt_ids] = np.arange(len(ids))
        self._robot_geom = np.zeros(m.ngeom, dtype=bool)
        self._robot_geom[list(self.info.robot_geoms)] = True
        self._dof = np.array([self.info.sprocket_dofs[s] for s in SIDES])
        self._qadr = np.array([m.jnt_qposadr[self.info.sprocket_joints[s]] for s in SIDES])
        self._motor_act = np.array([self.info.motor_actuators[s] for s in SIDES])
        self._servo_act = np.array([self.info.servo_actuators[s] for s in SIDES])
        self._servo_kv = m.actuator_gainprm[self._servo_act, 0].copy()
        self._armature = m.dof_armature[self._dof].copy()
        self._motor_bias = m.actuator_biasprm[self._motor_act, 2].copy()
        self._j_extra = self.cfg["inertia.mass"] / 2 * self.r_s ** 2
        self._mode = None
        self.belt_scale = np.ones(2)  # belt ground speed / (omega r) per side: effects set it
        self._pyramidal = m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
        self._linvel_adr = self.info.sensors["base_linvel"][0]
        self._angvel_adr = self.info.sensors["base_angvel"][0]
        self._pos_adr = self.info.sensors["base_pos"][0]
        self.traction = np.zeros(2)
        self.voltage = np.zeros(2)
        self.current = np.zeros(2)
        self.track_model = track_model(self.cfg)
        self.shear = ShearTrack(m, self.data, self.info, self.cfg, SIDES) if self.track_model == "janosi" else None
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self.info.initial_qpos
        self.data.qvel[:] = 0.0
        self.model.geom_surfacevel[:] = 0.0
        self._set_mode("speed")
        self._speed_target = np.zeros(2)
        self.data.ctrl[:] = 0.0
        self.traction[:] = 0.0
        self.belt_scale = np.ones(2)
        self.data.xfrc_applied[:] = 0.0
        if self.shear is not None:
            self.shear.reset()
        self.battery = Battery.from_config(self.cfg)
        self._traction_stale = True
        self._electrical_stale = True
        mujoco.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def mode(self) -> str:
        return self._mode

    def _set_mode(self, mode: str) -> None:
        if mode == self._mode:
            return
        m = self.model
        if mode == "speed":
            m.actuator_gainprm[self._servo_act, 0] = self._servo_kv
            m.actuator_biasprm[self._servo_act, 2] = -self._servo_kv
            m.dof_armature[self._dof] = self._armature
            m.actuator_biasprm[self._motor_act, 2] = 0.0  # the motor model is out of the loop (no back-EMF drag)
        else:
            m.actuator_biasprm[self._motor_act, 2] = self._motor_bias
            # torque mode: the belt's traction reaches the sprocket one control period late (explicit
            # coupling).  With rigid friction that loop has gain (m/2) r^2 / J = 2.5 and would ring, so
            # the sprocket carries the reflected inertia of its half of the robot, J_x = (m/2) r^2
            # (gain 0.71).  Known cost: in torque mode the robot accelerates as if its mass counted
            # about twice at the sprocket (transients slower); steady speeds, torques and currents are
            # unaffected.
            m.dof_armature[self._dof] = self._armature + self._j_extra
            m.actuator_gainprm[self._servo_act, 0] = 0.0
            m.actuator_biasprm[self._servo_act, 2] = 0.0
            self.data.ctrl[self._servo_act] = 0.0
        if mode != "voltage":
            self.data.ctrl[self._motor_act] = 0.0
        self._mode = mode

    # ------------------------------------------------------------------ inputs
    def set_sprocket_speed(self, left: float, right: float) -> None:
        """Prescribed sprocket speeds (rad/s; positive drives forward)."""
        self._set_mode("speed")
        self._speed_target = np.array([left, right], dtype=float)
        self.data.ctrl[self._servo_act] = self._speed_target

    def set_voltage(self, left: float, right: float) -> None:
        """Motor terminal voltages (V), clipped to the battery's terminal voltage."""
        self._set_mode("voltage")
        v = np.clip(np.array([left, right], dtype=float), -self.battery.V_term, self.battery.V_term)
        self.data.ctrl[self._motor_act] = v

    def set_duty(self, left: float, right: float) -> None:
        """PWM duty in [-1, 1] of each drive motor (the robot's native interface)."""
        d = np.clip(np.array([left, right], dtype=float), -1.0, 1.0)
        self.set_voltage(*(d * self.battery.V_term))

    # ------------------------------------------------------------------ stepping
    def sprocket_speed(self) -> np.ndarray:
        return self.data.qvel[self._dof].copy()

    def sprocket_angle(self) -> np.ndarray:
        return self.data.qpos[self._qadr].copy()

    def traction_now(self) -> np.ndarray:
        """Ground friction along each belt now (N, positive pushes the robot forward)."""
        if self.shear is not None:
            return self.shear.traction.copy()
        if self._mode != "voltage" and self._traction_stale:
            c = self.__dict__.get("_belt_cache")  # _belt_update's views and indices, when current
            if c is not None and c.data is self.data and c.ids is self._belt_ids:
                zax = c.xmat[c.zaxis].tolist()
            else:
                zax = self.data.geom_xmat[self._belt_ids][:, 2::3].tolist()
            self.traction[:] = self._traction(zax)
            self._traction_stale = False
        return self.traction.copy()

    def sprocket_torque(self) -> np.ndarray:
        """Drive torque at each sprocket (N m).

        Torque mode: the motor actuator's torque.  Speed mode: the servo's torque plus the torque that
        moves the belt against the ground's traction (traction * pitch radius).
        """
        if self._mode == "voltage":
            return self.data.actuator_force[self._motor_act].copy()
        return self.data.actuator_force[self._servo_act] + self.traction_now() * self.r_s

    def _belt_update(self) -> None:
        # Hot path (every control period, 14 belt geoms): plain Python floats over lists read once from
        # MuJoCo's arrays, two writes back.  A numpy expression per quantity costs more here than the
        # arithmetic; the operations and their order are those of the vectorised form (omega * scale * r
        # per side, v0 + w x r + z sv), so the results are the same to the bit (checked against it); the
        # friction law is physics.friction.coulomb_mu, called once on the list of slip speeds.
        m, d = self.model, self.data
        c = self.__dict__.get("_belt_cache")
        if c is None or c.model is not m or c.data is not d or c.ids is not self._belt_ids:
            # flat views of MuJoCo's arrays (fixed for the life of model and data) and indices into them
            ids = self._belt_ids
            sens = [self._linvel_adr + i for i in range(3)] + [self._angvel_adr + i for i in range(3)] \
                + [self._pos_adr + i for i in range(3)]
            flat = []
            for a in (m.geom_surfacevel, m.geom_friction, d.geom_xmat, d.geom_xpos):
                v = a.view()
                v.shape = (-1,)  # raises rather than copy
                flat.append(v)
            c = self._belt_cache = _BeltCache(
                m, d, ids,
                flat[0], ids * m.geom_surfacevel.shape[1] + 2,  # surfacevel z
                flat[1], ids * m.geom_friction.shape[1],  # sliding friction
                flat[2], ids[:, None] * d.geom_xmat.shape[1] + np.array([2, 5, 8]),  # z axes (third columns)
                flat[3], ids[:, None] * d.geom_xpos.shape[1] + np.arange(3),  # centres
                d.sensordata, np.array(sens), d.qvel, self._dof.copy(),
                list(zip(self._belt_side.tolist(), self._belt_sign.tolist())))
        # the cache's fields as locals, in _BeltCache's order (one unpack: no attribute lookups on the hot path)
        (_, _, _, surfacevel, surfacevel_z, friction, friction_slide, xmat, zaxis, xpos, centre, sensordata,
         sensors, qvel, dof, side_sign) = c
        wl, wr = (qvel[dof] * self.belt_scale * self.r_s).tolist()  # belt speed per side, m/s
        v0x, v0y, _, w0, w1, w2, px, py, pz = sensordata[sensors].tolist()  # hull velocity, rate, position
        zax = xmat[zaxis].tolist()  # belt geom z axes (third column of each 3x3)
        svs, speeds = [], []
        for (side, sign), (zx, zy, _), (gx, gy, gz) in zip(side_sign, zax, xpos[centre].tolist()):
            sv = sign * (wr if side else wl)  # surfacevel z of the geom
            # slip speed of the geom's surface at its centre, from the hull's motion
            rx, ry, rz = gx - px, gy - py, gz - pz
            vx = v0x + w1 * rz - w2 * ry + zx * sv
            vy = v0y + w2 * rx - w0 * rz + zy * sv
            svs.append(sv)
            speeds.append(math.sqrt(vx * vx + vy * vy))
        surfacevel[surfacevel_z] = svs
        friction[friction_slide] = coulomb_mu(speeds, *self._mu)  # one call for all belt geoms
        # torque mode: the belt's traction loads the sprocket (the motor must supply it).  Speed mode:
        # the speed is prescribed (the paper's kinematic input), so the load only sets the torque the
        # servo supplies; it is computed when asked (sprocket_torque), not every period.
        if self._mode == "voltage":
            self.traction[:] = self._traction(zax)
            d.qfrc_applied[self._dof] = -self.traction * self.r_s
        else:
            d.qfrc_applied[self._dof] = 0.0
            self._traction_stale = True

    def _traction(self, zax) -> np.ndarray:
        """Friction force of the ground along the belt on each side (N, positive pushes the robot forward).

        Only the tangential (friction) part of each contact force counts: a normal force on a tilted pad
        is not traction.  One pass over MuJoCo's contact list, its fields read once as Python lists
        (elliptic cones: efc rows are the normal and the two tangential forces in the contact frame).
        *zax*: the belt geoms' z axes, shape (n_belt, 3), array or nested sequence.
        """
        d = self.data
        n = d.ncon
        if n == 0:
            return np.zeros(2)
        c = self.__dict__.get("_traction_cache")
        if (c is None or c.geom_to_belt is not self._geom_to_belt or c.belt_side is not self._belt_side
                or c.belt_sign is not self._belt_sign):
            c = self._traction_cache = _TractionCache(self._geom_to_belt, self._belt_side, self._belt_sign,
                                                      self._geom_to_belt.tolist(), self._belt_side.tolist(),
                                                      self._belt_sign.tolist())
        g2b, bside, bsign = c.g2b, c.side, c.sign
        if isinstance(zax, np.ndarray):
            zax = zax.tolist()
        con = d.contact
        ef = d.efc_force.tolist()
        mus = con.friction[:n, 0].tolist() if self._pyramidal else (None,) * n
        out = [0.0, 0.0]
        used = False
        # frame rows 1, 2 (elements 3..8) are the contact's tangent directions
        for (g1, g2), a, (t1x, t1y, t1z, t2x, t2y, t2z), mu in zip(
                con.geom[:n].tolist(), con.efc_address[:n].tolist(), con.frame[:n, 3:].tolist(), mus):
            k1, k2 = g2b[g1], g2b[g2]
            k = k1 if k1 > k2 else k2
            if a < 0 or k < 0:
                continue
            used = True
            if mu is not None:  # pyramidal, 4 pyramid edges per contact: tangential = mu (f0 - f1), mu (f2 - f3)
                f1 = mu * (ef[a] - ef[a + 1])
                f2 = mu * (ef[a + 2] - ef[a + 3])
            else:  # elliptic: rows are normal, t1, t2
                f1, f2 = ef[a + 1], ef[a + 2]
            zx, zy, zz = zax[k]
            # the tangential force on geom2 along the belt geom's z axis, signed for the belt's forward motion
            push = (t1x * f1 + t2x * f2) * zx + (t1y * f1 + t2y * f2) * zy + (t1z * f1 + t2z * f2) * zz
            out[bside[k]] += push * (-bsign[k] if k2 >= 0 else bsign[k])
        if not used:
            return np.zeros(2)
        return np.array(out)

    def traction_from_contacts(self) -> np.ndarray:
        """The same friction traction summed over MuJoCo's contact list (slow; the reference for tests)."""
        m, d = self.model, self.data
        zax = d.geom_xmat[self._belt_ids][:, 2::3]
        out = np.zeros(2)
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom[0]), int(c.geom[1])
            k = self._geom_to_belt[g2] if self._geom_to_belt[g2] >= 0 else self._geom_to_belt[g1]
            if k < 0 or c.efc_address < 0:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            fw = c.frame.reshape(3, 3)[1:].T @ f6[1:3]  # friction force on geom2, world frame
            if self._geom_to_belt[g2] < 0:
                fw = -fw
            out[self._belt_side[k]] += -self._belt_sign[k] * float(fw @ zax[k])
        return out

    def _electrical(self) -> None:
        om = self.data.qvel[self._dof]
        if self._mode == "voltage":
            self.voltage = self.data.ctrl[self._motor_act].copy()
            self.current = self.motor.current_from_voltage(self.voltage, om)
        else:
            self._electrical_stale = True
            return
        self.battery.update(self.voltage, self.current)

    def electrical(self) -> tuple[np.ndarray, np.ndarray]:
        """Motor voltages and currents now (speed mode: from the torque the servo supplies)."""
        if self._mode != "voltage" and self._electrical_stale:
            om = self.data.qvel[self._dof]
            tq = self.sprocket_torque()
            self.current = self.motor.current_from_torque(tq, om)
            self.voltage = self.motor.voltage_for(tq, om)
            self.battery.update(self.voltage, self.current)
            self._electrical_stale = False
        return self.voltage.copy(), self.current.copy()

    def step(self, record=None) -> None:
        """Advance one control period; *record(data)*, if given, is called after every physics step."""
        if self.shear is not None:
            self.shear.restore_base()
        if self.effects:  # each effect multiplies the belt scale and adds its forces
            self.belt_scale = np.ones(2)
            self.data.xfrc_applied[self.info.hull_body] = 0.0
            for e in self.effects:
                e.on_control(self)
        if self.shear is not None:
            self.shear.capture_base()
            self._shear_steps(record)
            self._electrical()
            return
        self._belt_update()
        if record is None:
            m = self.model
            if self.n_sub > 1:  # nothing reads the sensors between sub-steps: compute them at the last one only
                flags = m.opt.disableflags
                m.opt.disableflags = flags | _NO_SENSORS
                try:
                    mujoco.mj_step(m, self.data, nstep=self.n_sub - 1)
                finally:
                    m.opt.disableflags = flags
            mujoco.mj_step(m, self.data)
        else:
            for _ in range(self.n_sub):
                mujoco.mj_step(self.model, self.data)
                record(self.data)
        self._electrical()

    def _shear_steps(self, record) -> None:
        """The control period with the shear law: its forces are updated before every physics step."""
        m, d, sh = self.model, self.data, self.shear
        dof, scale, r = self._dof, self.belt_scale, self.r_s
        voltage = self._mode == "voltage"
        if not voltage:
            d.qfrc_applied[dof] = 0.0
        if sh.c is not None and record is None:  # the whole period in C
            sh.c.period(self.n_sub, voltage, scale, r, dof)
            self.traction[:] = sh.traction
            return
        flags = m.opt.disableflags
        for i in range(self.n_sub):
            sh.step_update(self.dt, d.qvel[dof] * scale * r)
            if voltage:  # the belt's traction loads the sprocket (the motor must supply it)
                d.qfrc_applied[dof] = -sh.traction * r
            last = i == self.n_sub - 1
            if record is None and not last:  # nothing reads the sensors between sub-steps
                m.opt.disableflags = flags | _NO_SENSORS
            try:
                mujoco.mj_step(m, d)
            finally:
                m.opt.disableflags = flags
            if record is not None:
                record(d)
        self.traction[:] = sh.traction

    def advance(self, duration: float) -> None:
        for _ in range(max(0, int(round(duration / self.control_period)))):
            self.step()

    # ------------------------------------------------------------------ readouts
    def sensor(self, name: str) -> np.ndarray:
        adr, dim = self.info.sensors[name]
        return self.data.sensordata[adr:adr + dim].copy()

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """base_link position (world, m) and orientation quaternion (w, x, y, z)."""
        return self.sensor("base_pos"), self.sensor("base_quat")

    def yaw(self) -> float:
        w, x, y, z = self.sensor("base_quat")
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    def pitch(self) -> float:
        w, x, y, z = self.sensor("base_quat")
        return math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))

    def max_penetration(self) -> float:
        """Deepest robot-ground penetration among the current contacts (m, >= 0)."""
        n = self.data.ncon
        if n == 0:
            return 0.0
        return float(max(0.0, -self.data.contact.dist[:n].min()))

    def is_finite(self) -> bool:
        return bool(np.isfinite(self.data.qpos).all() and np.isfinite(self.data.qvel).all())
