"""A MuJoCo height field that follows the robot over a :class:`~.world.World` of any extent.

The world's ground is sampled on one global lattice, (i dx, j dx) with dx the world's ``resolution``, in square
tiles of :data:`TILE` samples computed on first use from the world's height function alone (a tile is a pure
function of its index: the same numbers whichever window asks) and kept in a cache of a few windows' worth
(:class:`Lattice`, shared by every window over one world).  A :class:`HeightWindow` is one MuJoCo ``hfield`` of n x
n samples (n = 2 h + 1) centred on a lattice point: its data are the lattice block around the centre, its geom sits
at the centre.  When the robot's hull is more than ``recentre`` metres from the centre along x or y, the Twin asks
the window to re-centre between two control periods: the centre moves to the lattice point nearest the hull, the
block is copied from the tiles into ``model.hfield_data`` and the geom moves with ``model.geom_pos``.  Because the
centre is a lattice point and the data are the lattice's own samples, the surface under the robot is the same before
and after: the same heights at the same world points, to the float32 rounding of MuJoCo's samples (each window's
height range is its own relief plus :data:`RANGE_PAD`, with the field's bounding box set to it, so the box stays
below the hull: about 1e-8 m).
"""
from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass

import mujoco
import numpy as np

from ..errors import TerrainError
from ..limits import MAX_WINDOW_SAMPLES, MAX_WINDOW_TILES
from ..model.world_geoms import refit_world_tree
from .terrains import Terrain
from .world import World

TILE = 32  # lattice samples per tile side
MAX_TILES = MAX_WINDOW_TILES  # tiles kept at most (32 x 32 float64: 8 KiB each, 16 MiB in all)
WINDOWS_KEPT = 6  # windows' worth of tiles a lattice keeps by default (the robot's neighbourhood, not the world)
MAX_SAMPLES = MAX_WINDOW_SAMPLES  # window samples per side at most (the field's data: 1 MiB of float32)
HALF = 4.0  # m: the window's half side (8 m x 8 m)
RECENTRE = 1.5  # m: the hull's distance from the centre (along x or y) beyond which the window re-centres
RANGE_PAD = 0.02  # m: the height field's range beyond the window's lowest and highest samples
BASE_DEPTH = 0.1  # m: the height field's base below its lowest sample
FOOTPRINT = (0.65, 0.65, 0.37)  # m: base_link to the belt's front and rear, half the outer track width


@dataclass(frozen=True)
class WindowSpec:
    half: float = HALF  # m
    recentre: float = RECENTRE  # m


