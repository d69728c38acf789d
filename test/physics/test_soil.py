"""The Bekker-Wong soil law (issue 22): the robot on soil against Bekker's and Wong's closed forms.

The closed forms are those of polibot_sim.physics.terramechanics (themselves checked against numerical
integration in test_terramechanics.py).  The robot's pressure is not uniform: its road wheels' pads carry it, so
each comparison uses the model's own load distribution, as issue 22 allows; the uniform-pressure figure is the
same formula over 2 b l and is printed beside it.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from polibot_sim.config import load_config
from polibot_sim.effects.catalog import Effect
from polibot_sim.physics.contracts import EffectAction
from polibot_sim.physics.core import Twin
from polibot_sim.physics.soil import SoilLaw
from polibot_sim.physics.terramechanics import soil_from_config
from polibot_sim.scenarios.soil import towed_run, wong_own_pressure

CFG = load_config()


def _settle(tw: Twin, ramp: float = 1.0, hold: float = 0.5) -> list[np.ndarray]:
    """Lower the robot onto the soil by ramping gravity up over *ramp* s (the load grows on every pad together, as
    in a plate-sinkage test), then hold; returns each pad's mean pressure per control period."""
    law = tw.ground
    g0 = tw.model.opt.gravity.copy()
    n = int(round(ramp / tw.control_period))
    hist = []
    for k in range(n + int(round(hold / tw.control_period))):
        tw.model.opt.gravity[:] = g0 * min(1.0, (k + 1) / n)
        tw.step()
        hist.append(_pad_pressure(law))
    return hist


def _pad_pressure(law: SoilLaw) -> np.ndarray:
    """Each belt geom's mean pressure as the soil takes it up (the contact pressure lagged by yield_time)."""
    tr = law.track
    return np.bincount(tr.pt_geom, law.p_f * law.area, tr.n_geom) / law.area_g


def _weight(tw: Twin) -> float:
    return float(sum(tw.model.body_mass)) * abs(tw.model.opt.gravity[2])


@pytest.mark.parametrize("soil, grade", [("sandy_loam", 0.0), ("dry_sand", 0.0), ("vineyard_loam", 0.0),
                                         ("clayey_soil", 0.0), ("sandy_loam", 10.0), ("snow", 0.0), ("snow", 10.0)])
def test_static_sinkage_is_bekkers_closed_form_for_each_pads_pressure(soil, grade):
    """At rest the soil carries the robot's weight (to 0.5 %), and each pad, a plate of the belt's width b, sits at
    the closed-form depth for its pressure history: Bekker's z_B = (p / (k_c/b + k_phi))^(1/n) at its peak
    pressure, less Wong's rebound (p_peak - p) / k_u(z_B) since then (the hull pitches a little as the pads
    sink), within 5 %.  Where the load only grew that is Bekker's z_B(p) itself.  On a 10 degree slope the same,
    along the slope's normal.  Snow held 8 s: on it the soil takes up its load no faster than the robot's bounce on
    its soft springs allows (SoilLaw._relaxation: a time constant of about 1.1 s there, its pressure moving 7 % a
    second at 4 s and 0.06 % at 9 s, against yield_time's 0.1 s); after 0.5 s the belts carry 1 % (27 % on the
    slope) more than the weight, still settling.  Before that bound the pads rang on snow and kept each ring as
    sinkage (one pad 8 % deep)."""
    tw = Twin(CFG, "slope", terrain_params={"grade_deg": grade}, soil=soil) if grade else Twin(CFG, "flat", soil=soil)
    law, s = tw.ground, tw.ground.soil
    hist = np.array(_settle(tw, hold=8.0 if soil == "snow" else 0.5))
    W = _weight(tw)
    assert abs(law.track.load.sum() / (W * math.cos(math.radians(grade))) - 1) < 0.005  # the normal load
    p_now, p_peak = hist[-1], hist.max(axis=0)
    loaded = p_now > 0.05 * p_now.max()
    assert loaded.sum() >= 6  # the road wheels' pads, both sides
    z_peak = s.static_sinkage(law.b, p_peak)
    k_u = np.maximum(s.unloading_stiffness(z_peak), 1e-300)  # 0 only where nothing loaded it (k0 0, z 0)
    expected = np.maximum(z_peak - (p_peak - p_now) / k_u, s.static_sinkage(law.b, p_now))
    np.testing.assert_allclose(law.z_s[loaded], expected[loaded], rtol=0.05)
    uniform = s.static_sinkage(law.b, W / (2 * law.b * 1.1))
    print(f"{soil}: pads {np.round(1e3 * law.z_s[loaded], 4)} mm; closed form {np.round(1e3 * expected[loaded], 4)} "
          f"mm (Bekker at the present pressure {np.round(1e3 * s.static_sinkage(law.b, p_now)[loaded], 4)}); "
          f"uniform pressure over 2 x 0.12 x 1.1 m: {1e3 * uniform:.4f} mm")


