"""The options ``validate``, ``diagnose`` and ``fit`` share for reading real robots' bags (``--remap``,
``--profile``; see :mod:`polibot_sim.bags.profile`)."""
from __future__ import annotations

import argparse


def add_bag_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--remap", action="append", default=[], metavar="FROM:=TO",
                   help="the bag's name for a topic or sprocket joint, ROS remapping syntax, repeatable "
                        "(e.g. /imu/data:=/xsens/imu, left_sprocket_joint:=left_wheel_joint)")
    p.add_argument("--profile", default=None, metavar="FILE",
                   help="bag profile YAML: remap, frames, units (the command line's --remap options win)")


def bag_profile(args):
    """The :class:`~polibot_sim.bags.profile.BagProfile` of the parsed options (UserError on a bad one)."""
    from .bags.profile import make_profile
    return make_profile(getattr(args, "profile", None), getattr(args, "remap", None))
