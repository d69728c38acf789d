"""World YAML files: a vineyard (rows of posts on a slope, headlands, ISO roughness) or your own heightmap.

:func:`load_world` reads one file into a :class:`~polibot_sim.terrain.world.World` (the contract of
:mod:`.world`).  The frame: x along the rows (from their heads at ``rows.at`` x, down to the foot ``length`` further),
y across them (ENU when the world has a geodetic origin: x east, y north), z up; the ground is

    z(x, y) = base(x, y) + slope_along / 100 * x + slope_across / 100 * y + roughness(x, y)

where *base* is a heightmap (:mod:`.heightmap`: a PNG with Gazebo's convention, or a GeoTIFF DEM) or 0, and the
roughness an ISO 8608 2-D isotropic field (:func:`.iso2d.iso_field`).  Every key is checked: an unknown key, a
value of the wrong kind or out of its range is one line naming the key, the value and what was expected
(:class:`~polibot_sim.errors.TerrainError`, exit status 2 at a CLI).  The file is read within polibot_sim.limits
(a regular file of at most MAX_TEXT_BYTES, YAML without aliases or merge keys, a key given once).  The keys, with
their units and ranges: :data:`SCHEMA`'s sections below, and ``config/worlds/vineyard.yaml``, the shipped example.

Soil zones (``ground.soil``) are refused: :class:`polibot_sim.physics.soil.SoilMap` lays its zones along x of a
1-D profile and lowers its bed along that profile's slope, so it cannot yet lie on a 2-D world.
"""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import TerrainError, UserError
from ..limits import MAX_WORLD_POSTS, read_text
from .terrains import FRONT_REACH
from .world import Post, World

SHIPPED = Path(__file__).resolve().parents[2] / "config" / "worlds"
HEAD_GAP = 0.35  # m: at the head of a lane the robot's belts end this far before the row's first post
PLANE_RESOLUTION = 0.25  # m: the window's spacing over a plane (exact at any spacing)
ROUGH_SAMPLES_PER_WAVE = 6  # window samples on the roughness band's shortest wave (as the 1-D ISO terrain)
ROUGH_MAX_DX = 0.04  # m: the 1-D ISO terrain's largest step (terrains.ISO_DX)


def _shipped_dir() -> Path:
    """config/worlds: in the source tree (or an editable install), else the installed share/polibot_sim/config."""
    from ..config import _find_share
    return SHIPPED if SHIPPED.is_dir() else _find_share("worlds")


def shipped_world(name: str) -> Path:
    """The YAML of a world shipped in config/worlds (``terrain:=vineyard``)."""
    return _shipped_dir() / f"{name}.yaml"


def shipped_world_names() -> list[str]:
    d = _shipped_dir()
    return sorted(p.stem for p in d.glob("*.yaml")) if d.is_dir() else []


def node_ground(terrain: str, world: str = ""):
    """What the simulator node's ``terrain`` and ``world`` parameters name: ``world:=FILE``'s World (any world
    YAML); else a shipped world by name (``terrain:=vineyard``); else :func:`polibot_sim.terrain.world.live_ground`
    (a built-in 2-D world, or a 1-D terrain's name)."""
    from .world import live_ground
    if world:
        return load_world(world)
    if str(terrain).lower() in shipped_world_names():
        return load_world(shipped_world(str(terrain).lower()))
    return live_ground(terrain)