def tiles_kept(dx: float, spec: WindowSpec = WindowSpec(), tile: int = TILE) -> int:
    """The tiles a lattice keeps by default: :data:`WINDOWS_KEPT` windows' worth (a window of n samples a side
    touches up to ceil(n / tile) + 1 tiles a side), at most :data:`MAX_TILES`.  Bounded by the window, not by the
    ground covered: a cache as large as MAX_TILES filled for as long as the robot found new ground (16 MiB over the
    vineyard's 2002 tiles, the soak's RSS rising all the while); a tile evicted costs some 2.4 ms when met again."""
    n = 2 * int(round(spec.half / dx)) + 1
    side = -(-n // int(tile)) + 1
    return max(1, min(MAX_TILES, WINDOWS_KEPT * side * side))


class Lattice:
    """The world's heights on the lattice (i dx, j dx), tile by tile, the newest *max_tiles* cached (default:
    :func:`tiles_kept`); *spec*: the windows' size."""

    def __init__(self, world: World, spec: WindowSpec = WindowSpec(), tile: int = TILE, max_tiles: int | None = None):
        self.world = world
        self.spec = spec
        self.dx = float(world.resolution)
        self.tile = int(tile)
        self.max_tiles = int(max_tiles) if max_tiles is not None else tiles_kept(self.dx, spec, self.tile)
        self._tiles: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
        self._block = getattr(world.height, "block", None)
        self._grid = getattr(world.height, "grid", None)
        self.computed = 0  # tiles computed so far
        self.seconds = 0.0  # spent computing them

    def _tile(self, ti: int, tj: int) -> np.ndarray:
        key = (ti, tj)
        t = self._tiles.get(key)
        if t is not None:
            self._tiles.move_to_end(key)
            return t
        t0 = time.perf_counter()
        T, dx = self.tile, self.dx
        xs = (ti * T + np.arange(T)) * dx
        ys = (tj * T + np.arange(T)) * dx
        if self._block is not None:
            t = np.asarray(self._block(xs[0], ys[0], T, dx), dtype=float)
        elif self._grid is not None:
            t = np.asarray(self._grid(xs, ys), dtype=float)
        else:
            X, Y = np.meshgrid(xs, ys)
            t = np.asarray(self.world.height(X, Y), dtype=float)
        if t.shape != (T, T) or not np.isfinite(t).all():
            raise TerrainError(f"world '{self.world.name}': its height function gave {t.shape} values (or a NaN) for "
                               f"a {T} x {T} block near x {xs[0]:g}, y {ys[0]:g} m; expected finite heights")
        t = np.ascontiguousarray(t)
        t.flags.writeable = False
        self._tiles[key] = t
        if len(self._tiles) > self.max_tiles:
            self._tiles.popitem(last=False)
        self.computed += 1
        self.seconds += time.perf_counter() - t0
        return t

    def block(self, i0: int, j0: int, ni: int, nj: int) -> np.ndarray:
        """Heights at i0 .. i0 + ni - 1 (x), j0 .. j0 + nj - 1 (y): an array (nj, ni), rows along y."""
        T = self.tile
        out = np.empty((nj, ni))
        for tj in range(j0 // T, (j0 + nj - 1) // T + 1):
            ya, yb = max(j0, tj * T), min(j0 + nj, (tj + 1) * T)
            for ti in range(i0 // T, (i0 + ni - 1) // T + 1):
                xa, xb = max(i0, ti * T), min(i0 + ni, (ti + 1) * T)
                out[ya - j0:yb - j0, xa - i0:xb - i0] = self._tile(ti, tj)[ya - tj * T:yb - tj * T,
                                                                           xa - ti * T:xb - ti * T]
        return out

    def height(self, x, y) -> np.ndarray:
        """The lattice's surface at (x, y) as MuJoCo's height field makes it: each cell split into two triangles
        along its diagonal from (i, j) to (i + 1, j + 1), linear on each."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        u, v = x.ravel() / self.dx, y.ravel() / self.dx
        i, j = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
        a, c = u - i, v - j
        out = np.empty(u.shape)
        if u.size == 0:
            return out.reshape(x.shape)
        for k in np.array_split(np.arange(u.size), max(1, u.size // 4096)):
            i0, j0 = int(i[k].min()), int(j[k].min())
            b = self.block(i0, j0, int(i[k].max()) - i0 + 2, int(j[k].max()) - j0 + 2)
            ii, jj = i[k] - i0, j[k] - j0
            z00, z10, z01, z11 = b[jj, ii], b[jj, ii + 1], b[jj + 1, ii], b[jj + 1, ii + 1]
            ak, ck = a[k], c[k]
            # lower-right triangle (0,0)-(1,0)-(1,1) where a >= c, else upper-left (0,0)-(1,1)-(0,1)
            out[k] = np.where(ak >= ck, z00 + ak * (z10 - z00) + ck * (z11 - z10),
                              z00 + ck * (z01 - z00) + ak * (z11 - z01))
        return out.reshape(x.shape)


def window_samples(dx: float, half: float = HALF) -> int:
    """The window's samples per side (odd) at *dx*; a TerrainError past :data:`MAX_SAMPLES`."""
    h = int(round(half / dx))
    if 2 * h + 1 > MAX_SAMPLES:
        raise TerrainError(f"a {2 * half:g} m window at resolution {dx:g} m needs {2 * h + 1} samples a side; "
                           f"at most {MAX_SAMPLES} (resolution >= {2 * half / (MAX_SAMPLES - 1):.4g} m)")
    return 2 * h + 1


class HeightWindow:
    """One MuJoCo height field over the lattice, re-centred on the robot (``follow``)."""

    def __init__(self, lattice: Lattice, centre: tuple[float, float], spec: WindowSpec = WindowSpec(),
                 name: str = "world"):
        self.lattice, self.spec, self.name = lattice, spec, name
        self.dx = lattice.dx
        self.n = window_samples(self.dx, spec.half)
        self.h = (self.n - 1) // 2
        if spec.recentre + sum(FOOTPRINT[:2]) / 2 + 0.5 > self.h * self.dx:
            raise TerrainError(f"window: re-centring at {spec.recentre:g} m leaves too little of the "
                               f"{self.h * self.dx:g} m half-window around the robot")
        self.ic, self.jc = self._nearest(*centre)
        z = self._block(self.ic, self.jc)
        self.base, self.range = self._span(z)
        self.start = (self.ic, self.jc)
        self._initial = z
        self.model = None
        self.recentres = 0
        self.seconds = 0.0  # spent re-centring (tiles, copy, write)

    # ------------------------------------------------------------------ MJCF
    def mjcf(self, mu: float, rgba: str = "0.45 0.42 0.38 1") -> tuple[str, str]:
        """The height field asset and its geom (at the initial centre)."""
        s = self.h * self.dx
        asset = (f'<hfield name="{self.name}_hf" nrow="{self.n}" ncol="{self.n}" '
                 f'size="{s:.9g} {s:.9g} {self.range:.9g} {BASE_DEPTH}"/>')
        geom = (f'<geom name="{self.name}_hfield" type="hfield" hfield="{self.name}_hf" '
                f'pos="{self.ic * self.dx:.12g} {self.jc * self.dx:.12g} {self.base:.12g}" contype="1" '
                f'conaffinity="2" condim="3" friction="{mu} 0.005 0.0001" rgba="{rgba}"/>')
        return asset, geom

    def attach(self, model: mujoco.MjModel) -> None:
        """Bind to the compiled model (its height field and geom) and write the initial window."""
        self.model = model
        self.hid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_HFIELD, f"{self.name}_hf")
        self.gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{self.name}_hfield")
        if self.hid < 0 or self.gid < 0:
            raise TerrainError(f"window: the model has no height field '{self.name}_hf' with its geom")
        adr = int(model.hfield_adr[self.hid])
        self._data = model.hfield_data[adr:adr + self.n * self.n]  # a view into the model
        model.geom_sameframe[self.gid] = 0  # the geom's pos is read (it moves)
        self._write(self._initial, *self.start)

    def reset(self) -> None:
        """Back to the window the model was built with (a reset Twin runs as a fresh one)."""
        self._write(self._block(*self.start), *self.start)

    # ------------------------------------------------------------------ following the robot
    def _nearest(self, x: float, y: float) -> tuple[int, int]:
        return int(round(x / self.dx)), int(round(y / self.dx))

    def _block(self, ic: int, jc: int) -> np.ndarray:
        return self.lattice.block(ic - self.h, jc - self.h, self.n, self.n)

    @staticmethod
    def _span(z: np.ndarray) -> tuple[float, float]:
        """The height field's base (its geom's z) and height range for the block *z*: RANGE_PAD beyond its lowest
        and highest samples.  A range as tight as the relief keeps the field's bounding box below the hull, so
        MuJoCo's broadphase does not hand the robot's upper geoms to the height-field collision."""
        lo, hi = float(z.min()), float(z.max())
        return lo - RANGE_PAD, hi - lo + 2 * RANGE_PAD

    def _write(self, z: np.ndarray, ic: int, jc: int) -> None:
        m = self.model
        base, rng = self._span(z)
        self.ic, self.jc, self.base, self.range = ic, jc, base, rng
        self._data[:] = ((z - base) / rng).ravel()
        # the height range and the geom's bounding box and sphere as MuJoCo's compiler makes them for a height field
        m.hfield_size[self.hid, 2] = rng
        sx, sy, _, b = m.hfield_size[self.hid]
        m.geom_aabb[self.gid, 2], m.geom_aabb[self.gid, 5] = (rng - b) / 2, (rng + b) / 2
        m.geom_rbound[self.gid] = math.sqrt(sx * sx + sy * sy + max(rng, b) ** 2)
        m.geom_pos[self.gid] = (ic * self.dx, jc * self.dx, base)
        refit_world_tree(m)  # the midphase's box of the moved geom (model.world_geoms)

    def needs_recentre(self, x: float, y: float) -> bool:
        r = self.spec.recentre
        return abs(x - self.ic * self.dx) > r or abs(y - self.jc * self.dx) > r

    def follow(self, x: float, y: float) -> bool:
        """Re-centre on (x, y) when it is beyond ``recentre`` of the centre; True when it did."""
        if not self.needs_recentre(x, y):
            return False
        t0 = time.perf_counter()
        ic, jc = self._nearest(x, y)
        self._write(self._block(ic, jc), ic, jc)
        self.recentres += 1
        self.seconds += time.perf_counter() - t0
        return True

    def surface(self, x, y) -> np.ndarray:
        """The ground MuJoCo collides with at (x, y) inside the window (the float32 samples, triangulated)."""
        return self.lattice.height(x, y)


def ground_pose(world, x: float, y: float, yaw: float) -> tuple[float, float, float, float]:
    """The plane fitted (least squares) to the ground over the robot's footprint at (x, y, yaw): its height at
    (x, y), its grade along the heading, its rise to the left (tangents), and how far the ground rises above it
    at most under the footprint (>= 0).  *world*: a World, or any vectorised z(x, y) (a Lattice's ``height``)."""
    front, rear, half_w = FOOTPRINT
    s, t = np.meshgrid(np.linspace(-rear, front, 14), np.linspace(-half_w, half_w, 7))
    c, sn = math.cos(yaw), math.sin(yaw)
    px, py = x + c * s - sn * t, y + sn * s + c * t
    z = np.asarray((world.z if isinstance(world, World) else world)(px, py), dtype=float).ravel()
    A = np.stack([np.ones(z.size), s.ravel(), t.ravel()], axis=1)
    coef, *_ = np.linalg.lstsq(A, z, rcond=None)
    z0, g, cr = (float(v) for v in coef)
    return z0, g, cr, max(0.0, float(np.max(z - A @ coef)))


def world_terrain(world: World, spec: WindowSpec = WindowSpec()) -> Terrain:
    """The Twin's terrain for a 2-D *world*: no MJCF of its own (the builder asks a :class:`HeightWindow` for it at
    the start), the world, and its lattice."""
    if not isinstance(world, World):
        raise TerrainError(f"expected a terrain.world.World, got {type(world).__name__}")
    window_samples(float(world.resolution), spec.half)  # checked here, before any build
    x, y, _ = world.start
    lattice = Lattice(world, spec)
    return Terrain(world.name, world.description, start_x=float(x), world=world, lattice=lattice,
                   facts={"world": world.name, "resolution_m": float(world.resolution), "window_m": 2 * spec.half,
                          "recentre_m": spec.recentre, "bounds": world.bounds, "posts": len(world.posts)})
