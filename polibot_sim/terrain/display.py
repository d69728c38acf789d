"""What a viewer shows of a :class:`~polibot_sim.terrain.world.World`: the ground as a triangle mesh around the robot,
the posts, the rows.  Pure numpy; the simulator node turns it into a latched ``visualization_msgs/MarkerArray``
(:mod:`polibot_sim.nodes.terrain_display`).

**The window.**  A field of 100 m sampled at 0.1 m everywhere is a million triangles (72 MB as a TRIANGLE_LIST, whose
points are 3 doubles per corner).  The mesh is a tensor-product grid around a centre instead: nodes every
``spacing`` inside the fine square of half size ``fine_half``, then each cell ``growth`` times longer than the one
before out to ``half_size`` (clipped to the world's bounds).  With the defaults (0.1 m, 2 m, 1.25, 50 m) that is
83 nodes a side, 13,448 triangles, 0.97 MB; the cells 5 m from the centre are 0.75 m long, 20 m away 4.4 m.  The
centre snaps to the ``spacing`` lattice, so the fine nodes of two windows are the same points and a re-centred
window changes nothing near the robot.  Every node lies on the ground (``World.z`` there); between nodes the mesh
is linear, so it departs from the ground by at most (1/8) |d^2 z / ds^2| h^2 along a cell edge of length h.

**Posts and rows.**  A post is a cylinder standing on the ground at its foot.  A row is a run of posts consecutive in
``World.posts`` and no further apart than :data:`ROW_GAP` times the median spacing of consecutive posts: a world
lists its posts row by row (:mod:`polibot_sim.terrain.vineyard`), so the jump from the end of one row to the start of
the next is not drawn.

**Today's 1-D terrains** (:func:`polibot_sim.terrain.make_terrain`) show through :func:`terrain_world`: the profile
extruded across the 2 m wide strip of its height field (or the +-20 m of its plane).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .world import Post, World

ROW_GAP = 1.5  # consecutive posts further apart than this many median spacings start a new row
STRIP_HALF_WIDTH = 1.0  # m: a 1-D terrain's height field spans y in [-1, 1] (terrains._hfield_terrain's width 2)
PLANE_HALF_WIDTH = 20.0  # m: a 1-D terrain's plane (terrains._plane: size 60 x 20)


@dataclass(frozen=True)
class DisplayGrid:
    """How finely the ground is drawn: ``spacing`` within ``fine_half`` of the centre, cells ``growth`` times longer
    each beyond, out to ``half_size`` (m)."""

    spacing: float = 0.1
    fine_half: float = 2.0
    half_size: float = 50.0
    growth: float = 1.25

    def __post_init__(self):
        if not (self.spacing > 0 and self.fine_half >= self.spacing and self.half_size >= self.fine_half
                and self.growth >= 1.0):
            raise ValueError(f"display grid {self}: needs spacing > 0, spacing <= fine_half <= half_size and "
                             f"growth >= 1")

    def offsets(self) -> np.ndarray:
        """The node offsets >= 0 from the centre along one axis, increasing, the last exactly ``half_size``."""
        n_fine = int(math.floor(self.fine_half / self.spacing + 1e-9))
        out = list(self.spacing * np.arange(n_fine + 1))
        step = self.spacing
        while out[-1] < self.half_size - 1e-9:
            step *= self.growth
            out.append(min(out[-1] + step, self.half_size))
        return np.array(out)


@dataclass(frozen=True)
class Mesh:
    """A ground mesh: grid nodes (world frame) and triangles over them, counter-clockwise seen from above."""

    xs: np.ndarray  # (nx,) node x, increasing
    ys: np.ndarray  # (ny,) node y, increasing
    vertices: np.ndarray  # (nx * ny, 3): node (i, j) at i * ny + j
    triangles: np.ndarray  # (m, 3) indices into vertices
    centre: tuple[float, float]

    @property
    def corners(self) -> np.ndarray:
        """(m, 3, 3): each triangle's three corners, as a TRIANGLE_LIST marker lists them."""
        return self.vertices[self.triangles]


def snap(centre, spacing: float) -> tuple[float, float]:
    """*centre* (x, y) moved to the nearest node of the *spacing* lattice."""
    return tuple(float(spacing * round(c / spacing)) for c in centre[:2])


