"""The physics core: one POLIBOT on one terrain, stepped at a fixed step.  No ROS here.

:class:`Twin` owns the MuJoCo model and data and one ground law (:mod:`.ground`: firm shear or Coulomb pads,
behind one contract).  Each *control period* (config ``simulation.control_period``) it

1. asks each physical effect what it changes this period (:class:`~.contracts.EffectAction`: a belt-speed
   scale, a wrench on the hull) from a read-only :class:`~.contracts.ControlView`,
2. lets the ground law begin the period (the Coulomb pads set MuJoCo's friction here),
3. steps MuJoCo ``n_sub`` times; before each step a per-step law gets the belt's state
   (:class:`~.contracts.BeltInput`) and returns its forces (:class:`~.contracts.GroundForces`), which the Twin
   writes into ``xfrc_applied`` beside the effects' wrench; in torque mode the belt's traction loads the sprocket
   (-F_traction * r): with a belt of no degrees of freedom the ground's pull on the belt must reach the sprocket
   this way, so torque, current and Eq. (11) come out of the physics.

Drive inputs: ``set_sprocket_speed`` (prescribed speed, as the paper drives
its model with the measured encoder speeds; an ideal stiff servo) or
``set_voltage`` / ``set_duty`` (torque through the DC motor model).
"""
from __future__ import annotations

import math
import mujoco
import numpy as np

from ..config import RobotConfig, load_config
from ..model.builder import build_model, static_setup
from ..errors import TerrainError
from ..terrain import Terrain, make_terrain
from ..terrain.world import World
from .contracts import BeltInput, ControlView, GroundModifiers
from .ground import make_ground_law
from .motor import Battery, MotorConstants

