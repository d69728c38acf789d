"""Benchmark: real-time factor (simulated s per wall s, one process) of every scenario at the default fidelity.

    python bench/rtf.py            # every scenario, both suspension states, plus flat driving
    python bench/rtf.py flat iso   # some of them

Targets (issue 2): >= 20x on flat ground and >= 10x on the ISO profile on the 2-core reference machine.
The figure is the physics loop only (Twin.step, as the scenario runner drives it), after the model is built.
"""
import math
import sys
import time

from polibot_sim.config import load_config
from polibot_sim.physics.core import Twin
from polibot_sim.scenarios.runner import SCENARIOS, get_scenario
from polibot_sim.terrain import make_terrain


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


def main(argv):
    cfg = load_config()
    names = argv or list(SCENARIOS)
    print(f"timestep {cfg['simulation.timestep']} s, control period {cfg['simulation.control_period']} s")
    print(f"{'scenario':<12} {'suspension':<10} {'RTF':>7}")
    for name in names:
        for s in ("unlocked", "locked"):
            print(f"{name:<12} {s:<10} {rtf(name, s, cfg):7.1f}x", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
