"""The ``simulator`` node: POLIBOT's hardware interface (shared/reference/interface.md) on the twin.

A thin adapter over :class:`polibot_sim.physics.core.Twin` and :class:`polibot_sim.sensors.SensorSuite`.  The
shared parts are here (parameters, the twin, the outputs, ``~/reset``, set_parameters, /diagnostics); what
drives the sprockets is a mode: :class:`~polibot_sim.nodes.sim_commands.CommandMode` (/cmd_vel, /motors/pwm,
paced to the wall clock) or, with ``drive_source:=joint_states``, :class:`~polibot_sim.nodes.sim_replay.ReplayMode`
(a replayed bag's encoders, following the replayed /clock: the live form of the paper's validation, 3.2).
One thread: the mode's loop steps the twin and lets the executor serve what arrived (``spin_once``).
Simulation time starts at 0 and keeps running through ``~/reset``.  The parameters: :mod:`.sim_params`.

Run: ``python -m polibot_sim.nodes.simulator --ros-args --params-file config/simulator.yaml``;
replay-driven: ``... --ros-args -p drive_source:=joint_states -p noise:=false`` beside
``replay --ros-args -p bag:=bags/asphalt_turns -p prefix:=/field``.
"""
from __future__ import annotations

if __name__ == "__main__":  # before the heavy imports: a SIGINT while they run is a shutdown request as well
    from polibot_sim.nodes import STOP
    STOP.install()

import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import SingleThreadedExecutor

try:  # a C++ event queue: spin_once(0) costs ~60 us here against ~450 us for the wait-set executor
    from rclpy.experimental import EventsExecutor as _Executor
except ImportError:  # pragma: no cover - older rclpy
    _Executor = SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from ..config import load_config
from ..errors import TerrainError, UserError
from ..physics.core import Twin
from ..sensors import SensorSuite
from ..terrain.vineyard import node_ground
from ..terrain.world import World, with_start
from . import close_node, init_ros
from .sim_outputs import RELIABLE, Outputs, to_stamp
from .sim_params import BY_NAME, PARAMS, check, declare, undeclared, with_config

ORIGIN_PARAMS = ("origin.latitude", "origin.longitude", "origin.altitude")
START_PARAMS = ("initial_pose.x", "initial_pose.y", "initial_pose.yaw")
# ~/reset: requests (and responses) queued per client before the middleware drops the oldest; rclpy's default
# is 10, which answered 22 of 300 asynchronous calls.  A client sending bursts needs as deep a queue of its own.
SERVICE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def _load_config(path: str):
    """The robot config of parameter ``config``; a file that cannot be read as one is a UserError."""
    try:
        return load_config(path or None)
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"parameter config = {path!r}: cannot read it as a robot config "
                        f"({type(exc).__name__}: {exc})") from None
    except UserError as exc:  # the loader's own word (not YAML, unknown key, out of range)
        raise UserError(f"parameter config = {path!r}: {exc}") from None


