"""The simulator node's parameters, declared once: default, description, range or choices, run-time settable.

Each entry becomes an ``rcl_interfaces/ParameterDescriptor`` (``FloatingPointRange`` / ``IntegerRange``, inclusive
as ROS defines them; the choices of a string in ``additional_constraints``), and :func:`check` reads the same
entry, at start-up and in the set_parameters callback.  What the robot config gives is filled in at start, once
the config is read (:func:`with_config`): the geodetic origin's defaults, and the soil's choices (``none`` and the
names of the config's ``soils:`` section).  ``config/simulator.yaml`` is generated from it:
``python -m polibot_sim.nodes.sim_params > config/simulator.yaml`` (a test checks that the two agree).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from ..physics.drive import SPEED_CONTROLS
from ..physics.terramechanics import FIRM_GROUND, soil_names
from ..terrain.terrains import TRACK_START


@dataclass(frozen=True)
class Param:
    name: str
    default: object  # None: a float taken at start from the robot config (the geodetic origin)
    description: str
    range: tuple[float, float] | None = None  # inclusive [from, to]
    unit: str = ""
    choices: tuple[str, ...] = ()
    config_choices: str = ""  # a section of the robot config whose names are further choices (with_config)
    runtime: bool = False  # settable through set_parameters (else read-only)
    topic: bool = False  # a ROS topic name

    @property
    def kind(self) -> type:
        return float if self.default is None else type(self.default)

    def expected(self) -> str:
        """What a value must be, in words (the second half of a rejection)."""
        unit = f" {self.unit}" if self.unit else ""
        if self.config_choices:  # not yet resolved against a config
            return " or ".join([*(repr(c) for c in self.choices), f"a name in the robot config's "
                                                                   f"{self.config_choices}: section"])
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind is bool:
            return "true or false"
        if self.kind is str:
            return "a valid ROS topic name" if self.topic else "a string"
        what = "an integer" if self.kind is int else "a finite number"
        if self.range is None:
            return what + unit
        lo, hi = (f"{x:d}" if self.kind is int else f"{x:g}" for x in self.range)
        return f"{what} in [{lo}, {hi}]{unit}"

    def descriptor(self):
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
        d = ParameterDescriptor(description=self.description, read_only=not self.runtime,
                                dynamic_typing=self.kind is float)  # a float accepts -p rate:=2 (an integer)
        if self.range is not None and self.kind is float:
            d.floating_point_range = [FloatingPointRange(from_value=float(self.range[0]),
                                                         to_value=float(self.range[1]))]
        elif self.range is not None and self.kind is int:
            d.integer_range = [IntegerRange(from_value=int(self.range[0]), to_value=int(self.range[1]))]
        if self.config_choices:  # not resolved against a config (with_config): in words
            d.additional_constraints = self.expected()
        elif self.choices:
            d.additional_constraints = "one of: " + ", ".join(self.choices)
        return d


def _rates() -> list[Param]:
    topics = {"imu": "/imu/data", "gps": "/gps/fix and /gps/aux/fix", "joint_states": "/joint_states",
              "motors_current": "/motors/current", "battery": "/battery", "ground_truth": "/ground_truth/odom"}
    defaults = {"imu": 100.0, "gps": 10.0, "joint_states": 50.0, "motors_current": 50.0, "battery": 10.0,
                "ground_truth": 50.0}
    out = [Param(f"rates.{k}", defaults[k], f"{t} rate, Hz of simulation time (0 = off)", (0.0, 1000.0), "Hz")
           for k, t in topics.items()]
    out.append(Param("rates.clock", 100.0, "/clock rate, Hz of simulation time (at most one per control period; "
                                           "0 = off)", (0.0, 1000.0), "Hz"))
    out.append(Param("rates.display", 2.0, "how often the scene for viewers is looked at, Hz of simulation time: "
                                           "/terrain/markers re-centred on the robot when it is half the fine "
                                           "square from the centre (at most twice a wall second), "
                                           "/ground_truth/path and /gps/path when they grew (0 = none of them)",
                     (0.0, 1000.0), "Hz"))
    return out


def _display() -> list[Param]:
    """The ground's window for viewers (polibot_sim.terrain.display.DisplayGrid).  The ranges never conflict
    (spacing <= fine half size <= half size) and bound the message: at most 100 fine cells a side, some 160,000
    triangles (11 MB)."""
    return [Param("display.spacing", 0.1, "/terrain/markers: the ground mesh's node spacing near the robot, m",
                  (0.05, 1.0), "m"),
            Param("display.fine_half_size", 2.0, "/terrain/markers: half size of the square around the robot "
                                                  "meshed at display.spacing, m (beyond, levels of 3 cells each "
                                                  "twice as long as the last level's)", (1.0, 5.0), "m"),
            Param("display.half_size", 50.0, "/terrain/markers: half size of the meshed window around the robot "
                                             "(clipped to the world), m", (10.0, 1000.0), "m")]


# Ranges: a pose within 10 km of the odom origin and a heading in [-pi, pi]; a geodetic origin on the earth's surface
# (ellipsoidal heights from the Dead Sea, -430 m, to above Everest); rates and the pace up to 1000 (the twin steps
# 100 periods a second, a rate above one per period gives one per period); time constants from one control period
# (10 ms) to an hour.
PARAMS: tuple[Param, ...] = (
    Param("config", "", "robot config file (YAML with value/unit/source leaves); empty = the bundled "
                        "config/polibot.yaml"),
    Param("terrain", "flat", "terrain: a 1-D terrain of polibot_sim.terrain.make_terrain (flat, strips, bump, "
                             "ditch, step, iso: the paper's 10 m ISO profile, slope), or iso_a .. iso_h: the ISO "
                             "8608 2-D field of that class, of any extent (a height field that follows the robot), "
                             "or vineyard: the shipped world config/worlds/vineyard.yaml"),
    Param("world", "", "a world YAML file (polibot_sim.terrain.vineyard: rows of posts, headlands, slopes, ISO "
                       "roughness, a PNG or GeoTIFF heightmap; its origin, if any, is the geodetic origin's default); "
                       "empty = the terrain parameter's ground; given, it stands for terrain"),
    Param("soil", FIRM_GROUND, "deformable soil under the belts (Bekker-Wong, polibot_sim.physics.soil): 'none' = "
                               "firm ground, or a soil named in the robot config's soils: section (ros2 param "
                               "describe lists them); the twin is built on it at start",
          choices=(FIRM_GROUND,), config_choices="soils"),
    Param("suspension", "unlocked", "suspension: 'unlocked' (swing arms free) or 'locked' (rigid)",
          choices=("unlocked", "locked")),
    Param("initial_pose.x", TRACK_START, "initial x of base_link in odom, m (the terrains place their features for a "
                                         f"start at {TRACK_START} m; on a 2-D world the default is the world's "
                                         "start)", (-1e4, 1e4), "m"),
    Param("initial_pose.y", 0.0, "initial y of base_link in odom, m (the 1-D terrains' height fields are 2 m wide "
                                 "about y = 0; a 2-D world has no such bound; its default there is the world's start)",
          (-1e4, 1e4), "m"),
    Param("initial_pose.yaw", 0.0, "initial heading, rad, ENU (0 = facing east, counter-clockwise positive; on a 2-D "
                                   "world the default is the world's start)", (-math.pi, math.pi), "rad"),
    Param("origin.latitude", None, "geodetic latitude of the odom/map origin, deg WGS84", (-90.0, 90.0), "deg"),
    Param("origin.longitude", None, "geodetic longitude of the odom/map origin, deg WGS84", (-180.0, 180.0), "deg"),
    Param("origin.altitude", None, "ellipsoidal height of the odom/map origin, m WGS84", (-500.0, 9000.0), "m"),
    Param("noise", True, "add the config's Gaussian sensor noise (false = exact physics values; encoders still "
                         "quantise)"),
    Param("seed", 0, "seed of the sensor noise generator", (0, 2**31 - 1)),
    *_rates(),
    Param("cmd_timeout", 0.5, "command watchdog, s (of the clock cmd_timeout_clock names): no /cmd_vel or "
                              "/motors/pwm for this long drives the motors to zero", (0.01, 3600.0), "s",
          runtime=True),
    Param("cmd_timeout_clock", "wall", "clock of the command watchdog: 'wall' (real time at any real_time_factor, "
                                       "as the robot's own watchdog) or 'sim' (simulation time)",
          choices=("wall", "sim")),
    Param("cmd_vel_stamped", False, "subscribe /cmd_vel as geometry_msgs/TwistStamped instead of Twist"),
    Param("speed_control", "servo", "how /cmd_vel drives the tracks: 'pi' = the robot's PI speed loop giving a PWM "
                                    "duty through the DC motor model; 'servo' = the twin's ideal sprocket speed servo",
          choices=SPEED_CONTROLS),
    Param("real_time_factor", 1.0, "simulation pace: 1 = wall clock, r > 0 = r times faster, 0 = as fast as "
                                   "possible", (0.0, 1000.0), runtime=True),
    Param("diagnostics_period", 5.0, "wall-clock seconds between real-time-factor log lines and /diagnostics "
                                     "messages", (0.01, 3600.0), "s", runtime=True),
    Param("drive_source", "commands", "what drives the sprockets: 'commands' (/cmd_vel, /motors/pwm) or "
                                      "'joint_states' (a replayed bag's encoder angles on drive_topic, following the "
                                      "replayed /clock)", choices=("commands", "joint_states")),
    Param("drive_topic", "/field/joint_states", "joint_states mode: the replayed sensor_msgs/JointState to follow",
          topic=True),
    Param("init_fix_topic", "/field/gps/fix", "joint_states mode: the replayed fixes; the first valid one (status "
                                              ">= 0) is the initial position and the geodetic origin", topic=True),
    Param("init_imu_topic", "/field/imu/data", "joint_states mode: the replayed IMU; its heading at the first valid "
                                               "fix is the initial heading", topic=True),
    Param("drive_timeout", 0.25, "joint_states mode: s of replayed clock past the newest encoder sample after which "
                                 "the sprockets are stopped rather than waited for", (0.01, 3600.0), "s"),
    *_display(),
)
BY_NAME = {p.name: p for p in PARAMS}
_CONFIG_NAMES = {"soils": soil_names}  # config_choices: the names a config section gives


def with_config(params, cfg) -> tuple[Param, ...]:
    """*params* with the choices robot config *cfg* gives filled in (the soil: 'none' and the names of its soils:
    section), as the node declares and checks them."""
    return tuple(replace(p, choices=(*p.choices, *_CONFIG_NAMES[p.config_choices](cfg)), config_choices="")
                 if p.config_choices else p for p in params)


def check(name: str, value, by_name: dict | None = None) -> str | None:
    """Why *value* is not allowed for parameter *name* (None when it is): the one check, at start and run time.
    *by_name*: the parameters as the node declared them (:func:`with_config`), else :data:`BY_NAME` (where a
    choice a config gives is not known yet: any string passes)."""
    p = (BY_NAME if by_name is None else by_name).get(name)
    if p is None:
        return None
    return _check(p, value)


def _check(p: Param, value) -> str | None:
    name = p.name
    if p.kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        ok = ok and (p.range is None or p.range[0] <= value <= p.range[1])
    elif p.kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
        ok = ok and (p.range is None or p.range[0] <= value <= p.range[1])
    else:
        ok = isinstance(value, p.kind) and (p.config_choices or not p.choices or value in p.choices)
        ok = ok and (not p.topic or _topic_ok(value))
    return None if ok else f"parameter {name} = {value!r}; expected {p.expected()}"


def _topic_ok(name: str) -> bool:
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_topic_name import validate_topic_name
    try:
        return validate_topic_name(name)
    except InvalidTopicNameException:
        return False


def declare(node, params=PARAMS, defaults: dict | None = None) -> dict:
    """Declare *params* on *node* (their descriptors, the overrides of --ros-args / a params file) and return the
    values, floats as floats; a bad value is a UserError with :func:`check`'s words."""
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    from ..errors import UserError
    out = {}
    for p in params:
        default = float((defaults or {})[p.name]) if p.default is None else p.default
        try:
            value = node.declare_parameter(p.name, default, p.descriptor()).value
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:  # rclpy's own range/type test
            # the override rclpy refused (rclpy keeps the --ros-args values there and has no public getter)
            given = getattr(node, "_parameter_overrides", {}).get(p.name)
            raise UserError(_check(p, given.value) if given is not None and _check(p, given.value)
                            else f"parameter {p.name}: {exc}; expected {p.expected()}") from None
        if (why := _check(p, value)) is not None:
            raise UserError(why)
        out[p.name] = float(value) if p.kind is float else value
    return out


