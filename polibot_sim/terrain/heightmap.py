"""Your own field: a heightmap from a PNG (Gazebo's convention) or a GeoTIFF DEM (with its geodetic origin).

**PNG** (``ground.heightmap: {file: F.png, size: [sx, sy, sz], pos: [px, py, pz]}`` in a world YAML), as Gazebo's
``<heightmap><uri/><size/><pos/>``: a grayscale image (8 or 16 bit) whose pixels are the vertices of a grid spanning
``sx`` x ``sy`` metres centred on (px, py); column 0 is the west edge (x = px - sx / 2) and row 0 the north edge
(y = py + sy / 2: the image seen from above, x east and y north); a pixel of value v is at height
pz + sz * v / v_max, v_max the image's brightest pixel (Gazebo scales by it: black is pz, the brightest pz + sz).
Between the vertices the ground is bilinear.  Gazebo wants square images of 2^n + 1 pixels; any size of at least
2 x 2 is read here.

**GeoTIFF** (``ground.heightmap: {file: F.tif, resolution: m}``), read with rasterio (GDAL and PROJ inside: a DEM
in any coordinate reference system, UTM or geographic, tiled or compressed): the world's origin is the DEM's
centre, at its geodetic latitude and longitude and its height there, so :attr:`World.origin_geodetic` puts the
GNSS fixes where the DEM says.  The DEM is resampled onto a grid in the origin's local ENU frame (x east, y north, z
up: the frame of :mod:`polibot_sim.sensors.gnss`), every *resolution* metres (default: its own pixel size): each
grid point's latitude and longitude (``pymap3d.enu2geodetic``), the DEM's point there (``rasterio.warp.transform``
into its CRS, bilinear between pixel centres), and that point's ENU height (``pymap3d.geodetic2enu``: the earth's
curvature, 8 cm a kilometre out, is in it).  The horizontal error of that one step is the DEM's relief times
distance over the earth's radius (1.6 cm for 100 m of relief a kilometre out).  The world is the largest ENU
rectangle inside the DEM's footprint.  The heights are the DEM's (often above the geoid, not the ellipsoid: GNSS
altitudes then differ from a receiver's by the geoid's height, a constant over a field).

A bad file is one line naming it and the problem (:class:`~polibot_sim.errors.TerrainError`): not a PNG or TIFF,
truncated, a colour or palette image, over polibot_sim.limits' MAX_HEIGHTMAP_BYTES or MAX_HEIGHTMAP_PIXELS, a DEM
with no coordinate reference system, with nodata or non-finite heights.
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import TerrainError, UserError
from ..limits import MAX_HEIGHTMAP_BYTES, MAX_HEIGHTMAP_PIXELS, path_text, read_bytes, regular_file

PNG_SUFFIXES = (".png",)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TIFF_SUFFIXES = (".tif", ".tiff")
MIN_RESOLUTION = 0.01  # m: the finest grid a heightmap is sampled on


@dataclass(frozen=True)
class GridField:
    """Heights on a regular grid: ``z[j, i]`` at (x0 + i dx, y0 + j dy) (rows along +y), bilinear between the
    nodes, the edge's value beyond them (a bounded world's ground goes on level past its edge)."""
    x0: float
    y0: float
    dx: float
    dy: float
    z: np.ndarray

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        ny, nx = self.z.shape
        return self.x0, self.x0 + (nx - 1) * self.dx, self.y0, self.y0 + (ny - 1) * self.dy

    def __call__(self, x, y) -> np.ndarray:
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        ny, nx = self.z.shape
        u = np.clip((x - self.x0) / self.dx, 0.0, nx - 1.0)
        v = np.clip((y - self.y0) / self.dy, 0.0, ny - 1.0)
        i = np.minimum(u.astype(np.intp), nx - 2)
        j = np.minimum(v.astype(np.intp), ny - 2)
        fu, fv = u - i, v - j
        z = self.z
        return ((z[j, i] * (1 - fu) + z[j, i + 1] * fu) * (1 - fv)
                + (z[j + 1, i] * (1 - fu) + z[j + 1, i + 1] * fu) * fv)

    def grid(self, xs, ys) -> np.ndarray:
        xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
        return self(xs[None, :], ys[:, None])


@dataclass(frozen=True)
class Heightmap:
    """A loaded heightmap: its ground, the grid spacing worth sampling, its extent, its geodetic origin (a DEM)."""
    field: GridField
    resolution: float
    bounds: tuple[float, float, float, float]
    origin: tuple[float, float, float] | None
    source: str


def _where(path) -> str:
    return f"heightmap '{path_text(path)}'"


def _check_pixels(path, w: int, h: int) -> None:
    if w < 2 or h < 2:
        raise TerrainError(f"{_where(path)} is {w} x {h} pixels; expected at least 2 x 2")
    if w * h > MAX_HEIGHTMAP_PIXELS:
        raise TerrainError(f"{_where(path)} is {w} x {h} = {w * h} pixels, over the limit of {MAX_HEIGHTMAP_PIXELS} "
                           "(polibot_sim.limits.MAX_HEIGHTMAP_PIXELS); crop or downsample it")


# ---------------------------------------------------------------------------------------------------- PNG
def png_levels(path) -> np.ndarray:
    """The pixel values of a grayscale PNG (rows from the top), as float64; TerrainError for anything else."""
    from PIL import Image, UnidentifiedImageError
    data = read_bytes(path, "heightmap", MAX_HEIGHTMAP_BYTES)
    if not data.startswith(PNG_SIGNATURE):
        try:  # what it is instead, when Pillow knows
            kind = f"a {Image.open(io.BytesIO(data)).format} image"
        except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
            kind = "not an image Pillow knows"
        raise TerrainError(f"{_where(path)} is {kind}, not a PNG (no PNG signature); expected a grayscale PNG")
    try:
        img = Image.open(io.BytesIO(data))
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise TerrainError(f"{_where(path)} is a corrupt PNG ({' '.join(str(exc).split())[:120]})") from None
    _check_pixels(path, *img.size)
    try:
        img.load()
    except (OSError, SyntaxError, ValueError) as exc:  # a cut or corrupt stream (Pillow's words, one line)
        raise TerrainError(f"{_where(path)} is truncated or corrupt ({' '.join(str(exc).split())[:120]})") from None
    mode = img.mode
    if mode in ("L", "LA"):
        a = np.asarray(img.getchannel(0), dtype=np.float64)
    elif mode in ("I;16", "I;16B", "I;16L", "I"):
        a = np.asarray(img, dtype=np.float64)
    elif mode in ("RGB", "RGBA"):
        rgb = np.asarray(img.convert("RGB"), dtype=np.int32)
        if np.any(rgb[..., 0] != rgb[..., 1]) or np.any(rgb[..., 0] != rgb[..., 2]):
            raise TerrainError(f"{_where(path)} is a colour image (its R, G and B differ); expected a grayscale "
                               "PNG (8 or 16 bit)")
        a = rgb[..., 0].astype(np.float64)
    else:
        raise TerrainError(f"{_where(path)} is a PNG of mode {mode!r}; expected a grayscale PNG (8 or 16 bit)")
    if a.min() < 0:
        raise TerrainError(f"{_where(path)} has negative pixel values; expected a grayscale PNG (8 or 16 bit)")
    return a


def load_png(path, size: tuple[float, float, float], pos: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Heightmap:
    """A PNG heightmap with Gazebo's convention (module docstring): *size* (sx, sy, sz) m, *pos* its centre."""
    a = png_levels(path)
    rows, cols = a.shape
    sx, sy, sz = size
    vmax = float(a.max())
    h = pos[2] + (sz * a / vmax if vmax > 0 else np.zeros_like(a))
    dx, dy = sx / (cols - 1), sy / (rows - 1)
    if min(dx, dy) < MIN_RESOLUTION:
        raise TerrainError(f"{_where(path)}: {cols} x {rows} pixels over {sx:g} x {sy:g} m is a {min(dx, dy):g} m "
                           f"grid; expected at least {MIN_RESOLUTION:g} m between pixels (a larger size)")
    f = GridField(pos[0] - sx / 2, pos[1] - sy / 2, dx, dy, np.ascontiguousarray(h[::-1]))  # row 0 is north
    return Heightmap(f, min(dx, dy), f.bounds, None, f"PNG {cols} x {rows} px over {sx:g} x {sy:g} m, "
                                                     f"{sz:g} m height range")