def test_the_static_sinkage_converges_in_the_step_and_the_grid():
    """Halving the physics step (2.5, 1.25, 0.625 ms) and the rut grid (20, 10 mm) moves the sinkage under each
    loaded pad by less than 1 % (the issue's bound is 5 %), and the step's change shrinks or stays below 0.5 %:
    the sinkage keeps the peak of the settling's dynamic load, which the step moves at that level.  The settle is
    the static test's (gravity ramped over 1 s, held 0.5 s): over a 0.6 s ramp the soil's uptake is held back in
    the first periods, where a soil with n > 1 (sandy loam 1.1) is soft at its small sinkage (SoilLaw._relaxation),
    and quartering the step moves the sinkage by 0.56 % after 0.36 % for halving it (0.25 % and 0.45 % before that
    bound); over 1 s, 0.33 % after 0.29 %."""
    def sink(dt=None, dx=None):
        cfg = CFG.copy()
        if dt is not None:
            cfg.set("simulation.timestep", dt, source="test: step convergence")
        if dx is not None:
            cfg.set("soil_contact.grid_spacing", dx, source="test: grid convergence")
        tw = Twin(cfg, "flat", soil="sandy_loam")
        _settle(tw)
        return tw.ground.z_s.copy(), _pad_pressure(tw.ground)
    base, p = sink()
    w = p > 0
    half, quarter = sink(dt=CFG["simulation.timestep"] / 2)[0], sink(dt=CFG["simulation.timestep"] / 4)[0]
    d1 = np.abs(half[w] / base[w] - 1).max()
    d2 = np.abs(quarter[w] / half[w] - 1).max()
    fine = sink(dx=CFG["soil_contact.grid_spacing"] / 2)[0]
    dg = np.abs(fine[w] / base[w] - 1).max()
    print(f"sinkage change: step halved {d1:.4f}, quartered {d2:.4f}; grid halved {dg:.4f}")
    assert w.sum() >= 4 and d1 < 0.01 and d2 < 0.01 and d2 <= max(d1, 0.005), (d1, d2)
    assert dg < 0.01


class _Drawbar(Effect):
    """A constant rearward pull on the hull (a drawbar load), for the pull-slip test."""
    name = "test_drawbar"
    changes = ("wrench",)

    def __init__(self, F: float):
        super().__init__()
        self.F = F

    def control(self, view):
        w = np.zeros(6)
        w[0] = -self.F
        return EffectAction(wrench=w)


def _pull(F: float, soil: str = "sandy_loam", V: float = 0.5, T: float = 3.5, avg: float = 1.5):
    tw = Twin(CFG, "flat", soil=soil, effects=[_Drawbar(F)])
    law = tw.ground
    tw.advance(0.5)
    tw.set_sprocket_speed(V / tw.r_s, V / tw.r_s)
    xs, ts, tr_sum, R = [], [], [], []
    for _ in range(int(round(T / tw.control_period))):
        tw.step()
        if tw.time > T + 0.5 - avg:
            xs.append(tw.sensor("base_pos")[0])
            ts.append(tw.time)
            tr_sum.append(tw.traction.sum())
            R.append(law.resistance().sum())
    slip = 1 - np.polyfit(ts, xs, 1)[0] / V
    return tw, slip, float(np.mean(tr_sum)), float(np.mean(R))