class Simulator(Node):
    """The parts both modes share; ``self.mode`` is what drives the sprockets and runs the loop."""

    def __init__(self, context=None):
        super().__init__("simulator", context=context)
        # the config first: the geodetic origin's defaults and the soil's choices come from it
        first = ("config", "terrain", "world")
        p = declare(self, [BY_NAME[k] for k in first])
        cfg = _load_config(p["config"])
        # the ground next (a 2-D World, or a 1-D terrain's name): a world's geodetic origin (a DEM's, a world file's
        # origin:) is the origin's default, else the config's
        ground = node_ground(p["terrain"], p["world"])
        origin0 = getattr(ground, "origin_geodetic", None) or cfg["sensors.geodetic_origin"]
        self.params = {q.name: q for q in with_config(PARAMS, cfg)}  # as declared and checked here
        p |= declare(self, [q for q in self.params.values() if q.name not in first],
                     defaults=dict(zip(ORIGIN_PARAMS, origin0)))
        self.cfg, self.p = cfg, p
        for line in undeclared(self, list(self.params)):  # said, not silently dropped
            self.get_logger().warning(line)
        self.replay_mode = p["drive_source"] == "joint_states"
        if isinstance(ground, World):  # a 2-D world: it starts where the initial pose says (a default: its own start)
            ground = with_start(ground, *(None if p[k] == BY_NAME[k].default else p[k] for k in START_PARAMS))
            self.twin = Twin(cfg, terrain=ground, suspension=p["suspension"], soil=p["soil"])
        else:
            try:
                self.twin = Twin(cfg, terrain=ground, suspension=p["suspension"],
                                 start=(p["initial_pose.x"], p["initial_pose.yaw"], None), soil=p["soil"])
            except TerrainError as exc:  # a 1-D terrain's name it cannot build (an unknown ISO class)
                raise UserError(f"parameter terrain = {p['terrain']!r}: {exc}") from None
            # The core's start has no y (the terrains are extruded along y): shift the initial state.
            self.twin.info.initial_qpos[1] += p["initial_pose.y"]
            self.twin.reset()
        origin = tuple(p[k] for k in ORIGIN_PARAMS)
        self.sensors = SensorSuite(self.twin, cfg, noise=p["noise"], seed=p["seed"], origin=origin)
        self.period = self.twin.control_period
        self.k = 0  # control periods since start (not reset by ~/reset)
        self.t_offset = 0.0  # simulation time at the last reset
        self.rtf_target = p["real_time_factor"]
        self.diag_period = p["diagnostics_period"]
        self.counts = {"callback_errors": 0}
        self.callbacks = 0  # of ours (commands, reset) served so far
        rates = {k.split(".", 1)[1]: v for k, v in p.items() if k.startswith("rates.")}
        if self.replay_mode:
            rates["clock"] = 0.0  # the replay owns /clock
        self.out = Outputs(self, self.twin, self.sensors, rates, self.period)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE)
        if self.replay_mode:
            from .sim_replay import ReplayMode
            self.mode = ReplayMode(self)
        else:
            from .sim_commands import CommandMode
            self.mode = CommandMode(self)
        self.create_service(Trigger, "~/reset", self._on_reset, qos_profile=SERVICE_QOS)
        self.add_on_set_parameters_callback(self._on_params)
        self.get_logger().info(
            f"simulator: terrain {self.twin.terrain.name} ({self.twin.terrain.description}), soil {p['soil']}, "
            f"suspension "
            f"{p['suspension']}, noise {p['noise']}, {self.mode.describe()}, control period {self.period * 1e3:g} ms")

    @property
    def now(self) -> float:
        """Simulation time, s (monotonic across resets)."""
        return self.t_offset + self.twin.time

    def publish(self) -> None:
        """The sensors due at this control period."""
        self.out.publish(self.k, self.now)

    def guard(self, fn, msg) -> None:
        """Call ``fn(msg)``, counted as one of our callbacks; an exception is logged and counted, never fatal."""
        self.callbacks += 1
        try:
            fn(msg)
        except Exception as exc:  # noqa: BLE001 - guards the ROS callbacks: the node never dies on a message
            self.counts["callback_errors"] += 1
            self.get_logger().error(f"error handling a message ({type(exc).__name__}: {exc}); ignored")

    def serve(self, executor, most: int) -> None:
        """Serve what arrived: one callback per spin_once, on while ours keep coming (a backlog), at most *most*."""
        for _ in range(most):
            seen = self.callbacks
            executor.spin_once(timeout_sec=0.0)
            if self.callbacks == seen:
                break

    def _on_reset(self, request, response):
        self.callbacks += 1
        try:
            response.message = self.mode.reset()
            response.success = True
            self.get_logger().info(response.message)
        except Exception as exc:  # noqa: BLE001 - a ROS service callback: a failed reset is answered, not fatal
            response.success = False
            response.message = f"reset failed: {type(exc).__name__}: {exc}"
            self.get_logger().error(response.message)
        return response

    def _on_params(self, params) -> SetParametersResult:
        """set_parameters: the start-up check (:func:`.sim_params.check`) on every value before applying any."""
        for prm in params:
            if (why := check(prm.name, prm.value, self.params)) is not None:
                return SetParametersResult(successful=False, reason=why)
        for prm in params:
            if prm.name == "real_time_factor":
                self.rtf_target = float(prm.value)
                self.mode.repace()
            elif prm.name == "cmd_timeout":
                self.mode.set_cmd_timeout(float(prm.value))
            elif prm.name == "diagnostics_period":
                self.diag_period = float(prm.value)
        return SetParametersResult(successful=True)

    def diagnostics(self, rtf: float) -> None:
        """One log line and one /diagnostics message: the pace, the mode's state, the counts."""
        msg, level, values = self.mode.diagnosis(rtf)
        if not self.twin.is_finite():
            level, msg = DiagnosticStatus.ERROR, msg + "; physics state is not finite (call ~/reset)"
        self.get_logger().info(f"{msg}, simulation time {self.now:.2f} s")
        st = DiagnosticStatus(level=level, name="simulator: physics", message=msg, hardware_id="polibot_twin")
        vals = {"real_time_factor": f"{rtf:.3f}", "target_real_time_factor": f"{self.rtf_target:g}",
                "sim_time": f"{self.now:.3f}", **{k: str(v) for k, v in self.counts.items()}, **values,
                **(self.out.scene.stats() if self.out.scene is not None else {})}
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        self.pub_diag.publish(DiagnosticArray(header=Header(stamp=to_stamp(self.now)), status=[st]))


def main(argv=None) -> int:
    init_ros(argv)
    node = None
    try:
        node = Simulator()
        executor = _Executor()
        executor.add_node(node)
        node.mode.run(executor)
    except UserError as exc:
        print(f"simulator: {exc}", file=sys.stderr)
        return 2
    finally:
        close_node(node)
    return 0


if __name__ == "__main__":
    sys.exit(main())