# ---------------------------------------------------------------------------------------------------- GeoTIFF
def _open_dem(path):
    """The rasterio dataset of *path*: a regular file, at most MAX_HEIGHTMAP_BYTES, a GeoTIFF with a CRS."""
    regular_file(path, "heightmap", MAX_HEIGHTMAP_BYTES)
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic not in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        raise TerrainError(f"{_where(path)} is not a TIFF (no TIFF signature); expected a GeoTIFF DEM")
    try:
        import rasterio
    except ImportError:  # pragma: no cover - rasterio is in install_requires and the lock
        raise TerrainError(f"{_where(path)}: reading a GeoTIFF needs rasterio (pip install rasterio)") from None
    import warnings

    from rasterio.errors import NotGeoreferencedWarning, RasterioError
    try:
        with warnings.catch_warnings():  # a file without a georeference is refused below, in one line
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            ds = rasterio.open(path)
    except RasterioError as exc:
        raise TerrainError(f"{_where(path)} cannot be read as a GeoTIFF ({' '.join(str(exc).split())[:160]})") \
            from None
    if ds.crs is None:
        ds.close()
        raise TerrainError(f"{_where(path)} has no coordinate reference system (no GeoKeys); expected a "
                           "georeferenced DEM")
    return ds


def _read_dem(path):
    """(heights as float64 (rows from the top), the affine transform of pixel corners, the CRS)."""
    from rasterio.errors import RasterioError
    ds = _open_dem(path)
    try:
        _check_pixels(path, ds.width, ds.height)
        try:
            band = ds.read(1, masked=True)
        except RasterioError as exc:
            raise TerrainError(f"{_where(path)} is truncated or corrupt ({' '.join(str(exc).split())[:160]})") \
                from None
        transform, crs = ds.transform, ds.crs
    finally:
        ds.close()
    mask = np.ma.getmaskarray(band)
    z = np.ma.getdata(band).astype(np.float64)
    bad = mask | ~np.isfinite(z)
    if bad.any():
        raise TerrainError(f"{_where(path)} has {int(bad.sum())} nodata or non-finite heights of {z.size}; fill "
                           "them (gdal_fillnodata.py) or crop the DEM to where it has data")
    return z, transform, crs