@pytest.mark.parametrize("F", [600.0, 900.0])
def test_pull_and_slip_follow_wongs_tractive_effort(F):
    """Straight drive at 0.5 m/s against a drawbar load F: at the steady slip it settles to, the belts' traction
    (the tractive effort, which carries the drawbar load and the compaction resistance) is Wong's closed form
    with the model's own pressure within 10 %, and the pull balances the drawbar load."""
    tw, slip, traction, R = _pull(F)
    wong = wong_own_pressure(tw.ground, slip)
    print(f"F {F:.0f} N: slip {slip:.4f}, traction {traction:.1f} N, Wong (own pressure) {wong:.1f} N, "
          f"compaction resistance {R:.2f} N")
    assert 0.01 < slip < 0.5
    assert abs(traction / wong - 1) < 0.10


@pytest.mark.parametrize("slip", [0.1, 0.3, 0.6])
def test_towed_at_high_slip_the_traction_follows_wong(slip):
    """Held back by a winch at (1 - i) of the belt speed, for slips up to 60 %: the belts' traction is Wong's
    closed form with the model's own pressure within 10 %, and the winch's pull is that traction less the
    compaction resistance (to 2 % of the traction)."""
    r = towed_run(slip, "sandy_loam", CFG, T=3.0)
    print(r)
    assert abs(r.slip - slip) < 0.01
    assert abs(r.traction / r.wong_own - 1) < 0.10
    assert abs(r.pull - (r.traction - r.resistance)) < 0.02 * r.traction


@pytest.mark.parametrize("soil", ("dry_sand", "sandy_loam", "clayey_soil", "vineyard_loam", "snow"))
@pytest.mark.parametrize("slip", (0.03, 0.1, 0.3, 0.6))
def test_towed_on_each_named_soil_the_traction_follows_wong(soil, slip):
    """The towed run of the sandy-loam test above on every named soil, held 8 s: the traction is Wong's closed form
    with the model's own pressure within 10 % (the issue's bound over slip 2-60 %), and the winch's pull is the
    traction less the compaction resistance (to 2 % of the traction).  At low slip the shear builds up over the
    winch's settling and then a track length more (2.2 s at 0.5 m/s): at T 3 s the measured slip was still 1.6 %
    of the 3 % asked and the loams' traction 0.90 of Wong's, at 5 s 0.90-1.01, at 8 s 0.94-1.03.  Before the
    belt's bottom run took up the slip in its rut (SoilLaw._rut_share), dry sand gave 0.77 / 0.82 at 3 / 10 %."""
    r = towed_run(slip, soil, CFG, T=8.0)
    print(r)
    assert 0.01 < r.slip < slip + 0.01  # Wong is taken at the measured slip (the winch gives 2.9-3.0 % for 3 %)
    assert abs(r.pull - (r.traction - r.resistance)) < 0.02 * r.traction
    assert abs(r.traction / r.wong_own - 1) < 0.10


# snow while it settles is the most sensitive run: a 1e-13 change of gravity grows to 0.2 mm in 1 s (the C build
# against numpy: 10 um), so it is compared over 0.2 s, where the soil's stability bound (SoilLaw._relaxation) acts
@pytest.mark.parametrize("soil, terrain, hold", [("sandy_loam", "flat", 0.5), ("snow", "flat", 0.1),
                                                 ("vineyard_loam", "iso", 0.5)])
