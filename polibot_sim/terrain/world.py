"""2-D worlds: a ground z(x, y) of any extent, posts standing on it, where the robot starts, where on the earth.

A :class:`World` is the contract between the terrain generators (built-in 2-D fields here, vineyard worlds from a
YAML, heightmaps from a file), the physics (``polibot_sim.terrain.window`` samples ``height`` into a MuJoCo height
field re-centred on the robot as it drives) and the viewers (which call ``height`` on a grid).  ``height`` is
vectorised (numpy arrays of x and y in, an array of z of their broadcast shape out), in metres in the world (odom)
frame, deterministic: the same (x, y) gives the same z whatever else is asked with it, so two windows over one
place are the same ground.

Built-in worlds (:func:`make_world`): ``flat``, ``slope`` (a grade along x and a cross-slope along y), ``iso``
and ``iso_a`` .. ``iso_h`` (ISO 8608 2-D isotropic, :mod:`.iso2d`), ``coherent`` (left and right ISO profiles
with a coherence, as Chrono's RandomSurfaceTerrain), ``profile`` (any 1-D terrain of
:func:`polibot_sim.terrain.make_terrain` extruded along y).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import TerrainError


@dataclass(frozen=True)
class Post:
    """A vine-row post: a vertical cylinder standing on the ground (its foot at the ground's height at (x, y))."""
    x: float
    y: float
    radius: float
    height: float


@dataclass(frozen=True)
class World:
    name: str
    description: str
    height: Callable[[np.ndarray, np.ndarray], np.ndarray]  # z(x, y) in the world (odom) frame, vectorised, metres
    resolution: float  # the finest horizontal feature worth sampling, m (the window's grid spacing)
    bounds: tuple[float, float, float, float] | None = None  # xmin, xmax, ymin, ymax; None: unbounded
    posts: tuple[Post, ...] = ()
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x, y, yaw of base_link at the start
    origin_geodetic: tuple[float, float, float] | None = None  # lat, lon, alt of world (0, 0, 0); None: config's
    mu: float = 0.9

    def z(self, x, y) -> np.ndarray:
        """``height`` on arrays (any broadcastable shapes), as float64."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return np.asarray(self.height(x, y), dtype=float)

    def grid(self, xs, ys) -> np.ndarray:
        """``height`` on the lattice xs x ys: an array (len(ys), len(xs)), rows along y.  Through the height
        function's own ``grid`` when it has one (the ISO 2-D field: one matrix product, ~50x faster than 3072 waves
        a point), else on a meshgrid."""
        xs, ys = np.asarray(xs, dtype=float).ravel(), np.asarray(ys, dtype=float).ravel()
        g = getattr(self.height, "grid", None)
        if g is not None:
            return np.asarray(g(xs, ys), dtype=float).reshape(len(ys), len(xs))
        X, Y = np.meshgrid(xs, ys)
        return self.z(X, Y)

    def inside(self, x, y) -> np.ndarray:
        """Whether (x, y) lies on the world (always, for an unbounded one)."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        if self.bounds is None:
            return np.ones(x.shape, dtype=bool)
        x0, x1, y0, y1 = self.bounds
        return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


def world_names() -> list[str]:
    from . import worlds2d
    return list(worlds2d.WORLDS) + [f"iso_{c}" for c in "abcdefgh"]


def make_world(name: str, **params) -> World:
    """A built-in 2-D world by name; ``iso_f`` style names pick the ISO class of ``iso``."""
    from . import worlds2d
    key = str(name).lower()
    if key.startswith("iso_") and len(key) == 5:
        params.setdefault("iso_class", key[-1].upper())
        key = "iso"
    if key not in worlds2d.WORLDS:
        raise TerrainError(f"unknown world '{name}'; expected one of {', '.join(world_names())}")
    try:
        return worlds2d.WORLDS[key](**params)
    except TypeError as exc:
        raise TerrainError(f"world '{name}': bad parameters {params}: {exc}") from None


LIVE_WORLDS = tuple(f"iso_{c}" for c in "abcdefgh")  # the simulator's terrain names that are 2-D worlds


def live_ground(name: str):
    """What the simulator node's ``terrain`` names: a 2-D :class:`World` for ``iso_a`` .. ``iso_h`` (the ISO 8608
    2-D field, no edge), else the name of a 1-D terrain for :func:`polibot_sim.terrain.make_terrain` (``iso`` stays
    the paper's 10 m profile)."""
    key = str(name).lower()
    return make_world(key) if key in LIVE_WORLDS else name


def with_start(world: World, x: float | None = None, y: float | None = None, yaw: float | None = None) -> World:
    """*world* starting at (x, y, yaw); None keeps the world's own coordinate."""
    from dataclasses import replace
    sx, sy, syaw = world.start
    return replace(world, start=(sx if x is None else float(x), sy if y is None else float(y),
                                 syaw if yaw is None else float(yaw)))