# ---------------------------------------------------------------------------------------------------- checking
class Section:
    """One mapping of a world file, read key by key: each getter checks its value; :meth:`done` refuses the keys
    no getter asked for (with the closest known key)."""

    def __init__(self, doc, where: str, prefix: str = ""):
        self.where, self.prefix = where, prefix
        if not isinstance(doc, dict):
            raise TerrainError(f"{where}: '{prefix.rstrip('.') or 'the file'}' = {_short(doc)}; expected a mapping "
                               "of keys")
        self.doc = doc
        self.asked: list[str] = []

    def _key(self, key: str) -> str:
        return f"{self.prefix}{key}"

    def _bad(self, key: str, value, expected: str) -> TerrainError:
        return TerrainError(f"{self.where}: {self._key(key)} = {_short(value)}; expected {expected}")

    def has(self, key: str) -> bool:
        self.asked.append(key)
        return key in self.doc and self.doc[key] is not None

    def number(self, key: str, lo: float, hi: float, default=None, unit: str = "", required: bool = False) -> float:
        self.asked.append(key)
        expected = f"a number in [{lo:g}, {hi:g}]{' ' + unit if unit else ''}"
        if key not in self.doc or self.doc[key] is None:
            if required:
                raise TerrainError(f"{self.where}: {self._key(key)} is missing; expected {expected}")
            return default
        v = self.doc[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)) \
                or not lo <= float(v) <= hi:
            raise self._bad(key, v, expected)
        return float(v)

    def integer(self, key: str, lo: int, hi: int, default=None, required: bool = False) -> int:
        self.asked.append(key)
        if key not in self.doc or self.doc[key] is None:
            if required:
                raise TerrainError(f"{self.where}: {self._key(key)} is missing; expected an integer in [{lo}, {hi}]")
            return default
        v = self.doc[key]
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise self._bad(key, v, f"an integer in [{lo}, {hi}]")
        return int(v)

    def text(self, key: str, default=None, choices: tuple[str, ...] = ()) -> str | None:
        self.asked.append(key)
        if key not in self.doc or self.doc[key] is None:
            return default
        v = self.doc[key]
        if not isinstance(v, str) or not v.strip() or len(v) > 4096 or (choices and v not in choices):
            raise self._bad(key, v, "one of " + ", ".join(repr(c) for c in choices) if choices else "a string")
        return v

    def numbers(self, key: str, n: int, lo: float, hi: float, default=None, unit: str = "") -> tuple | None:
        self.asked.append(key)
        if key not in self.doc or self.doc[key] is None:
            return default
        v = self.doc[key]
        expected = f"a list of {n} numbers in [{lo:g}, {hi:g}]{' ' + unit if unit else ''}"
        if not isinstance(v, list) or len(v) != n or any(
                isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x))
                or not lo <= float(x) <= hi for x in v):
            raise self._bad(key, v, expected)
        return tuple(float(x) for x in v)

    def section(self, key: str) -> Section | None:
        self.asked.append(key)
        if key not in self.doc or self.doc[key] is None:
            return None
        return Section(self.doc[key], self.where, self._key(key) + ".")

    def done(self) -> None:
        for k in self.doc:
            if k not in self.asked:
                close = difflib.get_close_matches(str(k), self.asked, n=1, cutoff=0.6)
                hint = f" (did you mean '{self._key(close[0])}'?)" if close else \
                    f" (the keys here: {', '.join(self._key(a) for a in dict.fromkeys(self.asked))})"
                raise TerrainError(f"{self.where}: unknown key '{self._key(str(k))}'{hint}")


def _short(v) -> str:
    s = repr(v)
    return s if len(s) <= 80 else s[:77] + "..."


# ---------------------------------------------------------------------------------------------------- the ground
@dataclass(frozen=True)
class Ground:
    """z(x, y) = base(x, y) + gx x + gy y + rough(x, y), vectorised; ``grid(xs, ys)`` on a lattice (rows along y)."""
    gx: float = 0.0
    gy: float = 0.0
    base: object = None  # a callable (x, y) -> z with .grid, or None
    rough: object = None  # an iso2d.IsoField, or None

    def __call__(self, x, y) -> np.ndarray:
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        z = self.gx * x + self.gy * y
        if self.base is not None:
            z = z + self.base(x, y)
        if self.rough is not None:
            z = z + self.rough(x, y)
        return z

    def grid(self, xs, ys) -> np.ndarray:
        xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
        z = self.gx * xs[None, :] + self.gy * ys[:, None]
        if self.base is not None:
            z = z + self.base.grid(xs, ys)
        if self.rough is not None:
            z = z + self.rough.grid(xs, ys)
        return z

    def block(self, x0: float, y0: float, n: int, d: float) -> np.ndarray:
        """The heights at (x0 + i d, y0 + j d), i, j < n, rows along y (the physics window's tiles; the
        roughness' fast path, iso2d.IsoField.block)."""
        xs, ys = x0 + np.arange(n) * d, y0 + np.arange(n) * d
        z = self.gx * xs[None, :] + self.gy * ys[:, None]
        if self.base is not None:
            z = z + self.base.grid(xs, ys)
        if self.rough is not None:
            z = z + self.rough.block(x0, y0, n, d)
        return z


