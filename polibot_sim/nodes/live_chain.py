"""The live validation chain as one launch: what ``launch/live_validation.launch.py`` starts, as plain records.

    ros2 launch polibot_sim live_validation.launch.py bag:=asphalt_turns
    ros2 launch polibot_sim live_validation.launch.py bag:=/data/runs/straight rate:=2.0 output:=/tmp/live.json

Three nodes in one ROS graph: ``replay`` publishes the bag under ``/field`` with its /clock once the simulator and
the validator have matched (``wait_for``: no guessed delay), the ``simulator`` follows its encoders
(``drive_source:=joint_states``, noise off), the ``validator`` compares the two and writes ``output``; when the
validator exits the launch shuts down.  ``bag`` is a path or the name of a bag installed in the package's share
folder (:func:`polibot_sim.bags.installed.resolve_bag`).  This module has no launch import: the launch file maps
each :class:`NodeSpec` to a ``launch_ros`` Node, and the tests read the specs without a ROS install.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..bags.installed import resolve_bag
from ..errors import UserError

PREFIX = "/field"
WAIT_FOR = f"{PREFIX}/gps/fix=2,{PREFIX}/imu/data=2,{PREFIX}/joint_states=1,/clock=1"  # as test_live_chain
ARGUMENTS = {  # name: (default, description)
    "bag": ("asphalt_turns", "the field bag: a path, or the name of a bag installed with the package "
                             "(share/polibot_sim/bags: asphalt_turns, bump_0.25, circle_r30, strips_0.1, strips_0.2)"),
    "rate": ("3.0", "replay speed (1 = the bag's real time); the simulator follows the replayed clock"),
    "output": ("live_metrics.json", "the validator's JSON of the final E, E_p, E_psi (relative: to the current "
                                    "directory)"),
    "terrain": ("flat", "the simulator's terrain (as the bag was driven on)"),
    "end_timeout": ("3.0", "validator: wall s without a measured message after which the run is over"),
}


@dataclass(frozen=True)
class NodeSpec:
    executable: str
    parameters: dict = field(default_factory=dict)


def _number(name: str, text: str, lo: float) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not v >= lo or v == float("inf"):
        raise UserError(f"{name}:={text!r}; expected a finite number >= {lo:g}")
    return v


def chain_nodes(args: dict, share: str | Path | None = None) -> list[NodeSpec]:
    """The three nodes for launch arguments *args* (strings, as a launch gives them; missing ones take their
    defaults); *share*: the package's share folder (the launch file's ``get_package_share_directory``)."""
    a = {k: str(args.get(k, d)) for k, (d, _) in ARGUMENTS.items()}
    bag = resolve_bag(a["bag"], share)
    rate = _number("rate", a["rate"], 0.0)
    end = _number("end_timeout", a["end_timeout"], 0.01)
    output = str(Path(a["output"]).expanduser().resolve())
    return [
        NodeSpec("validator", {"output": output, "end_timeout": end}),
        NodeSpec("simulator", {"drive_source": "joint_states", "noise": False, "terrain": a["terrain"]}),
        NodeSpec("replay", {"bag": str(bag), "prefix": PREFIX, "rate": rate, "wait_for": WAIT_FOR}),
    ]
