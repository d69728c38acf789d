"""Benchmark: real-time factor (simulated s per wall s, one process) of every scenario, the track-ground models
side by side, and the cost of one Twin.step against the bare mj_step of the same model.

    python bench/rtf.py            # every scenario, both suspension states, both track models
    python bench/rtf.py flat iso   # some of them
    python bench/rtf.py --soil sandy_loam [vineyard_loam ...]   # flat ground on soil beside firm ground
    python bench/rtf.py --worlds   # the 2-D ISO F field and the vineyard beside the 1-D ISO profile

Targets (issue 2): >= 20x on flat ground and >= 10x on the ISO profile on the 2-core reference machine.
Issue 22: flat ground on soil at >= 10x real time on one core, side by side with firm ground (--soil).
Issue 10: the shear track (track_ground.model 1) at no more than 1.5x the cost of the per-pad Coulomb track
(model 0) per simulated second.  The figure is the physics loop only (Twin.step, as the scenario runner drives
it), after the model is built; old and new run alternately, each the best of three, so a busy machine moves
both alike.
Issue 23 (--worlds): the 2-D worlds' cost beside today's 1-D ISO profile (the ``iso`` scenario: 10 m of class F,
0.5 m/s for 11.5 m), the shear track (the config's), both suspension states: the ISO F 2-D field
(``make_world("iso_f")``, a height-field window re-centred on the robot) and the shipped vineyard (what
``terrain:=vineyard`` loads: ISO C roughness on a 6 % slope, the post pool), each driven straight at the same speed
for the same simulated time from its own start (the vineyard's: the head of the middle lane, down it).  Best of 3,
the three grounds alternating; the cost column is per CPU second (time.process_time), which a busy machine
moves less than the wall clock.
"""
import math
import sys
import time

import mujoco

from polibot_sim.config import load_config
from polibot_sim.physics.core import Twin
from polibot_sim.scenarios.runner import SCENARIOS, get_scenario
from polibot_sim.terrain import make_terrain

MODELS = {0: "coulomb", 1: "shear"}


def _cfg(model: int):
    cfg = load_config()
    cfg.set("track_ground.model", model)
    return cfg


def rtf(name: str, suspension: str, cfg, sim_seconds: float | None = None) -> float:
    sc = get_scenario(name)
    terrain = make_terrain(sc.terrain, mu=cfg["contact.mu_static"], **sc.terrain_params)
    tw = Twin(cfg, terrain, suspension)
    w = sc.speed / tw.r_s
    tw.set_sprocket_speed(w, w)
    duration = sim_seconds if sim_seconds is not None else sc.distance / sc.speed
    n = int(math.ceil(duration / tw.control_period))
    t0 = time.perf_counter()
    for _ in range(n):
        tw.step()
    wall = time.perf_counter() - t0
    return n * tw.control_period / wall


def step_cost(cfg, n: int = 500) -> tuple[float, float]:
    """(Twin.step, bare mj_step x n_sub) in microseconds per control period, flat ground, turning at 0.4/0.5 m/s.
    The bare steps start from a copy of the Twin's state before each period (copy untimed), so both see the
    same contacts; with the shear law the bare steps hold its forces fixed."""
    tw = Twin(cfg, "flat")
    tw.set_sprocket_speed(0.4 / tw.r_s, 0.5 / tw.r_s)
    tw.advance(1.0)
    m, d2 = tw.model, mujoco.MjData(tw.model)
    best_tw = best_mj = math.inf
    for _ in range(3):
        t_tw = t_mj = 0.0
        for _ in range(n):
            mujoco.mj_copyData(d2, m, tw.data)
            t0 = time.perf_counter()
            mujoco.mj_step(m, d2, nstep=tw.n_sub)
            t1 = time.perf_counter()
            tw.step()
            t_tw += time.perf_counter() - t1
            t_mj += t1 - t0
        best_tw, best_mj = min(best_tw, t_tw / n), min(best_mj, t_mj / n)
    return best_tw * 1e6, best_mj * 1e6


def soil_rtf(cfg, soil, sim_seconds: float = 10.0, speed: float = 0.5) -> float:
    """RTF of a straight drive at *speed* on flat ground, on *soil* (None: firm ground), after a 0.5 s settle."""
    tw = Twin(cfg, "flat", soil=soil)
    tw.advance(0.5)
    tw.set_sprocket_speed(speed / tw.r_s, speed / tw.r_s)
    n = int(math.ceil(sim_seconds / tw.control_period))
    t0 = time.perf_counter()
    for _ in range(n):
        tw.step()
    return n * tw.control_period / (time.perf_counter() - t0)