@dataclass(frozen=True)
class Rows:
    """Vine rows along +x: *count* rows *spacing* apart (centred on y = *y0*), from x = *x0* for *length* m."""
    count: int
    spacing: float
    length: float
    headland: float
    margin: float
    x0: float = 0.0
    y0: float = 0.0

    def y(self, k) -> np.ndarray:
        """The centre line of row k (0-based)."""
        return self.y0 + (np.asarray(k, dtype=float) - (self.count - 1) / 2) * self.spacing

    def lane_y(self, lane: int) -> float:
        """The centre of lane *lane* (1-based: between rows lane and lane + 1, 1-based)."""
        return float((self.y(lane - 1) + self.y(lane)) / 2)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (self.x0 - self.headland, self.x0 + self.length + self.headland,
                float(self.y(0)) - self.margin, float(self.y(self.count - 1)) + self.margin)


def _roughness(s: Section | None):
    """The ISO 8608 2-D field of ``ground.roughness`` (class, seed, band), or None; and its window spacing."""
    if s is None:
        return None, None
    from .iso2d import DEFAULT_BAND, iso_field
    from .iso8608 import ISO_CLASSES
    cls = s.text("class", choices=tuple(ISO_CLASSES) + ("none",))
    seed = s.integer("seed", 0, 2 ** 31 - 1, default=0)
    band = s.numbers("band", 2, 0.001, 50.0, default=DEFAULT_BAND, unit="cycles/m")
    s.done()
    if cls is None:
        raise TerrainError(f"{s.where}: {s.prefix}class is missing; expected one of "
                           f"{', '.join(ISO_CLASSES)} or 'none'")
    if cls == "none":
        return None, None
    if not band[0] < band[1]:
        raise TerrainError(f"{s.where}: {s.prefix}band = {list(band)}; expected [n1, n2] with n1 < n2 cycles/m")
    field = iso_field(cls, seed=seed, band=band)
    return field, min(ROUGH_MAX_DX, 1.0 / (ROUGH_SAMPLES_PER_WAVE * band[1]))


def _ground(doc: Section, path: Path):
    """The ``ground:`` section: (Ground, window spacing, bounds of its heightmap or None, heightmap origin, mu)."""
    s = doc.section("ground") or Section({}, doc.where, "ground.")
    along = s.number("slope_along", -100.0, 100.0, default=0.0, unit="% (rise along +x)")
    across = s.number("slope_across", -100.0, 100.0, default=0.0, unit="% (rise along +y)")
    mu = s.number("mu", 0.05, 3.0, default=0.9)
    if s.has("soil"):
        raise TerrainError(f"{s.where}: {s.prefix}soil: soil zones on a 2-D world are not supported yet "
                           "(physics/soil.py's SoilMap lays its zones along x of a 1-D profile); remove the key "
                           "(the simulator's soil:= puts one soil under a 1-D terrain)")
    base = resolution = bounds = origin = None
    hm = s.section("heightmap")
    if hm is not None:
        from .heightmap import heightmap_from_section
        loaded = heightmap_from_section(hm, path)
        base, resolution, bounds, origin = loaded.field, loaded.resolution, loaded.bounds, loaded.origin
    rough, rough_dx = _roughness(s.section("roughness"))
    s.done()
    dxs = [d for d in (resolution, rough_dx) if d is not None]
    res = min(dxs) if dxs else PLANE_RESOLUTION
    return Ground(along / 100.0, across / 100.0, base, rough), res, bounds, origin, mu