def test_c_build_and_numpy_reference_give_the_same_soil_run(soil, terrain, hold):
    """The soil in the C build (the shear law's steps and the soil's per-period update, _soil.c) and in numpy: the
    same run (rounding only) through a start and a turn, on a plane and on a profile (its surface and bed follow
    the profile's normal)."""
    tw = Twin(CFG, terrain, soil=soil)
    if tw.ground.track.c is None:
        pytest.skip("no C build of the shear law here (no compiler); the numpy reference runs")
    assert tw.ground._c is not None
    ref = Twin(CFG, terrain, soil=soil)
    ref.ground.track.c = None
    for tw_ in (tw, ref):
        for vl, vr in ((0.5, 0.5), (0.2, 0.5)):
            tw_.set_sprocket_speed(vl / tw_.r_s, vr / tw_.r_s)
            tw_.advance(hold)
    # as for the firm law: summation order only (1e-15 a step, grown by the run's own sensitivity); a real
    # difference moves the pose by millimetres
    a, b = tw.ground, ref.ground
    assert np.abs(tw.data.qpos - ref.data.qpos).max() < 1e-9
    assert np.abs(a.z_s - b.z_s).max() < 1e-9
    assert np.abs(a.p_f - b.p_f).max() < 1e-6 * np.abs(b.p_f).max()
    assert np.abs(a.rut - b.rut).max() < 1e-6 and (b.rut > 0).any()
    assert np.abs(a.resistance() - b.resistance()).max() < 1e-6 * np.abs(b.resistance()).max()
    assert abs(a.grid.total() - b.grid.total()) < 1e-9 * b.grid.total()


def test_the_c_soil_update_changes_nothing_where_its_window_misses_a_cell():
    """Handed a rut window that does not cover the belt, the C update says so and leaves the state as it was (the
    numpy path then runs the period)."""
    tw = Twin(CFG, "flat", soil="sandy_loam")
    law = tw.ground
    if law._c is None:
        pytest.skip("no C build of the shear law here (no compiler); the numpy reference runs")
    tw.advance(0.3)
    before = [a.copy() for a in (law.p_f, law.z, law.z_s, law.rut, law._m1, law.N_acc)]
    small = np.zeros((8, 8))
    assert law._c.update(tw.control_period, law._n_acc, small, (10 ** 6, 10 ** 6)) == -1
    after = (law.p_f, law.z, law.z_s, law.rut, law._m1, law.N_acc)
    assert all(np.array_equal(x, y) for x, y in zip(before, after)) and not small.any()


def test_ruts_persist_and_a_second_pass_compacts_less():
    """Drive 1.2 m, back up 1.2 m in the same ruts and drive them again: the ruts stay on the grid (tiles only where
    the soil deformed), and the second forward pass adds less plastic sinkage than the first (the soil under it
    was compacted: the rebound line, not the virgin curve)."""
    tw = Twin(CFG, "flat", soil="sandy_loam")
    law = tw.ground
    tw.advance(0.5)

    def total():
        return law.grid.total() * law.dx ** 2  # m^3 of rut

    def drive(v, d):
        tw.set_sprocket_speed(v / tw.r_s, v / tw.r_s)
        tw.advance(d / abs(v))
        tw.set_sprocket_speed(0.0, 0.0)
        tw.advance(0.3)

    v0 = total()
    drive(0.4, 1.2)
    v1 = total()
    drive(-0.4, 1.2)
    v2 = total()
    drive(0.4, 1.2)
    v3 = total()
    first, second = v1 - v0, v3 - v2
    print(f"rut volume: at rest {v0 * 1e6:.1f} cm^3, first pass +{first * 1e6:.1f}, back +{(v2 - v1) * 1e6:.1f}, "
          f"second pass +{second * 1e6:.1f} (ratio {second / first:.3f}); {law.grid.n_tiles} tiles, "
          f"{law.grid.nbytes / 1024:.0f} KiB")
    assert first > 0 and second < 0.5 * first
    # tiles: only where the belts went, two ruts about 2.3 m long (the belt's length plus 1.2 m)
    cells = 2 * (2.3 / law.dx) * (0.12 / law.dx)
    assert cells / 256 <= law.grid.n_tiles <= 4 * (2.3 / (16 * law.dx) + 2) * 2


