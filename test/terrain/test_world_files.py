"""World YAML files and heightmaps (issue 23 items 2-3), read without a simulation: the shipped vineyard is the
issue's field, a PNG (Gazebo's convention) and a GeoTIFF DEM made here load with their heights at known pixels and
the DEM's geodetic origin, and every bad key or file is one line (exit status 2 at the CLI)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from dems import pixel_utm, write_dem
from PIL import Image

from polibot_sim.cli import main as cli_main
from polibot_sim.errors import TerrainError
from polibot_sim.terrain.terrains import FRONT_REACH
from polibot_sim.terrain.vineyard import load_world, shipped_world



def _write(tmp_path, text: str, name: str = "w.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


# ------------------------------------------------------------------------------------------------ the vineyard
def test_the_shipped_vineyard_is_the_issues_field():
    w = load_world(shipped_world("vineyard"))
    xs = np.array(sorted({p.x for p in w.posts}))
    ys = np.array(sorted({p.y for p in w.posts}))
    assert len(ys) == 10 and np.allclose(np.diff(ys), 2.5)  # 10 rows, 2.5 m apart
    assert xs[0] == 0.0 and xs[-1] == 100.0  # 100 m rows
    assert w.bounds[0] == -8.0 and w.bounds[1] == 108.0  # 8 m headlands at both ends
    # 6 % along the rows: the rise over a whole row, less the roughness' share (at most 4 sqrt(2) RMS over 100 m)
    rough = w.height.rough
    y = (ys[:-1] + ys[1:]) / 2
    grade = (w.z(100.0, y) - w.z(0.0, y)) / 100.0
    assert np.all(np.abs(grade - 0.06) < 4 * math.sqrt(2) * rough.rms_theory / 100.0)
    assert abs(w.z(50.0, 3.0) - w.z(50.0, -3.0)) < 6 * rough.rms_theory  # no cross-slope
    # the start: at the head of the lane between rows 5 and 6, facing down it, its belts short of the first post
    x0, y0, yaw = w.start
    assert yaw == 0.0 and y0 == pytest.approx((ys[4] + ys[5]) / 2)
    assert w.bounds[0] < x0 and x0 + FRONT_REACH < xs[0]
    assert min(abs(p.y - y0) for p in w.posts) == pytest.approx(1.25)  # no post in its lane


def test_a_start_at_the_foot_faces_up_the_lane(tmp_path):
    w = load_world(_write(tmp_path, "rows: {count: 3, spacing: 2.0, length: 20}\nstart: {lane: 2, end: foot}\n"))
    assert w.start == pytest.approx((20.0 + FRONT_REACH + 0.35, 1.0, math.pi))
    assert w.posts == ()  # no posts: section absent


BAD_WORLDS = [  # (YAML, words the one line must hold)
    ("rows: {count: 10, spacing: -2.5, length: 100}\n", "rows.spacing = -2.5; expected a number in [0.5, 50]"),
    ("rows: {count: 1.5, spacing: 2.5, length: 100}\n", "rows.count = 1.5; expected an integer"),
    ("rows: {count: 10, spacing: 2.5}\n", "rows.length is missing"),
    ("rows: {count: 10, spacing: 2.5, length: 100, spacng: 3}\n",
     "unknown key 'rows.spacng' (did you mean 'rows.spacing'"),
    ("rowz: {count: 3}\n", "unknown key 'rowz' (did you mean 'rows'"),
    ("rows: {count: 4, spacing: 2.5, length: 10}\nposts: {radius: 1.3}\n", "posts.radius = 1.3"),
    ("rows: {count: 4, spacing: 2.5, length: 10}\nstart: {lane: 4}\n", "start.lane = 4; expected an integer in [1, 3]"),
    ("ground: {roughness: {class: Z}}\n", "ground.roughness.class = 'Z'; expected one of 'A'"),
    ("ground: {slope_along: .nan}\n", "ground.slope_along = nan"),
    ("ground: {soil: {sandy_loam: [0, 10]}}\n", "ground.soil: soil zones on a 2-D world are not supported yet"),
    ("ground: {heightmap: {file: f.jpg}}\n", "ground.heightmap.file = 'f.jpg'; expected a .png"),
    ("ground: {heightmap: {file: nothere.png, size: [10, 10, 1]}}\n", "nothere.png': no such file"),
    ("ground: {heightmap: {file: f.png}}\n", "ground.heightmap.size = None; expected [sx, sy, sz]"),
    ("origin: {latitude: 95, longitude: 7}\n", "origin.latitude = 95; expected a number in [-90, 90]"),
    ("a: &x [1]\nb: *x\n", "a YAML alias (*x) is not allowed"),
    ("name: a\nname: b\n", "'name' is given twice"),
    ("- 1\n- 2\n", "'the file' = [1, 2]; expected a mapping"),
    ("rows: {count: 3, spacing: 2.5, length: 10}\nstart: {x: 50}\n", "start (50, 0) m lies off the world"),
    ("posts: {spacing: 5}\n", "posts needs rows"),
]


@pytest.mark.parametrize("text,words", BAD_WORLDS, ids=[w[:30] for _, w in BAD_WORLDS])
def test_a_bad_world_file_is_one_line_naming_the_key(tmp_path, text, words):
    p = _write(tmp_path, text)
    with pytest.raises(TerrainError) as err:
        load_world(p)
    msg = str(err.value)
    assert "\n" not in msg and words in msg and str(p) in msg


def test_the_cli_says_a_bad_world_in_one_line_and_exits_2(tmp_path, capsys):
    p = _write(tmp_path, "rows: {count: 0, spacing: 2.5, length: 100}\n")
    assert cli_main(["world", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rows.count = 0; expected an integer in [1, 1000]" in err[0]
    assert cli_main(["world", "vineyard"]) == 0


# ------------------------------------------------------------------------------------------------ PNG heightmaps
def _png_world(tmp_path, levels: np.ndarray, size=(8.0, 4.0, 2.0), pos=(1.0, -1.0, 0.5)):
    Image.fromarray(levels).save(tmp_path / "field.png")
    return _write(tmp_path, f"ground:\n  heightmap: {{file: field.png, size: {list(size)}, pos: {list(pos)}}}\n")


@pytest.mark.parametrize("dtype", [np.uint16, np.uint8])
def test_a_png_heightmap_has_gazebos_heights_at_its_pixels(tmp_path, dtype):
    rows, cols = 17, 33
    j, i = np.mgrid[0:rows, 0:cols]
    levels = (3 * i + 7 * j + 5).astype(dtype)  # a ramp: east and south (down the image) both rise
    w = load_world(_png_world(tmp_path, levels))
    vmax = float(levels.max())
    # Gazebo: column 0 at x = px - sx/2, row 0 (the image's top) at y = py + sy/2, height pz + sz v / v_max
    x = 1.0 - 4.0 + i * 8.0 / (cols - 1)
    y = -1.0 + 2.0 - j * 4.0 / (rows - 1)
    assert np.allclose(w.z(x, y), 0.5 + 2.0 * levels / vmax, atol=1e-12)
    # bilinear between the pixels: the centre of a cell is its four corners' mean
    xc, yc = x[3, 5] + 0.5 * 8.0 / (cols - 1), y[3, 5] - 0.5 * 4.0 / (rows - 1)
    mean4 = (levels[3, 5] + levels[3, 6] + levels[4, 5] + levels[4, 6]) / 4.0
    assert float(w.z(xc, yc)) == pytest.approx(0.5 + 2.0 * mean4 / vmax, abs=1e-12)
    assert w.bounds == pytest.approx((-3.0, 5.0, -3.0, 1.0))
    assert w.resolution == pytest.approx(0.25)


def _bad_png(tmp_path, kind):
    p = tmp_path / "field.png"
    if kind == "text":
        p.write_text("P2 not a png\n")
    elif kind == "truncated":
        Image.fromarray(np.random.default_rng(3).integers(0, 255, (64, 64), dtype=np.uint8)).save(p)  # 4 KB
        p.write_bytes(p.read_bytes()[:1500])
    elif kind == "colour":
        rgb = np.zeros((8, 8, 3), np.uint8)
        rgb[..., 0] = 200
        Image.fromarray(rgb).save(p)
    elif kind == "palette":
        Image.fromarray(np.zeros((8, 8), np.uint8)).convert("P").save(p)
    elif kind == "one_row":
        Image.fromarray(np.zeros((1, 8), np.uint8)).save(p)
    elif kind == "jpeg":
        Image.fromarray(np.zeros((8, 8), np.uint8)).save(p, format="JPEG")
    elif kind == "folder":
        p.mkdir()
    return p


BAD_PNGS = [("text", "is not an image Pillow knows, not a PNG"), ("truncated", "is truncated or corrupt"),
            ("colour", "is a colour image"),
            ("palette", "mode 'P'"), ("one_row", "is 8 x 1 pixels; expected at least 2 x 2"),
            ("jpeg", "is a JPEG image, not a PNG"), ("folder", "is a folder")]


@pytest.mark.parametrize("kind,words", BAD_PNGS, ids=[k for k, _ in BAD_PNGS])
def test_a_bad_png_is_one_line_and_exit_2(tmp_path, capsys, kind, words):
    png = _bad_png(tmp_path, kind)
    yaml = _write(tmp_path, "ground:\n  heightmap: {file: field.png, size: [8, 4, 2]}\n")
    with pytest.raises(TerrainError) as err:
        load_world(yaml)
    assert "\n" not in str(err.value) and words in str(err.value) and str(png) in str(err.value)
    assert cli_main(["world", str(yaml)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


# ------------------------------------------------------------------------------------------------ GeoTIFF DEMs
def test_a_geotiff_dem_loads_with_its_geodetic_origin_and_heights(tmp_path):
    import pymap3d
    from rasterio.warp import transform
    tr, Z = write_dem(tmp_path / "dem.tif")
    w = load_world(_write(tmp_path, "ground: {heightmap: {file: dem.tif}}\n"))
    # the origin: the DEM's centre (its own transform, through PROJ), at its height there
    ec, nc = pixel_utm(tr, 240 / 2, 160 / 2)
    (lon_c,), (lat_c,) = transform("EPSG:32632", "EPSG:4326", [ec], [nc])
    lat, lon, alt = w.origin_geodetic
    assert pymap3d.geodetic2enu(lat_c, lon_c, alt, lat, lon, alt)[0:2] == pytest.approx((0.0, 0.0), abs=1e-3)
    # heights at pixels near the corners and inside: where the GNSS (ENU of the origin) puts the pixel's centre, the
    # world's ground is the DEM's height there (less the origin's, and the earth's curvature, which ENU has)
    for col, row in ((4, 4), (235, 4), (4, 155), (235, 155), (100, 60)):
        e, n = pixel_utm(tr, col + 0.5, row + 0.5)
        (lo,), (la,) = transform("EPSG:32632", "EPSG:4326", [e], [n])
        x, y, up = pymap3d.geodetic2enu(la, lo, float(Z[row, col]), lat, lon, alt)
        assert float(w.z(x, y)) == pytest.approx(up, abs=0.01), (col, row)
    b = w.bounds  # the world lies inside the DEM's footprint, and nearly fills it (grid convergence ~1 deg here)
    assert b[1] - b[0] > 0.95 * 239 * 0.25 and b[3] - b[2] > 0.95 * 159 * 0.25


def _bad_tif(tmp_path, kind):
    p = tmp_path / "dem.tif"
    if kind == "no_crs":
        import warnings

        import rasterio
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(p, "w", driver="GTiff", width=8, height=8, count=1, dtype="float32") as ds:
            ds.write(np.zeros((8, 8), "float32"), 1)
    elif kind == "nodata":
        write_dem(p, 16, 16, z=lambda E, N: np.where(E > E.mean(), -9999.0, 240.0), nodata=-9999.0)
    elif kind == "nan":
        write_dem(p, 16, 16, z=lambda E, N: np.where(N > N.mean(), np.nan, 240.0))
    elif kind == "truncated":
        write_dem(p, 64, 64)
        p.write_bytes(p.read_bytes()[:2000])
    elif kind == "not_tiff":
        p.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    return p


BAD_TIFS = [("no_crs", "has no coordinate reference system"), ("nodata", "has 128 nodata or non-finite heights"),
            ("nan", "nodata or non-finite heights"), ("truncated", "truncated or corrupt"),
            ("not_tiff", "is not a TIFF")]


@pytest.mark.parametrize("kind,words", BAD_TIFS, ids=[k for k, _ in BAD_TIFS])
def test_a_bad_geotiff_is_one_line_and_exit_2(tmp_path, capsys, kind, words):
    tif = _bad_tif(tmp_path, kind)
    yaml = _write(tmp_path, "ground: {heightmap: {file: dem.tif}}\n")
    with pytest.raises(TerrainError) as err:
        load_world(yaml)
    assert "\n" not in str(err.value) and words in str(err.value) and str(tif) in str(err.value)
    assert cli_main(["world", str(yaml)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
