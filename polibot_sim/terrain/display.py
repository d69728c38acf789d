"""What a viewer shows of a :class:`~polibot_sim.terrain.world.World`: the ground as a triangle mesh around the robot,
the posts, the rows.  Pure numpy; the simulator node turns it into a latched ``visualization_msgs/MarkerArray``
(:mod:`polibot_sim.nodes.terrain_display`).

**The window.**  A field of 100 m sampled at 0.1 m everywhere is a million triangles (72 MB as a TRIANGLE_LIST, whose
points are 3 doubles per corner).  The mesh is a tensor-product grid around a centre instead, in levels as a
geometry clipmap's (Losasso and Hoppe, 2004): nodes every ``spacing`` out to ``fine_half`` from the centre, then
``cells_per_level`` cells of twice the spacing, then of four times, ... out to ``half_size`` (clipped to the world's
bounds); every node of a level lies on its own lattice (a multiple of its spacing; a level runs on by a cell where
needed to end on the next level's lattice).  With the defaults (0.1 m, 2 m, 3 cells, 50 m) that is about 89 nodes
a side, 15,500 triangles, 1.1 MB.  So two windows round two centres share most of their nodes: the fine ones near
the robot are the same points (a re-centred window changes nothing there), and :class:`MeshCache` evaluates
``World.z`` only at the nodes it has not seen (``z`` of a 2-D ISO field costs some 0.1 ms a point).  Every node
lies on the ground; between nodes the mesh is linear, so it departs from the ground by at most about
(1/8) |d^2 z / ds^2| h^2 along a cell edge of length h.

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
    """How finely the ground is drawn: ``spacing`` within ``fine_half`` of the centre, then levels of
    ``cells_per_level`` cells each twice as long as the level before, out to ``half_size`` (m)."""

    spacing: float = 0.1
    fine_half: float = 2.0
    half_size: float = 50.0
    cells_per_level: int = 3

    def __post_init__(self):
        if not (self.spacing > 0 and self.fine_half >= self.spacing and self.half_size >= self.fine_half
                and self.cells_per_level >= 1):
            raise ValueError(f"display grid {self}: needs spacing > 0, spacing <= fine_half <= half_size and "
                             f"cells_per_level >= 1")

    def nodes(self, c: int) -> np.ndarray:
        """The nodes of one axis about lattice node *c*, increasing, in units of ``spacing`` (integers)."""
        out = [c]
        for sign in (1, -1):
            x, step, reach = c, 1, self.fine_half / self.spacing
            far = self.half_size / self.spacing
            while abs(x - c) < far:
                if abs(x - c) >= reach and x % (2 * step) == 0:  # this level is done, on the next one's lattice
                    step *= 2
                    reach = abs(x - c) + self.cells_per_level * step
                x += sign * step
                out.append(x)
        return np.unique(np.array(out, dtype=np.int64))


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


def snap(centre, spacing: float) -> tuple[int, int]:
    """*centre* (x, y) as the nearest node of the *spacing* lattice (integers, in units of *spacing*)."""
    return tuple(int(round(c / spacing)) for c in centre[:2])


def _axis(nodes: np.ndarray, spacing: float, lo: float, hi: float) -> tuple[np.ndarray, list]:
    """(coordinates m, lattice keys) of one axis: the lattice *nodes* within (lo, hi), and a bound itself (key None)
    where the window reaches past it."""
    x = nodes * spacing
    inside = (x > lo) & (x < hi)
    keys = nodes[inside].tolist()
    coords = [x[inside]]
    if x[0] <= lo:
        coords, keys = [[lo], *coords], [None, *keys]
    if x[-1] >= hi:
        coords, keys = [*coords, [hi]], [*keys, None]
    return np.concatenate(coords).astype(float), keys


class MeshCache:
    """``World.z`` at the lattice nodes of the newest window (keys: integer node indices), for one world and spacing.

    Only the newest window's nodes are kept: a re-centred window shares most of its nodes with the window before
    (the robot has moved half the fine square), so that is what saves the evaluations, and the cache stays one
    window's size however far the robot drives (keeping every node ever seen grew with the ground covered: some
    200 bytes a node, 60 MB over the vineyard, the soak's RSS rising by 20 MiB per 10 minutes)."""

    def __init__(self, world: World, grid: DisplayGrid):
        self.world, self.grid = world, grid
        self.z: dict[tuple[int, int], float] = {}
        self.evaluated = 0  # points World.z was asked for, in all

    def heights(self, X: np.ndarray, Y: np.ndarray, exact_x: np.ndarray, exact_y: np.ndarray) -> np.ndarray:
        """z at the nodes (X[i], Y[j]) (m), from the cache where the node is on the lattice on both axes
        (*exact_x*, *exact_y*: the lattice indices, or None for a bound); the cache then holds these nodes only."""
        out = np.empty((len(X), len(Y)))
        todo = []
        kept: dict[tuple[int, int], float] = {}
        old = self.z
        for i, kx in enumerate(exact_x):
            for j, ky in enumerate(exact_y):
                v = old.get((kx, ky)) if kx is not None and ky is not None else None
                if v is None:
                    todo.append((i, j))
                else:
                    out[i, j] = kept[(kx, ky)] = v
        if todo:
            ii, jj = np.array(todo).T
            z = self.world.z(X[ii], Y[jj])
            out[ii, jj] = z
            self.evaluated += len(todo)
            for i, j, v in zip(ii.tolist(), jj.tolist(), z.tolist()):
                if exact_x[i] is not None and exact_y[j] is not None:
                    kept[(exact_x[i], exact_y[j])] = v
        self.z = kept
        return out

    def mesh(self, centre) -> Mesh:
        return terrain_mesh(self.world, centre, self.grid, cache=self)


def terrain_mesh(world: World, centre, grid: DisplayGrid = DisplayGrid(), cache: MeshCache | None = None) -> Mesh:
    """The ground of *world* around *centre* (x, y; snapped to the grid's lattice) as a :class:`Mesh`; a window
    that misses the world's bounds gives no triangles.  *cache*: where heights already evaluated are kept."""
    s = grid.spacing
    cx, cy = snap(centre, s)
    x0, x1, y0, y1 = world.bounds if world.bounds is not None else (-math.inf, math.inf, -math.inf, math.inf)
    xs, kx = _axis(grid.nodes(cx), s, x0, x1)
    ys, ky = _axis(grid.nodes(cy), s, y0, y1)
    if cache is not None:
        Z = cache.heights(xs, ys, kx, ky)
    else:
        Z = world.z(*np.meshgrid(xs, ys, indexing="ij"))
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    verts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    nx, ny = len(xs), len(ys)
    if nx < 2 or ny < 2:
        return Mesh(xs, ys, verts, np.zeros((0, 3), dtype=np.int64), (cx * s, cy * s))
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    a = (i * ny + j).ravel()
    b, c, d = a + ny, a + ny + 1, a + 1  # (i+1, j), (i+1, j+1), (i, j+1)
    tris = np.stack([np.stack([a, b, c], 1), np.stack([a, c, d], 1)], axis=1).reshape(-1, 3)
    return Mesh(xs, ys, verts, tris, (cx * s, cy * s))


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