def test_a_tiny_change_of_speed_moves_the_run_on_soil_continuously():
    """A 1e-6 relative change of one sprocket's speed over a 3 s drive and turn on soil moves the final position,
    heading and sinkage by amounts of the same order (the drive is ~1.5 m: 1e-6 of it is 1.5 um), not by the jumps
    a threshold in the soil's state (a rut cell's yield, a tile) would give."""
    def run(scale):
        tw = Twin(CFG, "flat", soil="sandy_loam")
        tw.advance(0.3)
        tw.set_sprocket_speed(0.5 * scale / tw.r_s, 0.4 / tw.r_s)
        tw.advance(3.0)
        return tw.sensor("base_pos"), tw.yaw(), tw.ground.z_s.copy()
    (p0, y0, z0), (p1, y1, z1) = run(1.0), run(1.0 + 1e-6)
    dp, dy, dz = float(np.linalg.norm(p1 - p0)), abs(y1 - y0), float(np.abs(z1 - z0).max())
    print(f"1e-6 more speed on the left: position {dp * 1e6:.3f} um, heading {math.degrees(dy) * 1e6:.3f} udeg, "
          f"sinkage {dz * 1e9:.3f} nm")
    assert 0 < dp < 1e-4 and dy < math.radians(1e-3) and dz < 1e-6