def _rows(doc: Section) -> Rows | None:
    s = doc.section("rows")
    if s is None:
        return None
    count = s.integer("count", 1, 1000, required=True)
    spacing = s.number("spacing", 0.5, 50.0, required=True, unit="m (row centre to row centre)")
    length = s.number("length", 1.0, 5000.0, required=True, unit="m")
    headland = s.number("headland", 0.0, 500.0, default=8.0, unit="m (open ground beyond each end of the rows)")
    margin = s.number("side_margin", 0.0, 500.0, default=spacing, unit="m (beside the outer rows)")
    at = s.numbers("at", 2, -1e5, 1e5, default=(0.0, 0.0), unit="m (x of the rows' heads, y of the field's centre)")
    s.done()
    return Rows(count, spacing, length, headland, margin, at[0], at[1])


def _posts(doc: Section, rows: Rows | None, where: str) -> tuple[Post, ...]:
    s = doc.section("posts")
    if s is None:
        return ()
    if rows is None:
        raise TerrainError(f"{where}: posts needs rows (posts stand along the rows)")
    spacing = s.number("spacing", 0.5, 100.0, default=5.0, unit="m along a row")
    radius = s.number("radius", 0.005, 0.5, default=0.04, unit="m")
    tall = s.number("height", 0.1, 10.0, default=1.8, unit="m above the ground")
    s.done()
    if 2 * radius >= rows.spacing:
        raise TerrainError(f"{where}: posts.radius = {radius:g} m leaves no lane between rows "
                           f"{rows.spacing:g} m apart; expected a radius below {rows.spacing / 2:g} m")
    n_along = int(math.floor(rows.length / spacing + 1e-9)) + 1
    if n_along * rows.count > MAX_WORLD_POSTS:
        raise TerrainError(f"{where}: {rows.count} rows x {n_along} posts = {rows.count * n_along} posts, over "
                           f"the limit of {MAX_WORLD_POSTS} (polibot_sim.limits.MAX_WORLD_POSTS); space them wider")
    xs = rows.x0 + spacing * np.arange(n_along)
    return tuple(Post(float(x), float(y), radius, tall) for y in rows.y(np.arange(rows.count)) for x in xs)


def _start(doc: Section, rows: Rows | None, where: str) -> tuple[float, float, float]:
    """``start:``: a lane and an end of it (the head, facing down the rows), or x, y, yaw_deg."""
    s = doc.section("start")
    lane_default = rows.count // 2 if rows is not None and rows.count > 1 else None
    if s is None:
        s = Section({}, where, "start.")
    if s.has("x") or s.has("y") or s.has("yaw_deg"):
        x = s.number("x", -1e5, 1e5, default=0.0, unit="m")
        y = s.number("y", -1e5, 1e5, default=0.0, unit="m")
        yaw = s.number("yaw_deg", -180.0, 180.0, default=0.0, unit="deg (ENU, 0 = +x)")
        s.done()
        return x, y, math.radians(yaw)
    if rows is None or rows.count < 2:
        s.done()
        return 0.0, 0.0, 0.0
    lane = s.integer("lane", 1, rows.count - 1, default=lane_default)
    end = s.text("end", default="head", choices=("head", "foot"))
    s.done()
    gap = FRONT_REACH + HEAD_GAP
    if end == "head":
        return rows.x0 - gap, rows.lane_y(lane), 0.0
    return rows.x0 + rows.length + gap, rows.lane_y(lane), math.pi


def _origin(doc: Section):
    s = doc.section("origin")
    if s is None:
        return None
    lat = s.number("latitude", -90.0, 90.0, required=True, unit="deg WGS84")
    lon = s.number("longitude", -180.0, 180.0, required=True, unit="deg WGS84")
    alt = s.number("altitude", -500.0, 9000.0, default=0.0, unit="m (WGS84 ellipsoidal height)")
    s.done()
    return lat, lon, alt


def _read(path) -> tuple[Path, dict]:
    from ..config import _StrictLoader
    from ..errors import ConfigError
    from ..limits import load_yaml, path_text
    p = Path(path)
    where = f"world '{path_text(p)}'"
    try:
        text = read_text(p, "world")
    except FileNotFoundError:
        raise TerrainError(f"{where}: no such file") from None
    except IsADirectoryError:
        raise TerrainError(f"{where} is a folder; expected a world YAML file") from None
    except OSError as exc:
        raise TerrainError(f"{where}: cannot read it ({exc.strerror or exc})") from None
    except UserError as exc:
        raise TerrainError(str(exc)) from None
    try:
        doc = load_yaml(text, where, loader=_StrictLoader)
    except ConfigError as exc:  # a key given twice
        raise TerrainError(f"{where}: {exc}") from None
    except UserError as exc:
        raise TerrainError(str(exc)) from None
    return p, doc