def _axis(c: float, offsets: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Nodes ``c -+ offsets`` within [lo, hi] (the bounds themselves added where the window reaches past them)."""
    nodes = np.concatenate([c - offsets[:0:-1], c + offsets])
    inside = nodes[(nodes > lo) & (nodes < hi)]
    ends = [lo] if nodes[0] <= lo else []
    return np.concatenate([ends, inside, [hi] if nodes[-1] >= hi else []])


def terrain_mesh(world: World, centre, grid: DisplayGrid = DisplayGrid()) -> Mesh:
    """The ground of *world* around *centre* (x, y; snapped to the grid's lattice) as a :class:`Mesh`; a window
    that misses the world's bounds gives no triangles."""
    cx, cy = snap(centre, grid.spacing)
    off = grid.offsets()
    x0, x1, y0, y1 = world.bounds if world.bounds is not None else (-math.inf, math.inf, -math.inf, math.inf)
    xs, ys = _axis(cx, off, x0, x1), _axis(cy, off, y0, y1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    verts = np.stack([X.ravel(), Y.ravel(), world.z(X, Y).ravel()], axis=1)
    nx, ny = len(xs), len(ys)
    if nx < 2 or ny < 2:
        return Mesh(xs, ys, verts, np.zeros((0, 3), dtype=np.int64), (cx, cy))
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    a = (i * ny + j).ravel()
    b, c, d = a + ny, a + ny + 1, a + 1  # (i+1, j), (i+1, j+1), (i, j+1)
    tris = np.stack([np.stack([a, b, c], 1), np.stack([a, c, d], 1)], axis=1).reshape(-1, 3)
    return Mesh(xs, ys, verts, tris, (cx, cy))


def height_on_triangles(corners: np.ndarray, x, y) -> np.ndarray:
    """The height of the mesh given by its triangles' *corners* (m, 3, 3) at points (x, y) (linear within the
    triangle that holds each point; NaN outside them all)."""
    x, y = np.broadcast_arrays(np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float)))
    p = np.stack([x.ravel(), y.ravel()], axis=1)
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    v0, v1 = b[:, :2] - a[:, :2], c[:, :2] - a[:, :2]
    det = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
    out = np.full(len(p), np.nan)
    for k, q in enumerate(p):
        w = q - a[:, :2]
        u = (w[:, 0] * v1[:, 1] - w[:, 1] * v1[:, 0]) / det
        v = (v0[:, 0] * w[:, 1] - v0[:, 1] * w[:, 0]) / det
        hit = np.flatnonzero((u >= -1e-12) & (v >= -1e-12) & (u + v <= 1 + 1e-12))
        if len(hit):
            t = hit[0]
            out[k] = a[t, 2] + u[t] * (b[t, 2] - a[t, 2]) + v[t] * (c[t, 2] - a[t, 2])
    return out.reshape(x.shape)


@dataclass(frozen=True)
class PostShape:
    """A post as drawn: a vertical cylinder centred at ``centre`` (its foot on the ground)."""

    centre: tuple[float, float, float]
    radius: float
    height: float


def post_shapes(world: World) -> list[PostShape]:
    posts = world.posts
    if not posts:
        return []
    foot = world.z(np.array([p.x for p in posts]), np.array([p.y for p in posts]))
    return [PostShape((p.x, p.y, float(z) + p.height / 2), p.radius, p.height) for p, z in zip(posts, foot)]


def rows(world: World) -> list[np.ndarray]:
    """The rows of *world*'s posts: each a (k, 3) polyline through its posts' tops (k >= 2)."""
    posts: tuple[Post, ...] = world.posts
    if len(posts) < 2:
        return []
    top = np.array([(s.centre[0], s.centre[1], s.centre[2] + s.height / 2) for s in post_shapes(world)])
    gaps = np.hypot(*np.diff(top[:, :2], axis=0).T)
    breaks = np.flatnonzero(gaps > ROW_GAP * np.median(gaps)) + 1
    return [r for r in np.split(top, breaks) if len(r) >= 2]


def terrain_world(terrain) -> World:
    """A 1-D :class:`~polibot_sim.terrain.terrains.Terrain` as a World: ``height(x)`` across the strip its height
    field covers (a terrain of planes and boxes: across its plane), over its profile's x range."""
    if terrain.profile_x is None:  # the slope: a plane
        bounds = (-60.0, 60.0, -PLANE_HALF_WIDTH, PLANE_HALF_WIDTH)
    else:
        half = STRIP_HALF_WIDTH if "hfield" in terrain.geoms else PLANE_HALF_WIDTH
        lo, hi = float(terrain.profile_x[0]), float(terrain.profile_x[-1])
        bounds = (max(lo, -60.0), min(hi, 60.0), -half, half)
    return World(terrain.name, terrain.description, lambda x, y: terrain.height(x) + 0.0 * np.asarray(y),
                 resolution=0.04, bounds=bounds)
