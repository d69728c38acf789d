"""Terrain builders.  All dimensions in metres; x is the direction of travel."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import TerrainError
from .iso8608 import iso_profile

GROUND = 'contype="1" conaffinity="2" condim="3" friction="{mu} 0.005 0.0001" rgba="{rgba}"'
TRACK_START = -0.7  # world x of base_link at the start (front road wheel ~ -0.05)
FRONT_REACH = 0.65  # base_link to the front of the belt, for placing obstacles (run-up)


@dataclass
class Terrain:
    name: str
    description: str
    assets: str = ""
    geoms: str = ""
    profile_x: np.ndarray | None = None  # sampled height profile (for metrics and checks)
    profile_h: np.ndarray | None = None
    start_x: float = TRACK_START
    start_z: float = 0.0
    slope: float = 0.0  # rad, ground grade (positive uphill in +x)
    facts: dict = field(default_factory=dict)
    feature_x: float | None = None  # where the obstacle is, for plots
    world: object = None  # a 2-D world (terrain.world.World) under a height-field window (terrain.window), or None
    lattice: object = None  # its samples (terrain.window.Lattice), shared by the windows of this terrain

    def height(self, x, y=0.0) -> np.ndarray:
        """The ground's height at x (a 2-D world's at (x, y); a 1-D terrain is the same at every y)."""
        if self.world is not None:
            return self.world.z(x, y)
        x = np.asarray(x, dtype=float)
        if self.profile_x is None:
            return np.tan(self.slope) * x
        return np.interp(x, self.profile_x, self.profile_h)


def _ground(mu: float, rgba: str = "0.45 0.42 0.38 1") -> str:
    return GROUND.format(mu=mu, rgba=rgba)


def _plane(mu: float, z: float = 0.0, name: str = "ground") -> str:
    return f'<geom name="{name}" type="plane" size="60 20 0.1" pos="0 0 {z:.6f}" {_ground(mu)}/>'


def _hfield_terrain(name: str, desc: str, x: np.ndarray, h: np.ndarray, mu: float, width: float = 2.0,
                    **kw) -> Terrain:
    """A height field along x (2 rows along y: extruded), on top of a plane at min(h)."""
    if len(x) < 4:
        raise TerrainError(f"terrain '{name}' needs at least 4 profile samples, got {len(x)}")
    dx = np.diff(x)
    if np.any(dx <= 0) or np.ptp(dx) > 1e-9 * max(1.0, float(np.max(dx))) + 1e-12:
        raise TerrainError(f"terrain '{name}': profile samples must be equally spaced and increasing")
    hmin, hmax = float(h.min()), float(h.max())
    span = max(hmax - hmin, 1e-6)
    elev = (h - hmin) / span
    ncol = len(x)
    rows = " ".join(f"{v:.6f}" for v in np.concatenate([elev, elev]))
    rx = (x[-1] - x[0]) / 2.0
    cx = (x[-1] + x[0]) / 2.0
    assets = (f'<hfield name="{name}_hf" nrow="2" ncol="{ncol}" size="{rx:.6f} {width / 2:.6f} {span:.6f} 0.05" '
              f'elevation="{rows}"/>')
    geoms = (f'<geom name="{name}_hfield" type="hfield" hfield="{name}_hf" pos="{cx:.6f} 0 {hmin:.6f}" {_ground(mu)}/>'
             + _plane(mu, z=min(hmin, 0.0) - 1e-4, name="ground"))
    return Terrain(name, desc, assets, geoms, profile_x=x, profile_h=h, **kw)


def flat(mu: float = 0.9, **_) -> Terrain:
    return Terrain("flat", "flat hard ground", geoms=_plane(mu),
                   profile_x=np.array([-100.0, 100.0]), profile_h=np.zeros(2))


def strips(mu: float = 0.9, n: int = 24, width: float = 0.06, gap: float = 0.10,
           heights: list[float] | None = None, ramp: float = 1.0, **_) -> Terrain:
    """Track of rigid strips (paper 3.2.1, Fig. 6): 60 mm wide, 100 mm apart, 65-125 mm high.

    The robot rides on the strips' tops, its belt bridging the gaps, so the track starts with a ramp
    up to the first strip and ends with one down.  Fig. 6 (heights of the first five strips) is not
    in the text: the heights here rise and fall between 65 and 125 mm in 10 mm steps (assumed).
    """
    if heights is None:
        cycle = [0.065 + 0.010 * k for k in range(7)] + [0.115 - 0.010 * k for k in range(5)]
        heights = [cycle[i % len(cycle)] for i in range(n)]
    if width <= 0 or gap <= 0 or any(hh <= 0 for hh in heights) or ramp <= 0:
        raise TerrainError(f"strips: width {width}, gap {gap}, ramp {ramp} and heights must be positive")
    x0 = TRACK_START + FRONT_REACH + 0.2 + ramp
    length = len(heights) * (width + gap) - gap
    g = _ground(mu, "0.6 0.6 0.65 1")
    geoms = [_plane(mu)]
    px, ph = [-100.0, x0 - ramp], [0.0, 0.0]
    for name, xa, xb, ha, hb in (("ramp_up", x0 - ramp, x0, 0.0, heights[0]),
                                 ("ramp_down", x0 + length, x0 + length + ramp, heights[-1], 0.0)):
        ang = math.atan2(hb - ha, xb - xa)
        half = math.hypot(xb - xa, hb - ha) / 2
        th = 0.02
        cx = (xa + xb) / 2 + math.sin(ang) * th
        cz = (ha + hb) / 2 - math.cos(ang) * th
        q = (math.cos(-ang / 2), 0.0, math.sin(-ang / 2), 0.0)
        geoms.append(f'<geom name="{name}" type="box" size="{half:.5f} 1.0 {th:.4f}" pos="{cx:.5f} 0 {cz:.5f}" '
                     f'quat="{q[0]:.8f} 0 {q[2]:.8f} 0" {g}/>')
    for i, hh in enumerate(heights):
        xa = x0 + i * (width + gap)
        geoms.append(f'<geom name="strip{i}" type="box" size="{width / 2:.4f} 1.0 {hh / 2:.4f}" '
                     f'pos="{xa + width / 2:.4f} 0 {hh / 2:.4f}" {g}/>')
        px += [xa - 1e-6, xa, xa + width, xa + width + 1e-6]
        ph += [0.0 if i else heights[0], hh, hh, 0.0 if i < len(heights) - 1 else heights[-1]]
    px += [x0 + length + ramp, 100.0]
    ph += [0.0, 0.0]
    return Terrain("strips", f"{len(heights)} rigid strips {width * 1e3:.0f} mm wide, {gap * 1e3:.0f} mm apart, "
                   f"{min(heights) * 1e3:.0f}-{max(heights) * 1e3:.0f} mm high, {ramp:g} m ramps",
                   geoms="".join(geoms), profile_x=np.array(px), profile_h=np.array(ph), feature_x=x0,
                   facts={"strip_width_m": width, "gap_m": gap, "heights_m": [round(h_, 4) for h_ in heights],
                          "length_m": length, "ramp_m": ramp})


def bump(mu: float = 0.9, H: float = 0.035, W: float = 0.070, run_up: float = 0.9, dx: float = 0.002,
         **_) -> Terrain:
    """Sinusoidal bump, Eq. (15): z = H/2 (1 + cos(2 pi (x - x0)/W)) for |x - x0| <= W/2, on the flat road.

    The road is the flat terrain's plane at z = 0; the height field covers the bump alone, its samples outside
    |x - x0| <= W/2 sunk BUMP_SINK below the plane, so a belt on the road touches the plane only (no doubled
    plane + height-field contacts on the run-up, no height-field edge wall to catch a pad)."""
    if not (0 < H <= 0.3) or not (0 < W <= 2.0):
        raise TerrainError(f"bump: H = {H} m and W = {W} m must lie in (0, 0.3] and (0, 2] m")
    if not (0 < dx <= W / 8):
        raise TerrainError(f"bump: sample step dx = {dx} m must lie in (0, W/8 = {W / 8:g}] m")
    x0 = TRACK_START + FRONT_REACH + run_up + W / 2
    n = int(math.ceil(W / 2 / dx))
    x = x0 + dx * np.arange(-n - 2, n + 3)
    u = (x - x0) / W
    h = np.where(np.abs(u) <= 0.5, H / 2 * (1 + np.cos(2 * np.pi * u)), -BUMP_SINK)
    hf = _hfield_terrain("bump", "", x, h, mu)
    geoms = hf.geoms[:hf.geoms.index('<geom name="ground"')] + _plane(mu)
    px = np.concatenate([[-100.0], x[2:-2], [100.0]])
    ph = np.concatenate([[0.0], np.maximum(h[2:-2], 0.0), [0.0]])
    return Terrain("bump", f"sinusoidal bump H {H * 1e3:.0f} mm, W {W * 1e3:.0f} mm, {run_up * 1e3:.0f} mm run-up",
                   hf.assets, geoms, profile_x=px, profile_h=ph, feature_x=x0,
                   facts={"H_m": H, "W_m": W, "x0_m": x0, "run_up_m": run_up})


BUMP_SINK = 0.003  # m: below the plane by more than a belt's penetration into it (~1 mm), so only the bump shows


def ditch(mu: float = 0.9, depth: float = 0.060, length: float = 0.90, run_up: float = 0.3, **_) -> Terrain:
    """Ditch (paper 4.2): as deep as the first road wheel's radius, shorter than the wheelbase, long enough for the
    front to drop in (config ``scenarios.ditch_length``, which the scenario runner passes)."""
    if not (0 < depth <= 0.5) or not (0 < length <= 5.0):
        raise TerrainError(f"ditch: depth {depth} m and length {length} m must lie in (0, 0.5] and (0, 5] m")
    xa = TRACK_START + FRONT_REACH + run_up
    xb = xa + length
    c = _ground(mu)
    geoms = (_plane(mu, z=-depth, name="ground")
             + f'<geom name="ditch_near" type="box" size="{(xa + 50) / 2:.4f} 2 {depth / 2:.4f}" '
               f'pos="{(xa - 50) / 2:.4f} 0 {-depth / 2:.4f}" {c}/>'
             + f'<geom name="ditch_far" type="box" size="25 2 {depth / 2:.4f}" '
               f'pos="{xb + 25:.4f} 0 {-depth / 2:.4f}" {c}/>')
    px = np.array([-100, xa, xa + 1e-6, xb - 1e-6, xb, 100.0])
    ph = np.array([0, 0, -depth, -depth, 0, 0.0])
    return Terrain("ditch", f"ditch {depth * 1e3:.0f} mm deep, {length * 1e3:.0f} mm long", geoms=geoms,
                   profile_x=px, profile_h=ph, feature_x=xa,
                   facts={"depth_m": depth, "length_m": length, "x_start_m": xa})


def step(mu: float = 0.9, height: float = 0.120, run_up: float = 0.3, **_) -> Terrain:
    """Fall from a step (paper 4.3) as high as the first road wheel's diameter; the robot starts on top."""
    if not (0 < height <= 0.6):
        raise TerrainError(f"step: height {height} m must lie in (0, 0.6] m")
    xe = TRACK_START + FRONT_REACH + run_up
    geoms = (_plane(mu, z=0.0) + f'<geom name="step_top" type="box" size="{(xe + 50) / 2:.4f} 2 {height / 2:.4f}" '
             f'pos="{(xe - 50) / 2:.4f} 0 {height / 2:.4f}" {_ground(mu)}/>')
    px = np.array([-100, xe, xe + 1e-6, 100.0])
    ph = np.array([height, height, 0, 0.0])
    return Terrain("step", f"step {height * 1e3:.0f} mm high (robot drives off it)", geoms=geoms, profile_x=px,
                   profile_h=ph, start_z=height, feature_x=xe, facts={"height_m": height, "edge_x_m": xe})


