"""GeoTIFF DEMs for the heightmap tests, written with rasterio in UTM zone 32N near the bundled config's origin."""
from __future__ import annotations

import numpy as np

LAT0, LON0 = 44.956833, 7.557210  # the bundled config's geodetic origin (paper Fig. 13), in UTM zone 32N


def utm32(lat, lon):
    """UTM zone 32N easting and northing (PROJ, through rasterio) of latitudes and longitudes."""
    from rasterio.warp import transform
    e, n = transform("EPSG:4326", "EPSG:32632", np.ravel(lon).tolist(), np.ravel(lat).tolist())
    return np.array(e), np.array(n)


def pixel_utm(tr, col, row) -> tuple[float, float]:
    """Easting and northing of fractional pixel-corner coordinates (the DEM's affine transform)."""
    return tr.a * col + tr.b * row + tr.c, tr.d * col + tr.e * row + tr.f


def write_dem(path, width=240, height=160, px=0.25, z=None, crs="EPSG:32632", nodata=None):
    """A float32 GeoTIFF in UTM 32N centred on the config's origin, *px* m pixels; *z*(E, N) its heights
    (default: a tilted plane with waves)."""
    import rasterio
    from rasterio.transform import from_origin
    e0, n0 = utm32(LAT0, LON0)
    tr = from_origin(float(e0[0]) - width * px / 2, float(n0[0]) + height * px / 2, px, px)
    c, r = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    E, N = pixel_utm(tr, c, r)
    if z is None:
        z = lambda E, N: 240.0 + 0.04 * (E - e0[0]) - 0.03 * (N - n0[0]) + 0.2 * np.sin((E - e0[0]) / 3.0)  # noqa
    Z = z(E, N).astype("float32")
    with rasterio.open(path, "w", driver="GTiff", width=width, height=height, count=1, dtype="float32", crs=crs,
                       transform=tr, nodata=nodata) as ds:
        ds.write(Z, 1)
    return tr, Z