def _bilinear_pixels(z: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """*z* between pixel centres at fractional (col, row) of pixel corners (a centre is at + 0.5)."""
    rows, cols = z.shape
    u = np.clip(col - 0.5, 0.0, cols - 1.0)
    v = np.clip(row - 0.5, 0.0, rows - 1.0)
    i = np.minimum(u.astype(np.intp), cols - 2)
    j = np.minimum(v.astype(np.intp), rows - 2)
    fu, fv = u - i, v - j
    return (z[j, i] * (1 - fu) + z[j, i + 1] * fu) * (1 - fv) + (z[j + 1, i] * (1 - fu) + z[j + 1, i + 1] * fu) * fv


def _apply(t, u, v) -> tuple[np.ndarray, np.ndarray]:
    """The affine transform *t* (rasterio's: a b c / d e f) of points (u, v)."""
    u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
    return t.a * u + t.b * v + t.c, t.d * u + t.e * v + t.f


class _Dem:
    """A DEM in its CRS, asked by latitude and longitude."""

    def __init__(self, z, transform, crs):
        self.z, self.transform, self.crs = z, transform, crs

    def to_geo(self, col, row):
        """(lat, lon) of fractional pixel-corner coordinates."""
        from rasterio.warp import transform as warp
        xs, ys = _apply(self.transform, col, row)
        lon, lat = warp(self.crs, "EPSG:4326", np.ravel(xs).tolist(), np.ravel(ys).tolist())
        return np.reshape(lat, np.shape(xs)), np.reshape(lon, np.shape(xs))

    def height_at(self, lat, lon) -> np.ndarray:
        from rasterio.warp import transform as warp
        lat, lon = np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)
        xs, ys = warp("EPSG:4326", self.crs, lon.ravel().tolist(), lat.ravel().tolist())
        col, row = _apply(~self.transform, xs, ys)
        return _bilinear_pixels(self.z, np.asarray(col), np.asarray(row)).reshape(lat.shape)