# m: the height field's largest step by default.  Its linear pieces meet in kinks that a wheel rolls over at v / dx:
# at 0.04 m and 0.5 m/s, 12.5 Hz, inside the scenarios' 16.8 Hz bandwidth, they add 22 % to the ISO run's locked
# RMS (0.832 m/s^2 against 0.685 at 0.01 m), so the paper-table run takes config scenarios.iso_height_step; the
# live terrain keeps 0.04 m, since the collision cost grows with the samples under a pad (bench/rtf.py iso: about
# half the real-time factor at 0.01 m).
ISO_DX = 0.04
ISO_N2 = 4.0  # cycles/m: the iso terrain's default band top (0.25 m waves); the paper-table run's is config
# scenarios.iso_top_frequency, an unknown of scenario --sensitivity
ISO_SAMPLES_PER_WAVE = 6  # height-field samples on the band's shortest wave (the step shrinks below max_dx for it)


def iso(mu: float = 0.9, iso_class: str = "F", length: float = 10.0, seed: int = 0, dx: float | None = None,
        band: tuple[float, float] | None = None, max_dx: float = ISO_DX, top_frequency: float = ISO_N2,
        **_) -> Terrain:
    """ISO 8608 random profile (paper 4.4), same under both tracks (the paper's half-vehicle mode).  *band* (None:
    1 / length .. *top_frequency* cycles/m); *dx* (None:
    *max_dx*, or finer to keep ISO_SAMPLES_PER_WAVE samples on the band's shortest wave).  The waves below one band
    top are the same whatever the top: the bins are 1 / length wide from the band's low end, their phases drawn in
    order from *seed*."""
    band = band or (1.0 / length, top_frequency)
    if dx is None:
        dx = min(max_dx, 1.0 / (ISO_SAMPLES_PER_WAVE * band[1])) if band[1] > 0 else max_dx  # band checked below
    p = iso_profile(iso_class, length=length, dx=dx, seed=seed, band=band)
    x_start = TRACK_START + FRONT_REACH + 0.2
    x = p.x + x_start
    h = p.h - p.h[0]
    # Fade the first and last 0.5 m in and out so the robot starts and ends on level ground.
    ramp = np.clip(np.minimum(p.x, p.x[-1] - p.x) / 0.5, 0.0, 1.0)
    h = h * ramp
    n_lead = int(round((x[0] - (TRACK_START - 1.5)) / dx))
    n_tail = int(round(2.0 / dx))
    hs = np.concatenate([np.zeros(n_lead), h, np.zeros(n_tail)])
    xs = (x[0] - n_lead * dx) + dx * np.arange(len(hs))
    t = _hfield_terrain("iso", f"ISO 8608 class {p.iso_class} profile, {length:g} m, band "
                        f"{p.band[0]:.3g}-{p.band[1]:.3g} cycles/m, seed {seed}", xs, hs, mu,
                        feature_x=float(x[0]),
                        facts={"class": p.iso_class, "Gd_n0_m3": p.gd_n0, "band_cycles_per_m": list(p.band),
                               "length_m": length, "seed": seed, "dx_m": dx,
                               "rms_m": float(np.sqrt(np.mean((h - h.mean()) ** 2))),
                               "rms_theory_m": p.rms_theory,
                               "paper_rms_m": 0.0383})
    return t