def load_world(path) -> World:
    """The :class:`World` of the world YAML *path* (TerrainError, one line, for anything wrong in it)."""
    p, doc = _read(path)
    from ..limits import path_text
    where = f"world '{path_text(p)}'"
    top = Section(doc, where)
    name = top.text("name", default=p.stem)
    desc = top.text("description", default="")
    ground, res, hm_bounds, hm_origin, mu = _ground(top, p)
    rows = _rows(top)
    posts = _posts(top, rows, where)
    start = _start(top, rows, where)
    origin = _origin(top)
    top.done()
    if origin is not None and hm_origin is not None:
        raise TerrainError(f"{where}: origin is given, and the GeoTIFF of ground.heightmap gives its own; "
                           "remove origin (the DEM says where it lies)")
    bounds = rows.bounds if rows is not None else hm_bounds
    if rows is not None and hm_bounds is not None:
        bounds = _within(rows.bounds, hm_bounds, where)
    x, y, _ = start
    if bounds is not None and not (bounds[0] <= x <= bounds[1] and bounds[2] <= y <= bounds[3]):
        raise TerrainError(f"{where}: start ({x:g}, {y:g}) m lies off the world (x {bounds[0]:g} .. {bounds[1]:g}, "
                           f"y {bounds[2]:g} .. {bounds[3]:g} m)")
    desc = desc or _describe(rows, posts, ground, hm_bounds)
    return World(name=name, description=desc, height=ground, resolution=res, bounds=bounds, posts=posts,
                 start=start, origin_geodetic=origin if origin is not None else hm_origin, mu=mu)


def _within(rows_b, hm_b, where: str):
    if rows_b[0] < hm_b[0] or rows_b[1] > hm_b[1] or rows_b[2] < hm_b[2] or rows_b[3] > hm_b[3]:
        raise TerrainError(f"{where}: the rows with their headlands (x {rows_b[0]:g} .. {rows_b[1]:g}, y "
                           f"{rows_b[2]:g} .. {rows_b[3]:g} m) do not fit on the heightmap (x {hm_b[0]:g} .. "
                           f"{hm_b[1]:g}, y {hm_b[2]:g} .. {hm_b[3]:g} m)")
    return rows_b


def _describe(rows: Rows | None, posts, ground: Ground, hm_bounds) -> str:
    parts = []
    if rows is not None:
        parts.append(f"{rows.count} rows of {rows.length:g} m, {rows.spacing:g} m apart, {rows.headland:g} m "
                     f"headlands")
    if posts:
        parts.append(f"{len(posts)} posts")
    if ground.gx or ground.gy:
        parts.append(f"slope {ground.gx * 100:g} % along x, {ground.gy * 100:g} % across")
    if ground.base is not None:
        parts.append(f"heightmap {hm_bounds[1] - hm_bounds[0]:g} x {hm_bounds[3] - hm_bounds[2]:g} m")
    if ground.rough is not None:
        r = ground.rough
        parts.append(f"ISO 8608 class {r.iso_class} roughness (seed {r.seed})")
    return ", ".join(parts) or "flat ground"


def world_facts(world: World) -> dict:
    """What ``polibot-sim world FILE`` prints."""
    b = world.bounds
    return {"extent_m": None if b is None else [round(b[1] - b[0], 3), round(b[3] - b[2], 3)],
            "bounds_m": None if b is None else [round(v, 3) for v in b], "posts": len(world.posts),
            "start": [round(world.start[0], 3), round(world.start[1], 3), round(math.degrees(world.start[2]), 2)],
            "resolution_m": round(world.resolution, 4), "origin_geodetic": world.origin_geodetic, "mu": world.mu}