def _enu_rectangle(dem: _Dem, origin) -> tuple[tuple[float, float, float, float], float]:
    """The largest ENU rectangle (x east, y north) inside the DEM's footprint (between its outer pixel centres),
    and the DEM's pixel size in metres there."""
    import pymap3d
    rows, cols = dem.z.shape
    t = np.linspace(0.5, cols - 0.5, 64)
    s = np.linspace(0.5, rows - 0.5, 64)
    edges = {"west": (np.full_like(s, 0.5), s), "east": (np.full_like(s, cols - 0.5), s),
             "north": (t, np.full_like(t, 0.5)), "south": (t, np.full_like(t, rows - 0.5))}
    enu = {}
    for k, (c, r) in edges.items():
        lat, lon = dem.to_geo(c, r)
        e, n, _ = pymap3d.geodetic2enu(lat, lon, origin[2], *origin)
        enu[k] = (np.asarray(e), np.asarray(n))
    x0, x1 = float(enu["west"][0].max()), float(enu["east"][0].min())
    y0, y1 = float(enu["south"][1].max()), float(enu["north"][1].min())
    if not (x0 < x1 and y0 < y1):
        raise TerrainError("the DEM is not north-up enough to hold a rectangle in its local east-north frame")
    lat, lon = dem.to_geo(np.array([cols / 2, cols / 2 + 1, cols / 2]), np.array([rows / 2, rows / 2, rows / 2 + 1]))
    e, n, _ = pymap3d.geodetic2enu(lat, lon, origin[2], *origin)
    px = min(math.hypot(e[1] - e[0], n[1] - n[0]), math.hypot(e[2] - e[0], n[2] - n[0]))
    return (x0, x1, y0, y1), px


