"""The physics core: one POLIBOT on one terrain, stepped at a fixed step.  No ROS here.

:class:`Twin` owns the MuJoCo model and data.  Each *control period*
(config ``simulation.control_period``) it

1. sets every belt geom's surface velocity from its sprocket's speed
   (belt speed = omega * pitch radius),
2. sets each belt geom's friction coefficient from its slip speed with the
   modified Coulomb law (:func:`polibot_sim.model.contact.coulomb_mu`),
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

import mujoco
import numpy as np

from ..config import RobotConfig, load_config
from ..model.builder import build_model
from ..terrain import Terrain, make_terrain
from .motor import Battery, MotorConstants

SIDES = ("left", "right")


class Twin:
    """POLIBOT on a terrain.  ``Twin(terrain='bump', suspension='locked')``."""

    def __init__(self, cfg: RobotConfig | None = None, terrain: Terrain | str = "flat", suspension: str = "unlocked",
                 start: tuple | None = None, terrain_params: dict | None = None, effects=()):
        self.cfg = cfg if cfg is not None else load_config()
        # physical effects (polibot_sim.effects) may change the config and the terrain before the build
        self.effects = [e for e in effects if getattr(e, "kind", "physical") == "physical"]
        for e in self.effects:
            self.cfg = e.modify_config(self.cfg)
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
        self._mu = (self.cfg["contact.mu_static"], self.cfg["contact.mu_dynamic"],
                    self.cfg["contact.v_stiction"], self.cfg["contact.v_friction"])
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
        self._traction_stale = True
        self._electrical_stale = True
        self._linvel_adr = self.info.sensors["base_linvel"][0]
        self._angvel_adr = self.info.sensors["base_angvel"][0]
        self._pos_adr = self.info.sensors["base_pos"][0]
        self.traction = np.zeros(2)
        self.voltage = np.zeros(2)
        self.current = np.zeros(2)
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
        if self._mode != "voltage" and self._traction_stale:
            self.traction[:] = self._traction(self.data.geom_xmat[self._belt_ids][:, 2::3])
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
        m, d = self.model, self.data
        ids = self._belt_ids
        omega = d.qvel[self._dof].copy()
        sv = self._belt_sign * (omega * self.belt_scale * self.r_s)[self._belt_side]  # surfacevel z per belt geom
        m.geom_surfacevel[ids, 2] = sv
        zax = d.geom_xmat[ids][:, 2::3]  # geom z axes (third column of each 3x3)
        # slip speed of each belt geom's surface at its centre, from the hull's motion
        sd = d.sensordata
        v0 = sd[self._linvel_adr:self._linvel_adr + 3]
        w = sd[self._angvel_adr:self._angvel_adr + 3]
        r = d.geom_xpos[ids] - sd[self._pos_adr:self._pos_adr + 3]
        vx = v0[0] + w[1] * r[:, 2] - w[2] * r[:, 1] + zax[:, 0] * sv
        vy = v0[1] + w[2] * r[:, 0] - w[0] * r[:, 2] + zax[:, 1] * sv
        m.geom_friction[ids, 0] = self._friction_law(np.sqrt(vx * vx + vy * vy))
        # torque mode: the belt's traction loads the sprocket (the motor must supply it).  Speed mode:
        # the speed is prescribed (the paper's kinematic input), so the load only sets the torque the
        # servo supplies; it is computed when asked (sprocket_torque), not every period.
        if self._mode == "voltage":
            self.traction[:] = self._traction(zax)
            d.qfrc_applied[self._dof] = -self.traction * self.r_s
        else:
            d.qfrc_applied[self._dof] = 0.0
            self._traction_stale = True

    def _friction_law(self, v: np.ndarray) -> np.ndarray:
        """coulomb_mu, inlined for the hot path (same law; checked against it in the tests)."""
        mu_s, mu_d, v_s, v_d = self._mu
        u = np.minimum(np.maximum((v - v_s) / (v_d - v_s), 0.0), 1.0)
        return mu_s + (mu_d - mu_s) * u * u * (3.0 - 2.0 * u)

    def _traction(self, zax: np.ndarray) -> np.ndarray:
        """Friction force of the ground along the belt on each side (N, positive pushes the robot forward).

        Only the tangential (friction) part of each contact force counts: a normal force on a tilted pad
        is not traction.  Vectorised over MuJoCo's contact list (elliptic cones: efc rows are the
        normal and the two tangential forces in the contact frame).
        """
        d = self.data
        n = d.ncon
        if n == 0:
            return np.zeros(2)
        con = d.contact
        g = con.geom[:n]
        k = np.maximum(self._geom_to_belt[g[:, 0]], self._geom_to_belt[g[:, 1]])
        adr = con.efc_address[:n]
        use = (adr >= 0) & (k >= 0)
        if not use.any():
            return np.zeros(2)
        k, adr = k[use], adr[use]
        fr = con.frame[:n][use]
        ef = d.efc_force
        if self._pyramidal:  # 4 pyramid edges per contact: tangential = mu (f0 - f1), mu (f2 - f3)
            mu = con.friction[:n][use][:, 0]
            f1 = mu * (ef[adr] - ef[adr + 1])
            f2 = mu * (ef[adr + 2] - ef[adr + 3])
        else:  # elliptic: rows are normal, t1, t2
            f1, f2 = ef[adr + 1], ef[adr + 2]
        ft = fr[:, 3:6] * f1[:, None] + fr[:, 6:9] * f2[:, None]  # on geom2
        sgn = np.where(self._geom_to_belt[g[use, 1]] >= 0, -1.0, 1.0) * self._belt_sign[k]
        push = (ft * zax[k]).sum(axis=1) * sgn
        return np.bincount(self._belt_side[k], weights=push, minlength=2)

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
        if self.effects:  # each effect multiplies the belt scale and adds its forces
            self.belt_scale = np.ones(2)
            self.data.xfrc_applied[self.info.hull_body] = 0.0
            for e in self.effects:
                e.on_control(self)
        self._belt_update()
        if record is None:
            mujoco.mj_step(self.model, self.data, nstep=self.n_sub)
        else:
            for _ in range(self.n_sub):
                mujoco.mj_step(self.model, self.data)
                record(self.data)
        self._electrical()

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