def main_soil(soils):
    cfg = _cfg(1)
    print(f"flat ground, straight at 0.5 m/s, 10 s simulated; timestep {cfg['simulation.timestep']} s, mujoco "
          f"{mujoco.__version__}; best of 3, firm and soil alternating")
    print(f"{'ground':<14} {'RTF':>8} {'cost / firm':>12}")
    for soil in soils:
        best = {"firm": 0.0, soil: 0.0}
        for _ in range(3):
            best["firm"] = max(best["firm"], soil_rtf(cfg, None))
            best[soil] = max(best[soil], soil_rtf(cfg, soil))
        print(f"{'firm':<14} {best['firm']:7.1f}x {1.0:11.2f}x")
        print(f"{soil:<14} {best[soil]:7.1f}x {best['firm'] / best[soil]:11.2f}x", flush=True)


def world_rtf(ground, suspension: str, cfg, speed: float, sim_seconds: float) -> tuple[float, float, int]:
    """(RTF per wall second, RTF per CPU second of this process, re-centrings of the height-field window) of a
    straight drive at *speed* on *ground* (a 2-D World, or a 1-D Terrain)."""
    tw = Twin(cfg, terrain=ground, suspension=suspension)
    w = speed / tw.r_s
    tw.set_sprocket_speed(w, w)
    r0 = tw.window.recentres if tw.window is not None else 0
    n = int(math.ceil(sim_seconds / tw.control_period))
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        tw.step()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sim = n * tw.control_period
    return sim / wall, sim / cpu, (tw.window.recentres - r0) if tw.window is not None else 0


def main_worlds():
    from polibot_sim.terrain.vineyard import node_ground
    from polibot_sim.terrain.world import make_world
    cfg = load_config()
    sc = get_scenario("iso")
    seconds = sc.distance / sc.speed
    one_d = "1-D ISO F 10 m (iso)"
    grounds = {one_d: lambda: make_terrain(sc.terrain, mu=cfg["contact.mu_static"], **sc.terrain_params),
               "2-D ISO F (iso_f)": lambda: make_world("iso_f"), "vineyard": lambda: node_ground("vineyard")}
    print(f"timestep {cfg['simulation.timestep']} s, control period {cfg['simulation.control_period']} s, track "
          f"model {MODELS[int(cfg['track_ground.model'])]}, mujoco {mujoco.__version__}; straight at {sc.speed} m/s "
          f"for {seconds:.1f} s simulated; best of 3, alternating; RTF per wall second and per CPU second of this "
          f"process (the latter what a whole core gives, on a shared machine)")
    print(f"{'ground':<22} {'suspension':<10} {'RTF':>7} {'RTF/CPU':>8} {'cost / 1-D':>11} {'re-centrings':>13}")
    for s in ("unlocked", "locked"):
        best = {k: (0.0, 0.0, 0) for k in grounds}
        for _ in range(3):
            for k, g in grounds.items():
                r = world_rtf(g(), s, cfg, sc.speed, seconds)
                best[k] = (max(best[k][0], r[0]), max(best[k][1], r[1]), r[2])
        base = best[one_d][1]
        for k, (x, xc, n) in best.items():
            print(f"{k:<22} {s:<10} {x:6.1f}x {xc:7.1f}x {base / xc:10.2f}x {n:13d}", flush=True)


def main(argv):
    if argv and argv[0] == "--soil":
        return main_soil(argv[1:] or ["sandy_loam"])
    if argv and argv[0] == "--worlds":
        return main_worlds()
    cfgs = {k: _cfg(k) for k in MODELS}
    names = argv or list(SCENARIOS)
    c = cfgs[1]
    print(f"timestep {c['simulation.timestep']} s, control period {c['simulation.control_period']} s, "
          f"mujoco {mujoco.__version__}")
    print(f"{'scenario':<12} {'suspension':<10} {'RTF coulomb':>12} {'RTF shear':>10} {'cost shear/coulomb':>19}")
    for name in names:
        for s in ("unlocked", "locked"):
            best = {k: 0.0 for k in MODELS}
            for _ in range(3):
                for k in MODELS:
                    best[k] = max(best[k], rtf(name, s, cfgs[k]))
            print(f"{name:<12} {s:<10} {best[0]:11.1f}x {best[1]:9.1f}x {best[0] / best[1]:18.2f}x", flush=True)
    print("\nper 10 ms control period, flat ground, turning (best of 3 x 500):")
    for k, label in MODELS.items():
        a, b = step_cost(cfgs[k])
        print(f"  {label:<8} Twin.step {a:7.1f} us   bare mj_step x n_sub {b:7.1f} us   Twin/bare {a / b:.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