def undeclared(node, known) -> list[str]:
    """One line for each parameter given at start (--ros-args -p, a params file) that *node* did not declare: rclpy
    drops it silently (``-p initial_pose:=[1e308,0,0]`` set nothing), as ``ros2 param set`` would refuse it."""
    import difflib
    lines = []
    for name in sorted(getattr(node, "_parameter_overrides", {})):
        if node.has_parameter(name):
            continue
        close = difflib.get_close_matches(name, list(known), n=3, cutoff=0.6)
        close += [k for k in known if k.startswith(name + ".") and k not in close][:3]
        lines.append(f"parameter {name} is not a parameter of the {node.get_name()} node: ignored"
                     + (f" (did you mean {', '.join(close)}?)" if close else f" (its parameters: {', '.join(known)})"))
    return lines


def _yaml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"' if v == "" else v
    return repr(v)


def params_yaml(defaults: dict) -> str:
    """config/simulator.yaml: every parameter with its default and, as a comment, its description and range."""
    lines = ["# Parameters of the simulator node, generated from polibot_sim/nodes/sim_params.py; do not edit, run",
             "#   python -m polibot_sim.nodes.sim_params > config/simulator.yaml",
             "# [...] = what a value must be; rt = settable at run time (set_parameters).  Use:",
             "#   python -m polibot_sim.nodes.simulator --ros-args --params-file config/simulator.yaml",
             "simulator:", "  ros__parameters:"]
    group = None
    for p in PARAMS:
        head, _, leaf = p.name.rpartition(".")
        if head and head != group:
            lines.append(f"    {head}:")
        group = head or None
        indent = "      " if head else "    "
        value = defaults[p.name] if p.default is None else p.default
        extra = [p.expected()] if (p.range or p.choices) else []
        extra += ["rt"] if p.runtime else []
        note = f" [{'; '.join(extra)}]" if extra else ""
        lines.append(f"{indent}{leaf}: {_yaml_value(value)}  # {p.description}{note}")
    return "\n".join(lines) + "\n"


def bundled_defaults() -> dict:
    """The defaults that come from the bundled robot config (the geodetic origin)."""
    from ..config import load_config
    return dict(zip(("origin.latitude", "origin.longitude", "origin.altitude"),
                    (float(x) for x in load_config(None)["sensors.geodetic_origin"])))


if __name__ == "__main__":
    print(params_yaml(bundled_defaults()), end="")