def load_geotiff(path, resolution: float | None = None) -> Heightmap:
    """A GeoTIFF DEM, resampled onto the ENU grid of its centre (module docstring)."""
    import pymap3d
    z, transform, crs = _read_dem(path)
    dem = _Dem(z, transform, crs)
    rows, cols = z.shape
    lat_c, lon_c = (float(np.ravel(v)[0]) for v in dem.to_geo(np.array([cols / 2]), np.array([rows / 2])))
    origin = (lat_c, lon_c, float(dem.height_at(np.array([lat_c]), np.array([lon_c]))[0]))
    try:
        (x0, x1, y0, y1), px = _enu_rectangle(dem, origin)
    except TerrainError as exc:
        raise TerrainError(f"{_where(path)}: {exc}") from None
    res = max(MIN_RESOLUTION, resolution if resolution is not None else px)
    nx, ny = int(math.floor((x1 - x0) / res)) + 1, int(math.floor((y1 - y0) / res)) + 1
    if nx < 2 or ny < 2 or nx * ny > MAX_HEIGHTMAP_PIXELS:
        raise TerrainError(f"{_where(path)}: resampled every {res:g} m its {x1 - x0:.1f} x {y1 - y0:.1f} m are "
                           f"{nx} x {ny} samples; expected 2 x 2 .. {MAX_HEIGHTMAP_PIXELS} samples "
                           "(polibot_sim.limits.MAX_HEIGHTMAP_PIXELS): a coarser resolution")
    xs, ys = x0 + res * np.arange(nx), y0 + res * np.arange(ny)
    out = np.empty((ny, nx))
    step = max(1, 262_144 // nx)  # rows a batch: PROJ and pymap3d on at most ~0.26 M points at once
    for j in range(0, ny, step):
        X, Y = np.meshgrid(xs, ys[j:j + step])
        lat, lon, _ = pymap3d.enu2geodetic(X, Y, np.zeros_like(X), *origin)
        h = dem.height_at(lat, lon)
        out[j:j + step] = pymap3d.geodetic2enu(lat, lon, h, *origin)[2]
    f = GridField(x0, y0, res, res, out)
    return Heightmap(f, res, f.bounds, origin, f"GeoTIFF DEM {cols} x {rows} px ({crs.to_string()}), "
                                               f"resampled every {res:g} m")


# ---------------------------------------------------------------------------------------------------- YAML
def heightmap_from_section(s, world_path: Path) -> Heightmap:
    """``ground.heightmap`` of a world file (a :class:`polibot_sim.terrain.vineyard.Section`): ``file`` (relative
    to the world file), and for a PNG ``size`` and ``pos``, for a GeoTIFF ``resolution``."""
    name = s.text("file")
    if name is None:
        raise TerrainError(f"{s.where}: {s.prefix}file is missing; expected a .png or .tif file")
    p = Path(name)
    if not p.is_absolute():
        p = Path(world_path).resolve().parent / p
    suffix = p.suffix.lower()
    if suffix not in PNG_SUFFIXES + TIFF_SUFFIXES:
        raise TerrainError(f"{s.where}: {s.prefix}file = {name!r}; expected a .png (Gazebo heightmap) or a "
                           ".tif/.tiff (GeoTIFF DEM)")
    if suffix in PNG_SUFFIXES:
        size = s.numbers("size", 3, 0.0, 1e5, unit="m (x, y extent and the height range, Gazebo's <size>)")
        pos = s.numbers("pos", 3, -1e5, 1e5, default=(0.0, 0.0, 0.0), unit="m (the image's centre, Gazebo's <pos>)")
        s.done()
        if size is None or size[0] <= 0 or size[1] <= 0:
            raise TerrainError(f"{s.where}: {s.prefix}size = {list(size) if size else None}; expected [sx, sy, sz] "
                               "m with sx, sy > 0 (Gazebo's <size>) for a PNG")
        return _loaded(lambda: load_png(p, size, pos), p, f"{s.where}: {s.prefix}file: ")
    res = s.number("resolution", MIN_RESOLUTION, 1000.0, unit="m (the grid the DEM is resampled on)")
    s.done()
    return _loaded(lambda: load_geotiff(p, res), p, f"{s.where}: {s.prefix}file: ")


def _loaded(fn, p: Path, where: str = "") -> Heightmap:
    """fn(), every error of the file one TerrainError line that starts with *where* (the world file's key)."""
    try:
        return _load(fn, p)
    except TerrainError as exc:
        raise TerrainError(f"{where}{exc}") from None


def _load(fn, p: Path) -> Heightmap:
    try:
        return fn()
    except FileNotFoundError:
        raise TerrainError(f"{_where(p)}: no such file") from None
    except IsADirectoryError:
        raise TerrainError(f"{_where(p)} is a folder; expected a file") from None
    except TerrainError:
        raise
    except UserError as exc:  # a limit of polibot_sim.limits (a FIFO, a size)
        raise TerrainError(str(exc)) from None
    except OSError as exc:
        raise TerrainError(f"{_where(p)}: cannot read it ({exc.strerror or exc})") from None