def slope(mu: float = 0.9, grade_deg: float = 10.0, **_) -> Terrain:
    """A constant slope rising along +x by *grade_deg* degrees."""
    if not (-35.0 <= grade_deg <= 35.0):
        raise TerrainError(f"slope: grade {grade_deg} deg is out of range; allowed -35 .. 35 deg")
    a = math.radians(grade_deg)
    q = (math.cos(-a / 2), 0.0, math.sin(-a / 2), 0.0)
    geoms = (f'<geom name="ground" type="plane" size="60 20 0.1" quat="{q[0]:.8f} {q[1]} {q[2]:.8f} {q[3]}" '
             f'{_ground(mu)}/>')
    return Terrain("slope", f"constant slope {grade_deg:g} deg", geoms=geoms, slope=a,
                   facts={"grade_deg": grade_deg})


TERRAINS: dict[str, Callable[..., Terrain]] = {
    "flat": flat, "strips": strips, "bump": bump, "ditch": ditch, "step": step, "iso": iso, "slope": slope,
}


def terrain_names() -> list[str]:
    return list(TERRAINS)


def make_terrain(name: str, **params) -> Terrain:
    """Build a terrain by name; ``iso_f`` style names pick the ISO class."""
    key = name.lower()
    if key.startswith("iso_") and len(key) == 5:
        params.setdefault("iso_class", key[-1].upper())
        key = "iso"
    if key not in TERRAINS:
        raise TerrainError(f"unknown terrain '{name}'; expected one of {', '.join(TERRAINS)} (or iso_a .. iso_h)")
    try:
        return TERRAINS[key](**params)
    except TypeError as exc:
        raise TerrainError(f"terrain '{name}': bad parameters {params}: {exc}") from None
