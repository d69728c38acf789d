"""Terrains: flat, rigid strips, sinusoidal bump, ditch, step, ISO 8608 profile, slope.

Each builder returns a :class:`Terrain`: the MJCF of the ground (assets and
world geoms), the exact height profile ``height(x)`` (the ground is extruded
along y: the paper runs Section 4 in half-vehicle mode), where the robot
starts, and facts worth printing (e.g. the ISO profile's band and RMS).
"""
from .terrains import TERRAINS, Terrain, make_terrain, terrain_names
from .iso8608 import ISO_CLASSES, iso_profile

__all__ = ["TERRAINS", "Terrain", "make_terrain", "terrain_names", "ISO_CLASSES", "iso_profile"]
