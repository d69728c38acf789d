"""Bekker-Wong deformable soil under each belt, behind the ground-law contract (issue 22).

The belt's sample points are those of the shear law (:class:`~.track.ShearTrack`).  The soil is a layer of
depth D (``soil_contact.layer_depth``) over the terrain's geometry, which is lowered by D: each belt geom meets
it through MuJoCo's own (implicit, stable) normal contact, offset by a per-geom margin so that the geom rests on
the soil's surface at depth z_s below the terrain, as Chrono's SCM deforms its mesh under an elastic contact.
(Forces of an explicit pressure-sinkage spring on the 0.32 kg pads would need a step under 1 ms.)  Once per control
period, from the loads of the last physics step, every point

- **sinks** by Bekker's pressure-sinkage law: at the pressure p = N / (b l) over its patch (belt width b, its
  share l of the belt length) the soil yields along the virgin curve p = (k_c/b + k_phi) z^n to the depth
  (p / k_eq)^(1/n) when that is deeper than it has been loaded before (z_u), and otherwise unloads and
  reloads along Wong's rebound line p = p(z_u) - k_u (z_u - z), k_u = k0 + A_u z_u
  (:class:`~.terramechanics.Soil`); a geom's surface is the load-weighted mean of its points' depths;
- **shears** the soil (before every physics step, in C where the shear law's C build is there):
  Janosi-Hanamoto development over K of the Mohr-Coulomb strength c A + N tan(phi), on the shear state of the
  firm law (Wong and Chiang's integral of the slip velocity along the belt), on the hull;
- meets a **compaction resistance**: the work of compacting the strip it moves onto, per metre travelled,
  b (W(z) - W(z_ref)) with W(z) = k_eq z^(n+1) / (n+1) the virgin curve's work per area and z_ref the depth the
  points ahead of it (along its side's motion over the ground) left, or the rut of earlier passes ahead of the
  side's front, opposing the motion, on the hull.  Summed over a track on fresh soil under uniform pressure
  this is Wong's R_c = b p0 z0 / (n + 1): it emerges from the sinkage, it is not an added coefficient.

The period's update runs in C (``_soil.c``, built with the shear law's C build) where that is there, the same
steps in the same order as the numpy methods below, which stay the reference.

The soil keeps its state: the deepest sinkage each grid cell has been loaded to (z_u), on a grid of spacing
``soil_contact.grid_spacing`` stored in 16 x 16 tiles that exist only where the soil has deformed (as Chrono's
SCM moved its deformed nodes into tiles, projectchrono/chrono pull request 817), so memory grows with the
ruts, not with the field.  A wheel that follows another, or a second pass in the same rut, loads compacted soil
along the rebound line and sinks less.

The sinkage reported is the soil's (z_s); the belt's bottom sits below it by MuJoCo's contact compliance, the
same as on firm ground.  Modifiers: slip_k adds to the soil's K as on firm ground (:func:`.ground.shear_config`,
tan(phi) for mu); lateral_mu_add scales the shear across the belt.  Not modelled: bulldozing of a berm, slip-
sinkage, lateral compaction of a sliding belt, contact of the hull with the soil (the hull meets the rigid bed
only, D below the surface).
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from .contracts import BeltInput, EffectAction, GroundForces, GroundModifiers
from ..model.contact import map_contact
from .friction import coulomb_mu
from .ground import GroundLaw, c_period, shear_config

TILE = 16  # cells a tile side
# the soil's under-relaxation against the robot's bounce on it: half the explicit coupling's stability bound
# (SoilLaw._relaxation)
G_MAX = 0.5

# soil_contact keys and their allowed ranges (config/polibot.yaml carries the values and their sources)
LIMITS = {"grid_spacing": (0.002, 0.1), "layer_depth": (0.05, 1.0), "yield_time": (1e-3, 0.5), "v_resist": (1e-4, 0.5),
          "shear_relaxation": (1e-4, 1.0), "rut_height": (1e-4, 0.05)}


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays (np.cross costs several times more on small arrays)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _pencil_eigvals(S, M) -> list[float]:
    """The eigenvalues of the symmetric pencil S - lambda M (S positive semi-definite, M positive definite; 3 x 3,
    rows of plain floats): the roots of det(S - lambda M) = det S - lambda tr(adj(S) M) + lambda^2 tr(adj(M) S)
    - lambda^3 det M, all real, by the trigonometric solution of the cubic (numpy.linalg costs more on a 3 x 3
    than all the rest of SoilLaw._relaxation)."""
    (a, b, c), (_, e, f), (_, _, i) = S
    (A, B, C), (_, E, F), (_, _, II) = M
    sa, sb, sc, se, sf, si = e * i - f * f, c * f - b * i, b * f - c * e, a * i - c * c, b * c - a * f, a * e - b * b
    ma, mb, mc, me, mf, mi = E * II - F * F, C * F - B * II, B * F - C * E, A * II - C * C, B * C - A * F, A * E - B * B
    det_s, det_m = a * sa + b * sb + c * sc, A * ma + B * mb + C * mc
    c1 = sa * A + se * E + si * II + 2.0 * (sb * B + sc * C + sf * F)  # tr(adj(S) M), both symmetric
    c2 = ma * a + me * e + mi * i + 2.0 * (mb * b + mc * c + mf * f)
    # lambda^3 + a3 lambda^2 + b3 lambda + c3 = 0
    a3, b3, c3 = -c2 / det_m, c1 / det_m, -det_s / det_m
    p = b3 - a3 * a3 / 3.0
    q = 2.0 * a3 ** 3 / 27.0 - a3 * b3 / 3.0 + c3
    if p >= 0.0:  # a triple root (p = q = 0 in exact arithmetic)
        return [-a3 / 3.0] * 3
    r = math.sqrt(-p / 3.0)
    phi = math.acos(max(-1.0, min(1.0, 3.0 * q / (2.0 * p * r))))
    return [2.0 * r * math.cos((phi - 2.0 * math.pi * kk) / 3.0) - a3 / 3.0 for kk in range(3)]


class RutGrid:
    """The deepest sinkage z_u (m) each cell of a horizontal grid has been loaded to.  Stored in tiles of TILE x TILE
    cells that exist only where the soil has deformed; the tiles around the robot are mirrored in a dense window
    (re-centred when the robot leaves it, its deformed tiles written back), so a read or a write is one array
    index, whatever the field's size.  Cells never touched read 0 (virgin soil)."""

    def __init__(self, dx: float, window_m: float = 5.0):
        self.dx = float(dx)
        self.tiles: dict[tuple[int, int], np.ndarray] = {}
        self.W = TILE * max(16, int(math.ceil(window_m / self.dx / TILE)))  # window side, cells
        self.win: np.ndarray | None = None
        self.w0 = (0, 0)  # the window's first cell (a tile corner)
        self.recentred = 0

    def _cells(self, x, y):
        return np.floor(np.asarray(x) / self.dx).astype(np.int64), np.floor(np.asarray(y) / self.dx).astype(np.int64)

    def _ensure(self, ix, iy) -> None:
        if ix.size == 0:
            return
        x0, y0 = self.w0
        lo_x, hi_x, lo_y, hi_y = int(ix.min()), int(ix.max()), int(iy.min()), int(iy.max())
        if self.win is not None and lo_x >= x0 and hi_x < x0 + self.W and lo_y >= y0 and hi_y < y0 + self.W:
            return
        if hi_x - lo_x >= self.W - TILE or hi_y - lo_y >= self.W - TILE:
            raise ValueError(f"rut grid: points span {hi_x - lo_x} x {hi_y - lo_y} cells, more than the window's "
                             f"{self.W}")
        self._flush()
        T = TILE
        x0 = ((lo_x + hi_x) // 2 - self.W // 2) // T * T
        y0 = ((lo_y + hi_y) // 2 - self.W // 2) // T * T
        self.w0 = (x0, y0)
        self.win = np.zeros((self.W, self.W))
        n = self.W // T
        for (tx, ty), t in self.tiles.items():
            i, j = tx - x0 // T, ty - y0 // T
            if 0 <= i < n and 0 <= j < n:
                self.win[i * T:(i + 1) * T, j * T:(j + 1) * T] = t
        self.recentred += 1

    def _flush(self) -> None:
        """The window's deformed tiles back into the store."""
        if self.win is None:
            return
        T, (x0, y0) = TILE, self.w0
        n = self.W // T
        blocks = self.win.reshape(n, T, n, T)
        for i, j in zip(*np.nonzero(blocks.max(axis=(1, 3)) > 0.0)):
            self.tiles[(x0 // T + int(i), y0 // T + int(j))] = blocks[i, :, j, :].copy()

    def _stencil(self, x, y):
        """The 2 x 2 cells around each point (cell centres at (i + 1/2) dx) in the window, and the point's place
        between their centres (0 .. 1 along x and y)."""
        u = np.asarray(x, float) / self.dx - 0.5
        v = np.asarray(y, float) / self.dx - 0.5
        i0, j0 = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
        self._ensure(np.concatenate([i0, i0 + 1]), np.concatenate([j0, j0 + 1]))
        return i0 - self.w0[0], j0 - self.w0[1], u - i0, v - j0

    def read(self, x, y) -> np.ndarray:
        """z_u at each point, bilinear between the cell centres: continuous in the point's place (a nearest-cell
        read jumped as a belt point crossed from a compacted cell to a fresh one)."""
        i, j, fx, fy = self._stencil(x, y)
        w = self.win
        return ((1 - fx) * ((1 - fy) * w[i, j] + fy * w[i, j + 1])
                + fx * ((1 - fy) * w[i + 1, j] + fy * w[i + 1, j + 1]))

    def raise_to(self, x, y, z_u) -> None:
        """The 2 x 2 cells around each point (x, y) to at least z_u, so a read there gives z_u back."""
        i, j, _fx, _fy = self._stencil(x, y)
        z = np.asarray(z_u, float)
        for di in (0, 1):
            for dj in (0, 1):
                np.maximum.at(self.win, (i + di, j + dj), z)

    @property
    def n_tiles(self) -> int:
        """Tiles that hold deformed soil (the window's included)."""
        self._flush()
        return len(self.tiles)

    @property
    def nbytes(self) -> int:
        """Memory of the stored tiles and the window."""
        self._flush()
        return sum(t.nbytes for t in self.tiles.values()) + (self.win.nbytes if self.win is not None else 0)

    def total(self) -> float:
        """The sum of z_u over all cells (m): times dx^2, the rut volume."""
        self._flush()
        return float(sum(t.sum() for t in self.tiles.values()))

    def clear(self) -> None:
        self.tiles.clear()
        self.win = None


def _settings(cfg) -> dict:
    """The config's soil_contact values, each checked against LIMITS (one line naming the key)."""
    from ..errors import ConfigError
    sc = {}
    for k, (lo, hi) in LIMITS.items():
        v = cfg[f"soil_contact.{k}"]
        if not (isinstance(v, (int, float)) and lo <= v <= hi):
            raise ConfigError(f"soil_contact.{k} = {v!r} is out of range; expected {lo:g} .. {hi:g}")
        sc[k] = float(v)
    return sc


class SoilMap:
    """Which ground lies where: *zones* of soil along the terrain's x, (x_from, x_to, soil), and *default* outside
    them (a Soil, or None for firm ground).  ``SoilMap.strip("sandy_loam", 2.0, 4.0, cfg)``: a strip of soil
    across firm ground.  A belt geom takes the ground under its centre."""

    def __init__(self, zones=(), default=None):
        self.zones = [(float(a), float(b), s) for a, b, s in zones]
        for a, b, _ in self.zones:
            if not (math.isfinite(a) and math.isfinite(b) and a < b):
                raise ValueError(f"soil zone {a!r} .. {b!r}: expected finite x_from < x_to")
        self.default = default
        self.soils = [default] + [s for _, _, s in self.zones]  # index 0: outside every zone

    @classmethod
    def strip(cls, soil, x_from: float, x_to: float, cfg=None) -> SoilMap:
        if isinstance(soil, str):
            from ..config import load_config
            from .terramechanics import soil_from_config
            soil = soil_from_config(cfg if cfg is not None else load_config(), soil)
        return cls([(x_from, x_to, soil)], None)

    def index(self, x: np.ndarray) -> np.ndarray:
        """The ground under each x: 0 the default, k + 1 the k-th zone (the last zone listed wins)."""
        out = np.zeros(len(x), dtype=int)
        for k, (a, b, _) in enumerate(self.zones):
            out[(x >= a) & (x < b)] = k + 1
        return out

    @property
    def name(self) -> str:
        parts = [f"{s.name if s is not None else 'firm'} {a:g}..{b:g} m" for a, b, s in self.zones]
        return f"{self.default.name if self.default is not None else 'firm'}" + (f" ({', '.join(parts)})"
                                                                                if parts else "")


class SoilLaw(GroundLaw):
    name = "soil"

    def __init__(self, model, data, info, cfg, soil, modifiers: GroundModifiers = GroundModifiers(),
                 sides=("left", "right"), terrain=None):
        super().__init__(model, data, info, cfg, modifiers)
        from .track import ShearTrack
        self.map = soil if isinstance(soil, SoilMap) else SoilMap((), soil)
        soils = [x for x in self.map.soils if x is not None]
        if not soils:
            raise ValueError("a SoilLaw needs a soil somewhere; firm ground everywhere is FirmShear")
        self.soil = soil = self.map.default if self.map.default is not None else soils[0]  # the soil it reports
        self.terrain = terrain
        self._plane_n = None
        sc = _settings(cfg)
        base = cfg.copy()
        # the shear law's K is the soil's; its mu (the Kelvin-Voigt lead, the slip modifier's mapping) tan(phi)
        base.set("track_ground.shear_modulus_K", soil.K, source=f"soil {soil.name}")
        base.set("contact.mu_static", math.tan(soil.phi), source=f"soil {soil.name}: tan(phi)")
        base.set("track_ground.unload_relaxation", sc["shear_relaxation"],
                 source="soil_contact.shear_relaxation: the belt between the wheels stays on the soil")
        # a skid resistance adds to the soil's strength per unit load at the robot's own pressure, c / p0 + tan(phi)
        from .terramechanics import uniform_track_pressure
        mu_ref = math.tan(soil.phi) + soil.c / uniform_track_pressure(cfg)
        self.track = tr = ShearTrack(model, data, info, shear_config(base, modifiers, mu_ref), sides)
        self.traction = tr.traction
        self.hull = int(info.hull_body)
        self.b = float(cfg["track.belt_width"])
        self.dx, self.v_r, self.D, self.tau = sc["grid_spacing"], sc["v_resist"], sc["layer_depth"], sc["yield_time"]
        self.h_rut = sc["rut_height"]
        # a point's share in the side's motion and in the compaction grows with its load up to this (the shear
        # law's own unload_load): continuous in the load, where "loaded or not" made the run jump with it
        self.N_ref = float(cfg["track_ground.unload_load"])
        # the contact's own stiffness (N/m), a plate's static load over MuJoCo's static penetration: a plate's
        # support is its soil in series with it, no stiffer (_relaxation)
        cm = map_contact(cfg, cfg["simulation.timestep"])
        self.k_c = cm.load_per_contact / cm.static_penetration_mujoco
        self.l = tr.cell_lengths()  # belt length each point stands for (m)
        self._w_scale = 1.0 / (self.N_ref * tr.count)  # a geom's load to its loaded share
        # each point's patch: its geom's straight length shared equally among its points (the load spread of
        # ShearTrack.loads is linear over the points with equal shares at uniform load)
        half = model.geom_size[tr.geoms, 1]
        self.area = self.b * (2 * half / tr.count)[tr.pt_geom]
        self.area_g = self.b * 2 * half
        nb = max(1, int(math.ceil(self.b / self.dx)))  # sub-samples across the belt, one per cell
        self.across = ((np.arange(nb) + 0.5) / nb - 0.5) * self.b
        self.grid = RutGrid(self.dx)
        self._side_pts = [np.flatnonzero(tr.pt_side == k) for k in (0, 1)]
        self.bodies = np.array([self.hull])
        self._lower_bed()
        self._mass, self._inertia = self._composite_inertia()
        self._F = np.ones((3, len(self.track.geoms)))
        # the bed's distance from the surface along the surface's normal, per D: 1 under a plane; cos(slope) under
        # a height field lowered straight down (set from the profile's slope at each belt geom)
        self._bed = np.ones(tr.n_geom)
        self._hfield_bed = terrain is not None and terrain.profile_x is not None
        self._geom_pts = [np.flatnonzero(tr.pt_geom == k) for k in range(tr.n_geom)]
        first = tr.start[tr.pt_geom]
        i_in = np.arange(tr.n) - first
        self._inner = ((i_in > 0) & (i_in < tr.count[tr.pt_geom] - 1)).astype(float)
        self._n_inner = np.bincount(tr.pt_geom, self._inner, tr.n_geom)
        self.z = np.zeros(tr.n)  # each point's soil depth below the surface (m)
        self.p_f = np.zeros(tr.n)  # the pressure the soil has taken up (its contact pressure, lagged by tau)
        self.z_s = np.zeros(tr.n_geom)  # each belt geom's surface depth
        self.resist = np.zeros(tr.n)
        self.cohesion = soil.c * self.area  # c A per point: the strength a loaded point has at zero load
        self.tan_phi = math.tan(soil.phi)
        self._zone = self._zone_tables(cfg, base, modifiers, sc)
        self._zoned = len(self.map.soils) > 1
        self._mu = (cfg["contact.mu_static"], cfg["contact.mu_dynamic"], cfg["contact.v_stiction"],
                    cfg["contact.v_friction"])
        self._per_point_state(cfg)
        self._set_margins(now=True)
        self._law_g = self._geom_law()
        self._c = self._bind_c()

    def _lower_bed(self) -> None:
        """The rigid bed D below the soil's surface (each belt geom rests on the surface through its margin): each
        world geom moved along its own z axis, a plane along its normal, a height field straight down."""
        model = self.model
        self._world = np.flatnonzero(model.geom_bodyid == 0)
        for gw in self._world:
            zax = np.zeros(9)
            mujoco.mju_quat2Mat(zax, model.geom_quat[gw])
            model.geom_pos[gw] -= self.D * zax[[2, 5, 8]]
        model.geom_sameframe[self._world] = 0  # a geom "in its body's frame" ignores geom_pos

    def _zone_tables(self, cfg, base, modifiers, sc) -> dict:
        """Per zone: Bekker's and Mohr-Coulomb's parameters (a firm zone: no sinkage, the firm shear law's
        strength, K, release and lead)."""
        from .track import shear_params
        tr, soil = self.track, self.soil
        dK = shear_config(base, modifiers)["track_ground.shear_modulus_K"] - soil.K  # the slip modifier's share
        K_firm = shear_config(cfg, modifiers)["track_ground.shear_modulus_K"]
        return {
            "firm": np.array([z is None for z in self.map.soils]),
            "k_eq": np.array([z.k_eq(self.b) if z else 0.0 for z in self.map.soils]),
            "n": np.array([z.n if z else 1.0 for z in self.map.soils]),
            "k0": np.array([z.k0 if z else 0.0 for z in self.map.soils]),
            "A_u": np.array([z.A_u if z else 0.0 for z in self.map.soils]),
            "c": np.array([z.c if z else 0.0 for z in self.map.soils]),
            "tan_phi": np.array([math.tan(z.phi) if z else 0.0 for z in self.map.soils]),
            "K": np.array([z.K + dK if z else K_firm for z in self.map.soils]),
            "tau_r": np.array([sc["shear_relaxation"] if z else cfg["track_ground.unload_relaxation"]
                               for z in self.map.soils]),
            # the Kelvin-Voigt lead of the shear law (track.shear_params) with each ground's mu and K
            "tau_d": np.array([tr.p["tau_d"] if z else shear_params(shear_config(cfg, modifiers))["tau_d"]
                               for z in self.map.soils]),
        }

    def _per_point_state(self, cfg) -> None:
        """Each point's ground and the period's accumulators, bound to the C law where it runs."""
        tr = self.track
        # each point's ground this period (the zone under its geom's centre), updated in place (the C law reads them)
        self.zone_g = np.zeros(tr.n_geom, dtype=int)
        self.tanphi_p = np.full(tr.n, self.tan_phi)
        self.K_p = np.full(tr.n, tr.p["K"])
        self.firm_p = np.zeros(tr.n, dtype=np.int32)
        self.tau_r_p = np.full(tr.n, tr.p["tau_r"])
        self.tau_d_p = np.full(tr.n, tr.p["tau_d"])
        self._n_sub = max(1, int(round(cfg["simulation.control_period"] / self.model.opt.timestep)))
        self.N_acc = np.zeros(tr.n)  # each point's load summed over the period's physics steps
        self.rut = np.zeros(tr.n)  # each point's share lying in its rut this period (_rut_share)
        self._n_acc = 0
        self._m0 = np.full(tr.n_geom, self.D)  # the belt geoms' margins at the period's start and end
        self._m1 = self._m0.copy()
        self._step = 0
        if tr.c is not None:
            tr.c.ctx.mu_s = self._mu[0]  # a firm zone's Coulomb law (base's mu_static is tan(phi), for tau_d)
            tr.c.set_soil(self.cohesion, self.tan_phi, self.N_acc, self._m0, self._m1,
                          (self.tanphi_p, self.K_p, self.tau_r_p, self.tau_d_p, self.firm_p) if self._zoned
                          else None, self.rut)

    def _geom_law(self) -> dict:
        """Each belt geom's ground this period (its zone's k_eq, n, k0, A_u, firm), arrays the C update reads,
        written in place (_set_zone)."""
        ng = self.track.n_geom
        law = {k: np.zeros(ng) for k in ("k_g", "n_g", "k0_g", "Au_g")}
        law["firm_g"] = np.zeros(ng, dtype=np.int32)
        self._set_zone(self.zone_g, law)
        return law

    def _set_zone(self, zone, law) -> None:
        Z = self._zone
        law["k_g"][:], law["n_g"][:] = Z["k_eq"][zone], Z["n"][zone]
        law["k0_g"][:], law["Au_g"][:], law["firm_g"][:] = Z["k0"][zone], Z["A_u"][zone], Z["firm"][zone]

    def _bind_c(self):
        """The C update of the period (shear_c.CSoil) on the shear law's C build, or None (the numpy path)."""
        tr, t = self.track, self.terrain
        if tr.c is None:
            return None
        from .shear_c import CSoil
        profile = t is not None and t.profile_x is not None
        px = np.ascontiguousarray(t.profile_x if profile else np.zeros(1), dtype=float)
        ph = np.ascontiguousarray(t.profile_h if profile else np.zeros(1), dtype=float)
        self._inertia_flat = np.ascontiguousarray(self._inertia, dtype=float).reshape(9)
        consts = {"nb": len(self.across), "surf": int(profile), "nprof": len(px), "hbed": int(self._hfield_bed),
                  "dx": self.dx, "N_ref": self.N_ref, "h_rut": self.h_rut, "v_r": self.v_r, "b": self.b, "D": self.D,
                  "k_c": self.k_c, "tau": self.tau,
                  "slope": float(t.slope) if t is not None and not profile else 0.0, "g_max": G_MAX, "mass": self._mass}
        f = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        arrays = {"inertia": self._inertia_flat, "across": f(self.across), "l": f(self.l), "area": f(self.area),
                  "area_g": f(self.area_g), "inner": f(self._inner), "n_inner": f(self._n_inner), "prof_x": px,
                  "prof_h": ph, "w_scale": f(self._w_scale), **self._law_g, "p_f": self.p_f, "z": self.z,
                  "z_s": self.z_s, "resist": self.resist, "rut": self.rut, "bed": self._bed, "m0": self._m0,
                  "m1": self._m1}
        # how far a cell the update reads lies from a belt geom's centre: along the geom, down to the belt's bottom,
        # across half the belt, ahead of the front by its cell and 1.5 dx; and two cells for the stencil
        half = self.model.geom_size[tr.geoms, 1]
        self._reach = float(half.max() + tr.pt_radius.max() + self.b / 2 + self.l.max() / 2 + 3.5 * self.dx)
        return CSoil(tr.c, consts, arrays)

    def reset(self) -> None:
        self.track.reset()
        self.grid.clear()
        self.z[:] = 0.0
        self.z_s[:] = 0.0
        self.p_f[:] = 0.0
        self.N_acc[:] = 0.0
        self._n_acc = 0
        self.resist[:] = 0.0
        self._set_margins(now=True)

    def _set_margins(self, now: bool = False) -> None:
        """The period's margins: from where they are to the new surface, ramped over its physics steps (*now*: at
        once, as after a reset)."""
        if now:
            self.model.geom_margin[self.track.geoms] = self.D * self._bed - self.z_s
        self._m0[:] = self.model.geom_margin[self.track.geoms]
        self._m1[:] = self.D * self._bed - self.z_s
        self._step = 0

    def _surface(self, x):
        """Soil surface height and unit normal (n, 3) at the points' x (the terrain's profile; a plane: its grade)."""
        t = self.terrain
        if t is None or t.profile_x is None:  # a plane: one normal
            a = 0.0 if t is None else t.slope
            if self._plane_n is None or len(self._plane_n) != len(x):
                self._plane_n = np.tile([-math.sin(a), 0.0, math.cos(a)], (len(x), 1))
            return (np.zeros_like(x) if t is None else t.height(x)), self._plane_n
        e = 1e-3
        h = t.height(x)
        hp = (t.height(x + e) - t.height(x - e)) / (2 * e)
        nn = np.sqrt(1.0 + hp * hp)
        return h, np.stack([-hp / nn, np.zeros_like(hp), 1.0 / nn], axis=1)

    # ------------------------------------------------------------------ the contract
    def begin_period(self, view, voltage: bool, belt_scale) -> EffectAction:
        """The soil's state, once per control period from the last physics step's loads: sinkage (the belt geoms'
        margins), ruts, and the compaction resistance, a wrench on the hull for the period."""
        w = self._soil_update(view.control_period)
        return EffectAction() if w is None else EffectAction(wrench=w)

    def forces(self, inp: BeltInput) -> GroundForces:
        """The shear forces of one physics step (numpy; the C build in run_period gives the same)."""
        tr = self.track
        self._step += 1
        f = min(1.0, self._step / self._n_sub)
        self.model.geom_margin[tr.geoms] = self._m0 + (self._m1 - self._m0) * f
        N, nrm = tr.loads()
        P, axis, vel, vb = tr.slip_kinematics(nrm, inp.belt_speed)
        if not self._zoned:
            jn, jdot = tr.advance_shear(inp.dt, vel, vb, N, nrm, rut=self.rut)
        if self._zoned:
            K = self.K_p
            jn, jdot = tr.advance_shear(inp.dt, vel, vb, N, nrm, K, self.tau_r_p, rut=self.rut)
            firm = self.firm_p.astype(bool)
            mu = coulomb_mu(np.linalg.norm(vel, axis=1), *self._mu)
            strength = np.where(firm, N * mu, self._cohesion_at(N) + N * self.tanphi_p)
            tr.tangential(jn, jdot, strength, N, nrm, axis, P, K, self.tau_d_p)
        else:
            tr.tangential(jn, jdot, self._cohesion_at(N) + N * self.tan_phi, N, nrm, axis, P)
        self.N_acc += N
        self._n_acc += 1
        return GroundForces(tr.traction.copy(), self.bodies, tr.wrench.copy()[None, :])

    def run_period(self, n_sub, voltage, belt_scale, r, dof, base_wrench) -> bool:
        if not c_period(self.track, n_sub, voltage, belt_scale, r, dof, base_wrench):
            return False
        self._n_acc += n_sub
        return True

    def _cohesion_at(self, N):
        """Each point's cohesive strength c A, taken up with its load over the shear law's N_r (as its shear
        is): continuous in N where the contact begins (a step of c A there made the run jump with it)."""
        return self.cohesion * np.clip(N / self.N_ref, 0.0, 1.0)

    def _footprints(self, N):
        """The belt's bottom points B, their sub-samples across the belt Q, the surface normals, the horizontal
        velocities, which points are loaded, each side's direction of motion and its points front first, the rut
        under each sub-sample and the rut ahead of each side's front (one read of the grid)."""
        tr, d = self.track, self.data
        g = tr.pt_gid
        axis = d.geom_xmat[g].reshape(-1, 3, 3)[:, :, 2]
        A = d.geom_xpos[g] + axis * tr.pt_u[:, None]  # points on the belt geoms' axes
        h_s, nrm = self._surface(A[:, 0])
        B = A - nrm * tr.pt_radius[:, None]  # the belt's bottom under each point
        lat = _cross(nrm, axis)
        lat /= np.maximum(np.sqrt(np.einsum("ij,ij->i", lat, lat)), 1e-12)[:, None]
        Q = B[:, None, :] + lat[:, None, :] * self.across[None, :, None]  # sub-samples across the belt
        v = tr.body_velocity(B)
        vh = v - np.einsum("ij,ij->i", v, nrm)[:, None] * nrm
        loaded = np.clip(N / self.N_ref, 0.0, 1.0)  # each point's weight: 0 unloaded .. 1 past N_ref
        # each side's motion over the ground, and the cells ahead of its front (untouched by this pass)
        d_side = np.zeros((2, 3))
        orders, ahead = [], []
        for side in (0, 1):
            idx = self._side_pts[side]
            w = loaded[idx]
            mv = (w[:, None] * vh[idx]).sum(axis=0) / w.sum() if w.sum() > 0 else np.zeros(3)
            d_side[side] = mv / max(math.sqrt(float(mv @ mv)), 1e-12)
            order = idx[np.argsort(-(B[idx] @ d_side[side]))]  # front (along the motion) first
            orders.append(order)
            ahead.append(Q[order[0]] + d_side[side] * (self.l[order[0]] / 2 + 1.5 * self.dx))
        nq = Q.shape[0] * Q.shape[1]
        pts = np.concatenate([Q.reshape(-1, 3)] + ahead)
        cells = self.grid.read(pts[:, 0], pts[:, 1])  # one pass over the tiles
        z_u = cells[:nq].reshape(Q.shape[:2])
        prior = cells[nq:].reshape(2, -1)
        return B, Q, nrm, vh, loaded, d_side, orders, z_u, prior, h_s

    def _rut_share(self, B, h_s, z_u, firm, loaded, d_side) -> None:
        """Each point's share lying in its rut (``rut``, 0 .. 1, read by the shear law's steps this period): 1 where
        the belt's bottom is at or below the rut's floor under it (the surface less the rut depth, the mean across
        the belt), falling linearly to 0 at rut_height above it; at most the largest loaded share (the load over the
        period, over unload_load, clipped to 1) of the points ahead of it along its side's motion (by more than half
        a grid cell; ramped over one), so none ahead of the contact's front; 0 on firm ground.

        Wong's tractive effort takes the shear displacement j = i x from the front of the contact along the whole
        track, gaps between the road wheels included: the bottom run of a belt lies on the soil it sheared, in the
        rut the wheel ahead made, and goes on slipping over it although it carries little or no load there.  The
        model's rigid pads do not sag into the rut as a tensioned belt does (the one from the front idler's contact
        to the first road wheel stands up to 16 mm above it on dry sand), and a point of the shear law takes up slip
        in proportion to its load only (on firm ground the belt between the wheels lifts off): its j started 4.5 mm
        short of i x at the first road wheel at 2.5 % slip, and dry sand's traction (K 25 mm: j well under K) was
        0.77-0.82 of Wong's at 3-10 % slip.  A point in the rut takes up the slip and keeps its shear as a loaded
        one; the belt over the idlers and on its return run (tens of cm up) takes none."""
        gap = B[:, 2] - (h_s - z_u.mean(axis=1))
        share = np.where(firm, 0.0, np.clip(1.0 - gap / self.h_rut, 0.0, 1.0))
        for side, idx in enumerate(self._side_pts):
            # behind the front of the contact as much as a point ahead of it is loaded, "ahead" ramped over one cell
            # (dx) along the side's motion: continuous in the loads and in the points' places (a front that jumped
            # from point to point as they loaded, or as two points of neighbouring geoms swapped places in a turn,
            # made the run jump with it)
            ahead = B[idx] @ d_side[side]
            behind = np.clip(0.5 + (ahead[None, :] - ahead[:, None]) / self.dx, 0.0, 1.0)  # [k, j]: j ahead of k
            share[idx] = np.minimum(share[idx], (behind * loaded[idx][None, :]).max(axis=1))
        self.rut[:] = share

    def _depth(self, p_g, k, n, p_u, k_u, zu_g, firm_g):
        """Each plate's depth at the pressure p_g over soil loaded before to zu_g (p_u = k zu_g^n, k_u the rebound
        line's stiffness there), and whether it yields: along the virgin curve past p_u, else on the rebound line,
        never shallower than the virgin curve at the same pressure (Soil.pressure_with_history); 0 on firm ground,
        at most 0.9 D."""
        virgin = p_g > p_u
        z_v = (np.maximum(p_g, 0.0) / k) ** (1.0 / n)  # Soil.static_sinkage
        z_g = np.where(virgin, z_v, np.maximum(zu_g - (p_u - p_g) / np.where(k_u > 0, k_u, 1.0), z_v))
        return np.where(firm_g, 0.0, np.minimum(np.maximum(z_g, 0.0), 0.9 * self.D)), virgin & ~firm_g

    def _composite_inertia(self) -> tuple[float, np.ndarray]:
        """The robot's mass and its rotational inertia about its centre of mass in the hull's frame (all bodies, at
        the present pose: the suspension moves them little)."""
        m, d = self.model, self.data
        b = np.flatnonzero(m.body_mass > 0)
        mb = m.body_mass[b]
        r = d.xipos[b] - mb @ d.xipos[b] / mb.sum()  # (subtree_com may not be computed yet)
        R = d.ximat[b].reshape(-1, 3, 3)
        I_w = np.einsum("bij,bj,bkj->ik", R, m.body_inertia[b], R)
        I_w += np.einsum("b,bi,bj->ij", mb, r, r) * -1.0 + np.eye(3) * float(np.einsum("b,bi,bi->", mb, r, r))
        H = d.xmat[self.hull].reshape(3, 3)
        return float(mb.sum()), H.T @ I_w @ H

    def _rigid_inertia(self, c) -> tuple:
        """The robot's generalised mass (3 x 3, plain floats) for a small rigid motion whose vertical displacement
        is q0 + q1 (x - c_x) + q2 (y - c_y): a heave at c and rotations about the horizontal axes through it.  The
        composite body (its mass M at its centre, r = its offset from c, its inertia I turned with the hull):
        [[M, M r_x, M r_y], [M r_x, M r_x^2 + I_yy, M r_x r_y - I_xy], [M r_y, M r_x r_y - I_xy, M r_y^2 + I_xx]]."""
        d = self.data
        H = d.xmat[self.hull].reshape(3, 3)
        I = H @ self._inertia @ H.T
        M, rx, ry = self._mass, float(d.subtree_com[0, 0] - c[0]), float(d.subtree_com[0, 1] - c[1])
        ixy = M * rx * ry - float(I[0, 1])
        return ((M, M * rx, M * ry), (M * rx, M * rx * rx + float(I[1, 1]), ixy),
                (M * ry, ixy, M * ry * ry + float(I[0, 0])))

    def _relaxation(self, T, N, law) -> float:
        """The fraction of its load change the soil takes up this period: 1 - exp(-T / tau), but at most
        G_MAX (omega T)^2, omega the lowest frequency of the robot bouncing on the soil's springs.

        The soil's surface is explicit in the period: a plate's sinkage this period follows the load of the last,
        and the robot, held on the surface by MuJoCo's stiff contact, must follow it, so the load of this period
        carries the robot's inertia against the step it took (M dv / T).  In the heave that loop's gain is
        G = alpha M / (D T^2), D = the loaded plates' soil stiffness sum A k_t (N/m), and it rings period to
        period, growing, past G = 1/2; on the virgin curve every ring is a sinkage the soil keeps.  The stiff
        soils are far below it (dry sand about 0.3, the loams 0.2 and less at their sinkage); snow, whose
        k_t = n p / z is some 80 kPa/m at 80 mm, is at 4.  Per mode: the rigid body's heave, pitch and roll on
        the plates (generalised mass M_c, soil stiffness F' D F), omega^2 their lowest eigenvalue."""
        alpha = -math.expm1(-T / self.tau)
        tr = self.track
        A = self.area_g
        N_g = np.bincount(tr.pt_geom, N, tr.n_geom)
        w = np.minimum(N_g * self._w_scale, 1.0)  # each plate's loaded share
        ws = float(w.sum())
        if ws <= 0.0:
            return alpha
        # the soil's stiffness under each plate where it yields next (N/m): the virgin curve's slope n k z^(n-1) at
        # the depth it was loaded to or the one its load now gives, the deeper (the ringing grows on the virgin
        # curve; on the stiffer rebound line it decays); a firm plate does not sink.  In series with the contact:
        # no stiffer than k_c
        k, n, _p_u, _k_u, zu_g, firm_g = law
        z_y = np.maximum(np.maximum(zu_g, (N_g / (A * k)) ** (1.0 / n)), 1e-6)
        D = w * np.where(firm_g, self.k_c, np.minimum(A * n * k * z_y ** (n - 1.0), self.k_c))
        xy = self.data.geom_xpos[tr.geoms, :2]
        c = (w @ xy) / ws
        F = self._F  # the rigid modes at the plates: rows 1, x - c_x, y - c_y
        F[1:] = (xy - c).T
        S = ((F * D) @ F.T).tolist()
        lam = _pencil_eigvals(S, self._rigid_inertia(c))
        lam = [v for v in lam if v > 1e-9 * max(lam)]  # the modes the loaded plates carry
        return min(alpha, G_MAX * min(lam) * T * T)

    def _soil_update(self, T: float):
        """The period's soil update (C where the shear law's C build runs, else numpy: the same steps); the compaction
        resistance's wrench on the hull, or None where it is nowhere."""
        if self._c is not None and self.track.c is not None:  # (track.c None: the numpy reference throughout)
            if self._zoned:  # each geom's ground and each point's, before the update reads them
                self._set_zone(self._zone_index(), self._law_g)
            grid, d = self.grid, self.data
            xy = d.geom_xpos[self.track.geoms, :2]
            lo = np.floor((xy.min(axis=0) - self._reach) / self.dx - 0.5).astype(np.int64)
            hi = np.floor((xy.max(axis=0) + self._reach) / self.dx - 0.5).astype(np.int64) + 1
            grid._ensure(np.array([lo[0], hi[0]]), np.array([lo[1], hi[1]]))
            got = self._c.update(T, self._n_acc, grid.win, grid.w0)
            if got >= 0:
                self._n_acc = 0
                self._step = 0
                return self._c.wrench.copy() if got else None
            # a cell outside the window (the reach above is a bound, so not expected): the numpy path, unchanged
        return self._soil_update_numpy(T)

    def _zone_index(self) -> np.ndarray:
        """Each belt geom's zone (the ground under its centre), and each point's ground for the shear law."""
        tr, Z = self.track, self._zone
        zone = self.map.index(self.data.geom_xpos[tr.geoms, 0])
        self.zone_g[:] = zone
        zp = zone[tr.pt_geom]
        self.firm_p[:] = Z["firm"][zone][tr.pt_geom]
        self.tanphi_p[:] = Z["tan_phi"][zp]
        self.K_p[:] = Z["K"][zp]
        self.tau_r_p[:] = Z["tau_r"][zp]
        self.tau_d_p[:] = Z["tau_d"][zp]
        self.cohesion[:] = Z["c"][zp] * self.area
        return zone

    def _soil_update_numpy(self, T: float):
        tr, b, d = self.track, self.b, self.data
        # the normal loads over the last period's physics steps, spread over the points (their mean: one step's
        # load samples the contact's own ringing)
        N = self.N_acc / self._n_acc if self._n_acc else tr.load.copy()
        self.N_acc[:] = 0.0
        self._n_acc = 0
        B, Q, nrm, vh, loaded, d_side, orders, z_u, prior, h_s = self._footprints(N)
        ng = tr.n_geom
        # the soil under a plate: the mean over its inner points' cells (its end points' cells it shares with the
        # neighbouring pads at the wheels)
        zu_g = np.bincount(tr.pt_geom, z_u.sum(axis=1) * self._inner, ng) / (self._n_inner * z_u.shape[1])
        # the ground under each geom's centre: its zone's parameters (Soil's laws, written on arrays)
        Z = self._zone
        zone = self._zone_index() if self._zoned else self.zone_g
        firm_g = Z["firm"][zone]
        k, n = np.where(firm_g, 1.0, Z["k_eq"][zone]), Z["n"][zone]
        law = (k, n, k * zu_g ** n, Z["k0"][zone] + Z["A_u"][zone] * zu_g, zu_g, firm_g)  # p_u, k_u: Soil's laws
        # each geom is a plate of width b (Bekker's law is a plate's): its mean pressure, lagged by tau (no faster
        # than the robot's bounce on the soil allows, _relaxation), against the soil under its footprint, which
        # yields along the virgin curve past the depth it was loaded to (z_u) and else unloads and reloads along
        # the rebound line
        self.p_f += (N / self.area - self.p_f) * self._relaxation(T, N, law)
        p_g = np.bincount(tr.pt_geom, self.p_f * self.area, ng) / self.area_g
        z_g, virgin = self._depth(p_g, *law)
        z = z_g[tr.pt_geom]
        yielding = (virgin & (p_g > 0.0))[tr.pt_geom]  # the whole plate yields, its unloaded end points too
        # compaction resistance: per side, each point compacts the strip from the depth the points ahead of it
        # (along the side's motion over the ground) left, or the rut of earlier passes ahead of the side's front
        z_ref = np.empty_like(z_u)
        for side, order in enumerate(orders):
            zl = loaded[order] * z[order]
            run = np.maximum.accumulate(np.concatenate([[0.0], zl[:-1]]))  # deepest of the points ahead
            z_ref[order] = np.maximum(run[:, None], prior[side][None, :])
        sp = np.einsum("ij,ij->i", vh, d_side[tr.pt_side])  # each point's speed along its side's motion
        kp, n1 = k[tr.pt_geom][:, None], n[tr.pt_geom][:, None] + 1.0  # Soil.compaction_work: k z^(n+1) / (n+1)
        W = kp * np.maximum(z[:, None], 0.0) ** n1 / n1
        W_ref = kp * np.maximum(z_ref, 0.0) ** n1 / n1
        dW = np.maximum(0.0, W - W_ref).sum(axis=1) / z_ref.shape[1]
        R = np.where(firm_g[tr.pt_geom], 0.0, loaded * b * dW * np.tanh(np.maximum(sp, 0.0) / self.v_r))
        self._rut_share(B, h_s, z_u, firm_g[tr.pt_geom], loaded, d_side)
        grown = yielding[:, None] & (z[:, None] > z_u)
        if grown.any():
            zc = np.broadcast_to(z[:, None], z_u.shape)
            self.grid.raise_to(Q[..., 0][grown], Q[..., 1][grown], zc[grown])
        self.z_s[:] = z_g
        if self._hfield_bed:
            self._bed[:] = np.bincount(tr.pt_geom, nrm[:, 2], ng) / tr.count
        self._set_margins()
        self.z[:] = z
        self.resist[:] = R
        if not R.any():
            return None
        Fr = -R[:, None] * d_side[tr.pt_side]
        w = np.zeros(6)
        w[0:3] = Fr.sum(axis=0)
        w[3:6] = _cross(B - d.xipos[self.hull], Fr).sum(axis=0)
        return w

    # readouts
    def sinkage(self) -> np.ndarray:
        """Each point's depth below the soil surface after the last update (m; negative: above it)."""
        return self.z.copy()

    def resistance(self) -> np.ndarray:
        """The compaction resistance along each side after the last update (N, positive opposes the motion)."""
        return np.bincount(self.track.pt_side, self.resist, 2)