SIDES = ("left", "right")
_UNIT_SCALE = np.ones(2)
_UNIT_SCALE.flags.writeable = False  # the belt scale of a period nothing scales (shared, read-only)
_NO_SENSORS = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)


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
    """POLIBOT on a terrain.  ``Twin(terrain='bump', suspension='locked')``; a 2-D world
    (``Twin(terrain=make_world('iso_f'))``) rides on a height-field window that follows the robot
    (:mod:`polibot_sim.terrain.window`), re-centred between control periods."""

    def __init__(self, cfg: RobotConfig | None = None, terrain: Terrain | str = "flat", suspension: str = "unlocked",
                 start: tuple | None = None, terrain_params: dict | None = None, effects=(), soil=None):
        # physical effects (polibot_sim.effects) may change the config and the terrain before the build, and the
        # ground law through its modifiers
        self.effects = [e for e in effects if getattr(e, "kind", "physical") == "physical"]
        self.cfg = effective_config(cfg if cfg is not None else load_config(), self.effects)
        if isinstance(terrain, str):
            for e in self.effects:
                terrain, terrain_params = e.modify_terrain(terrain, dict(terrain_params or {}))
        if isinstance(terrain, str):
            terrain = make_terrain(terrain, mu=self.cfg["contact.mu_static"], **(terrain_params or {}))
        if isinstance(terrain, World):
            from ..terrain.window import world_terrain
            terrain = world_terrain(terrain)
        self.terrain = terrain
        self.model, self.info = build_model(self.cfg, terrain, suspension, start=start)
        self.window = self.info.window  # a 2-D world's height-field window, or None
        self.posts = self.info.posts  # a 2-D world's posts near the robot (model.posts.PostPool), or None
        self.data = mujoco.MjData(self.model)
        m = self.model
        m.flg_surfacevel = True
        self.dt = float(m.opt.timestep)
        self.n_sub = max(1, int(round(self.cfg["simulation.control_period"] / self.dt)))
        self.control_period = self.n_sub * self.dt
        self.r_s = self.cfg["geometry.sprocket_pitch_radius"]
        self.motor = MotorConstants.from_config(self.cfg)
        self.battery = Battery.from_config(self.cfg)
        self._dof = np.array([self.info.sprocket_dofs[s] for s in SIDES])
        self._qadr = np.array([m.jnt_qposadr[self.info.sprocket_joints[s]] for s in SIDES])
        self._motor_act = np.array([self.info.motor_actuators[s] for s in SIDES])
        self._servo_act = np.array([self.info.servo_actuators[s] for s in SIDES])
        self._servo_kv = m.actuator_gainprm[self._servo_act, 0].copy()
        self._armature = m.dof_armature[self._dof].copy()
        self._motor_bias = m.actuator_biasprm[self._motor_act, 2].copy()
        self._j_extra = self.cfg["inertia.mass"] / 2 * self.r_s ** 2
        self._mode = None
        self.belt_scale = _UNIT_SCALE  # belt ground speed / (omega r) per side, this period (effects, law)
        self._hull = int(self.info.hull_body)
        self._wrench = np.zeros(6)  # the effects' wrench on the hull this period
        self._wrench_dirty = False  # a law's own wrench is in it (zeroed at the next period)
        self.voltage = np.zeros(2)
        self.current = np.zeros(2)
        mods = GroundModifiers()
        for e in self.effects:
            mods = e.modify_ground(mods)
        if isinstance(soil, str):
            from .terramechanics import soil_from_config
            soil = soil_from_config(self.cfg, soil)
        for e in self.effects:  # a soil effect (polibot_sim.effects) names or changes the soil
            soil = e.modify_soil(soil, self.cfg)
        if terrain.world is not None and soil is not None:
            raise TerrainError(f"soil '{getattr(soil, 'name', soil)}' on the 2-D world '{terrain.name}' is not "
                               f"supported yet (the soil law's ruts and bed follow a 1-D profile); use firm ground")
        self.soil = soil  # a terramechanics.Soil under the belts, or None: firm ground
        self.ground = make_ground_law(m, self.data, self.info, self.cfg, mods, SIDES, soil, terrain)
        self.track_model = self.ground.name
        self._view = ControlView(self)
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
        self.belt_scale = _UNIT_SCALE
        self._wrench[:] = 0.0
        self.data.xfrc_applied[:] = 0.0
        self.ground.reset()
        self.battery = Battery.from_config(self.cfg)
        self._electrical_stale = True
        if self.window is not None:
            self.window.reset()
        if self.posts is not None:
            self.posts.reset(self.data.qpos[0], self.data.qpos[1])
        mujoco.mj_forward(self.model, self.data)

    @property
    def traction(self) -> np.ndarray:
        """The ground's force along each belt after the last update (N; the ground law's array)."""
        return self.ground.traction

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
        return self.ground.traction_now(self._mode == "voltage")

    def sprocket_torque(self) -> np.ndarray:
        """Drive torque at each sprocket (N m).

        Torque mode: the motor actuator's torque.  Speed mode: the servo's torque plus the torque that
        moves the belt against the ground's traction (traction * pitch radius).
        """
        if self._mode == "voltage":
            return self.data.actuator_force[self._motor_act].copy()
        return self.data.actuator_force[self._servo_act] + self.traction_now() * self.r_s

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
        m, d, law = self.model, self.data, self.ground
        if self.window is not None:  # a 2-D world: re-centre its height field on the hull when it nears the edge
            self.window.follow(d.qpos[0], d.qpos[1])
        if self.posts is not None:  # the posts within reach of the hull into the model's post geoms
            self.posts.follow(d.qpos[0], d.qpos[1])
        voltage = self._mode == "voltage"
        scale = _UNIT_SCALE  # replaced, never written, when something scales the belt
        wrench = self._wrench
        if self._wrench_dirty or self.effects:
            wrench[:] = 0.0
            self._wrench_dirty = False
        for e in self.effects:  # what each effect changes this period: a belt scale, a wrench on the hull
            act = e.control(self._view)
            if act is None:
                continue
            if act.belt_scale != (1.0, 1.0):
                scale = scale * np.array(act.belt_scale)
            if act.wrench is not None:
                wrench += act.wrench
        own = law.begin_period(self._view, voltage, scale)  # the law's own change of the period (Coulomb pads)
        if own.belt_scale != (1.0, 1.0):
            scale = scale * np.array(own.belt_scale)
        if own.wrench is not None:
            wrench += own.wrench
            self._wrench_dirty = True
        self.belt_scale = scale
        dof, r = self._dof, self.r_s
        if not law.per_step:  # MuJoCo's own friction is the force: the whole period in C
            d.xfrc_applied[self._hull] = wrench
            d.qfrc_applied[dof] = -law.traction * r if voltage else 0.0
            self._mj_steps(record)
            self._electrical()
            return
        if not voltage:
            d.qfrc_applied[dof] = 0.0
        if record is None and law.run_period(self.n_sub, voltage, scale, r, dof, wrench):  # natively (C)
            self._electrical()
            return
        flags = m.opt.disableflags
        for i in range(self.n_sub):
            f = law.forces(BeltInput(self.dt, d.qvel[dof] * scale * r, d))
            xf = d.xfrc_applied
            for b, w in zip(f.bodies.tolist(), f.wrench):
                xf[b] = wrench + w if b == self._hull else w
            if voltage:  # the belt's traction loads the sprocket (the motor must supply it)
                d.qfrc_applied[dof] = -f.traction * r
            last = i == self.n_sub - 1
            if record is None and not last:  # nothing reads the sensors between sub-steps
                m.opt.disableflags = flags | _NO_SENSORS
            try:
                mujoco.mj_step(m, d)
            finally:
                m.opt.disableflags = flags
            if record is not None:
                record(d)
        self._electrical()

    def _mj_steps(self, record) -> None:
        m = self.model
        if record is None:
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
                mujoco.mj_step(m, self.data)
                record(self.data)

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