def test_the_pads_behind_the_front_one_ride_in_its_rut():
    """Driving on fresh soil, the front road wheel's pad compacts it; the pads behind load soil already compacted
    (Wong's repetitive loading: reloading along the rebound line), so none sinks deeper than the front one and the
    rut they leave is the front pad's: its deepest cell within 2 % of the front pad's sinkage."""
    import mujoco
    tw = Twin(CFG, "flat", soil="sandy_loam")
    law, tr = tw.ground, tw.ground.track
    names = [mujoco.mj_id2name(tw.model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in tr.geoms]
    tw.advance(0.5)
    tw.set_sprocket_speed(0.5 / tw.r_s, 0.5 / tw.r_s)
    tw.advance(1.0)
    d = tw.data
    g = {n: tr.geoms[names.index(n)] for n in ("left_front_pad0", "left_rear_pad0")}
    x_front0 = float(d.geom_xpos[g["left_front_pad0"], 0])
    zs = []
    for _ in range(300):  # 3 s steady: 1.5 m, more than the track's length
        tw.step()
        zs.append(law.z_s.copy())
    zs = np.mean(zs, axis=0)
    for side in ("left", "right"):
        front = zs[names.index(f"{side}_front_pad0")]
        behind = [zs[names.index(f"{side}_{n}")] for n in ("front_pad1", "middle_front_pad0", "middle_rear_pad0",
                                                               "rear_pad0")]
        print(f"{side}: front pad {front * 1e3:.3f} mm, the pads behind {np.round(np.array(behind) * 1e3, 3)} mm")
        assert max(behind) <= front
    # the rut the whole track has passed in the steady drive: from where the front pad was at its start to where the
    # rear pad is now, under the left belt's middle
    x_rear1 = float(d.geom_xpos[g["left_rear_pad0"], 0])
    y = float(d.geom_xpos[g["left_front_pad0"], 1])
    xs = np.arange(x_front0, x_rear1, law.dx / 2)
    assert len(xs) > 10
    rut = float(law.grid.read(xs, np.full_like(xs, y)).max())
    front = zs[names.index("left_front_pad0")]
    print(f"rut behind the track {rut * 1e3:.3f} mm, the front pad's sinkage {front * 1e3:.3f} mm")
    assert abs(rut / front - 1) < 0.02, (rut, front)


def _strip_drive(numpy: bool = False):
    """Firm ground, and the same with a strip of dry sand 1..3 m ahead of the start, driven through at 0.4 m/s."""
    from polibot_sim.physics.soil import SoilMap
    firm = Twin(CFG, "flat")
    x0 = float(firm.sensor("base_pos")[0])
    tw = Twin(CFG, "flat", soil=SoilMap.strip("dry_sand", x0 + 1.0, x0 + 3.0, CFG))
    if numpy:
        tw.ground.track.c = None
    rows = []
    for t in (firm, tw):
        t.advance(0.3)
        t.set_sprocket_speed(0.4 / t.r_s, 0.4 / t.r_s)
    for _ in range(1000):
        firm.step()
        tw.step()
        pf, ps = firm.sensor("base_pos"), tw.sensor("base_pos")
        rows.append((ps[0] - x0, ps[2] - pf[2], tw.ground.resistance().sum(), tw.ground.zone_g.copy(),
                     float(np.average(tw.ground.z_s, weights=np.bincount(tw.ground.track.pt_geom,
                                                                         tw.ground.track.load, 14) + 1e-12))))
    return tw, rows


def test_a_strip_of_soil_across_firm_ground():
    """Driving through a 2 m strip of dry sand on firm ground: before it and after it the robot rides as on firm
    ground (its height within 0.1 mm of the firm twin's), with all its pads in it the hull sits lower by the pads'
    sinkage (within 20 %: the hull pitches a little) and the compaction resistance acts there only."""
    tw, rows = _strip_drive()
    x = np.array([r[0] for r in rows])
    dz = np.array([r[1] for r in rows])
    R = np.array([r[2] for r in rows])
    all_in = np.array([bool(r[3].all()) for r in rows])
    none_in = np.array([not r[3].any() for r in rows])
    sink = np.array([r[4] for r in rows])
    before, after = none_in & (x < 1.0), none_in & (x > 3.0)
    assert before.sum() > 50 and after.sum() > 20 and all_in.sum() > 50
    print(f"hull height against firm ground: before {1e3 * np.abs(dz[before]).max():.3f} mm, in the strip "
          f"{1e3 * dz[all_in].mean():.3f} mm (pads' sinkage {1e3 * sink[all_in].mean():.3f} mm), after "
          f"{1e3 * np.abs(dz[after]).max():.3f} mm; resistance in the strip {R[all_in].mean():.2f} N")
    assert np.abs(dz[before]).max() < 1e-4 and np.abs(dz[after][-20:]).max() < 1e-4
    assert abs(-dz[all_in].mean() / sink[all_in].mean() - 1) < 0.2
    assert R[before].max() == 0.0 and R[after].max() == 0.0 and R[all_in].min() > 0.0


def test_c_build_and_numpy_reference_give_the_same_strip_run():
    """The soil zones' per-point ground in the C build and in numpy: the same run through the strip."""
    tw, rows = _strip_drive()
    if tw.ground.track.c is None:
        pytest.skip("no C build of the shear law here (no compiler); the numpy reference runs")
    ref, rows_ref = _strip_drive(numpy=True)
    assert np.abs(tw.data.qpos - ref.data.qpos).max() < 1e-9


_GRAZING = ("the rut grid's yield is a plate's (every cell under a plate whose pressure passes the one it was "
            "loaded to is raised to its depth at once): at 14.6 s a plate's pressure grazes it, and 1e-6 more "
            "cohesion raises a cell that 1e-7 does not, 0.012 N of traction (0.024 N at 1e-5). Found between 1e-6 "
            "and 1e-5 before; since the bottom run reads its rut (SoilLaw._rut_share, 2026-12-23) the run passes "
            "the graze at 1e-6. A yield taken up over 2 % of the past pressure, tried, made the run chaotic")


@pytest.mark.parametrize("small, large", [(1e-8, 1e-7), pytest.param(1e-7, 1e-6, marks=pytest.mark.xfail(
    strict=True, reason=_GRAZING))])
def test_a_tiny_change_of_cohesion_moves_a_run_on_soil_in_proportion(small, large):
    """The diagnosis' loop (fieldgen's diag_loop: straights, stops and a pivot each way, 26 s, its teleop and speed
    loop) on sandy loam with the cohesion c changed by *small* and by ten times that of itself: the yaw and the
    belts' traction over the run move ten times as far for ten times the change (a linear response: within 3x of
    10), not by a jump.  A point's cohesive strength c A is taken up with its load (over the shear law's N_r, as its
    shear is) and its share in the compaction too, and the rut grid is read bilinearly between cell centres.
    Before, c A came on whole at the first newton, a point counted as loaded or not and read its nearest cell:
    the 1e-6 change moved this run's yaw 2.3 times as far as the 1e-7 one, and the 1e-5 change its traction 80
    times as far as the 1e-6 one (the soil_shear effect of the diagnosis fits c by finite differences).  A
    smaller jump is left between 1e-6 and 1e-5 (0.1 N of traction after the second pivot, where the belts cross
    the pivot's ruts), docs/design.md, physics.soil."""
    import dataclasses

    from polibot_sim.physics.drive import DriveController
    from polibot_sim.tools.fieldgen import RUNS, Teleop
    base = soil_from_config(CFG, "sandy_loam")

    def run(rel):
        tw = Twin(CFG, "flat", soil=dataclasses.replace(base, c=base.c * (1 + rel)))
        drive = DriveController.from_config(CFG, cmd_timeout=1.0, speed_control="servo")
        teleop = Teleop(tw, RUNS["diag_loop"].segments, CFG["geometry.track_gauge"])
        out = []
        while not teleop.done and tw.time < 60.0:
            drive.set_velocity(*teleop.command(), tw.time)
            drive.update(tw.time, tw.sprocket_speed(), tw.battery.V_term, tw.control_period).apply(tw)
            tw.step()
            out.append([tw.yaw(), *tw.traction])
        return np.array(out)
    x0 = run(0.0)
    d7, d6 = (np.abs(run(rel) - x0).max(axis=0) for rel in (small, large))
    print(f"largest change over the run (yaw rad, traction left, right N): {d7} for {small:g} of c, {d6} for "
          f"{large:g} (ratio {d6 / d7})")
    assert np.all(d7 > 0) and np.all((10 / 3 <= d6 / d7) & (d6 / d7 <= 30))


def test_a_skid_resistance_on_soil_adds_to_the_soils_strength_per_unit_load():
    """skid_resistance's mu_t adds to the ground's strength per unit load across the belt: on a soil that is
    tan(phi) + c / p0 at the robot's own pressure p0 (so the lateral factor is 1 + mu_t / that); on a soil too weak
    for it (c 0.5 kPa, phi 3 deg: 0.19 per unit load) the factor is held at the shear law's bound, 3, where it made
    the diagnosis' refit fail with a ConfigError (bench/coverage.py, case 1)."""
    from polibot_sim.effects import make_effect
    from polibot_sim.physics.ground import LATERAL_FACTOR
    from polibot_sim.physics.terramechanics import uniform_track_pressure
    s = soil_from_config(CFG, "sandy_loam")
    tw = Twin(CFG, "flat", soil="sandy_loam", effects=[make_effect("skid_resistance", mu_t=0.2)])
    mu = math.tan(s.phi) + s.c / uniform_track_pressure(CFG)
    assert tw.ground.track.p["mu_lat"] == pytest.approx(1 + 0.2 / mu, rel=1e-12)
    weak = Twin(CFG, "flat", effects=[make_effect("soil_shear", c=0.5, phi=3.0, K=10.0),
                                      make_effect("skid_resistance", mu_t=0.4)])
    assert weak.ground.track.p["mu_lat"] == LATERAL_FACTOR[1]
    weak.advance(0.2)
    assert weak.is_finite()
