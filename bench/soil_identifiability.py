"""What a bag can tell of its soil (issue 22): the rank and conditioning of the soil effects' sensitivity columns.

    python bench/soil_identifiability.py                       # sandy loam and clayey soil, pivot_speeds and diag_loop
    python bench/soil_identifiability.py --soil sandy_loam --run diag_loop

For each soil and run it makes a bag with fieldgen (the config's sensor noise, seed 3, no other effect), takes
the diagnosis' residual blocks (polibot_sim.diagnosis.stepwise.blocks_of, the diagnosis' scales) of the firm
model with soil_shear (c, phi, K) and soil_sinkage (z0, n) at the soil's own values, and finite-difference
columns there (steps of 2 % of each parameter's range, as the diagnosis takes them).  It prints the columns'
singular values, their condition number, and each parameter's standard error relative to its value, scaled by
the residual's own RMS (the linearised estimator with white residuals: a lower bound on the diagnosis' interval,
which takes the null copies' correlated residuals).  A parameter whose relative error is of order one is not
identified by that run.
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from polibot_sim.config import load_config
from polibot_sim.diagnosis.diagnose import SIG
from polibot_sim.diagnosis.stepwise import PHYSICAL_BLOCKS, blocks_of, vec
from polibot_sim.effects import make_effect
from polibot_sim.effects.catalog import SOIL_Z0_MIN, SoilShear, SoilSinkage
from polibot_sim.physics.terramechanics import soil_from_config, uniform_track_pressure
from polibot_sim.tools.fieldgen import RUNS, generate
from polibot_sim.validation.validate import validate_bag

NAMES = ("c", "phi", "K", "z0", "n")
PARAMS = {p.name: p for p in SoilShear.params + SoilSinkage.params}


def truth(cfg, soil: str) -> np.ndarray:
    s = soil_from_config(cfg, soil)
    z0 = s.static_sinkage(cfg["track.belt_width"], uniform_track_pressure(cfg))
    return np.array([s.c / 1e3, math.degrees(s.phi), s.K * 1e3, max(1e3 * z0, 1e3 * SOIL_Z0_MIN), s.n])


def residual(bag: Path, cfg, th: np.ndarray) -> np.ndarray:
    effs = [make_effect("soil_shear", c=th[0], phi=th[1], K=th[2]), make_effect("soil_sinkage", z0=th[3], n=th[4])]
    return vec([blocks_of(validate_bag(bag, cfg, effects=effs), SIG)], PHYSICAL_BLOCKS)


def study(soil: str, run: str, out: Path) -> None:
    cfg = load_config()
    t0 = time.perf_counter()
    bag = generate(RUNS[run], out / soil, effects=[], seed=3, soil=soil)
    th = truth(cfg, soil)
    r0 = residual(bag, cfg, th)
    cols = []
    for j, name in enumerate(NAMES):
        p = PARAMS[name]
        h = 0.02 * (p.hi - p.lo)
        if th[j] + h > p.hi:
            h = -h
        t = th.copy()
        t[j] += h
        cols.append((residual(bag, cfg, t) - r0) / h)
    J = np.stack(cols, axis=1)
    sv = np.linalg.svd(J, compute_uv=False)
    s2 = float(r0 @ r0) / max(len(r0) - len(NAMES), 1)
    se = np.sqrt(np.diag(s2 * np.linalg.pinv(J.T @ J)))
    sub = np.linalg.svd(J[:, :3], compute_uv=False)
    print(f"{soil} on {run} ({len(r0)} residuals, {time.perf_counter() - t0:.0f} s): truth "
          + ", ".join(f"{n} {v:.4g}" for n, v in zip(NAMES, th)))
    print(f"  all five: singular values {np.array2string(sv, precision=3)}, condition {sv[0] / sv[-1]:.3g}")
    print(f"  soil_shear's three: singular values {np.array2string(sub, precision=3)}, condition "
          f"{sub[0] / sub[-1]:.3g}")
    print("  standard error / value: " + ", ".join(f"{n} {e / abs(v):.3g}" for n, e, v in zip(NAMES, se, th)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--soil", action="append", choices=["sandy_loam", "clayey_soil", "vineyard_loam", "dry_sand"])
    ap.add_argument("--run", action="append", choices=["pivot_speeds", "diag_loop"])
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for soil in a.soil or ["sandy_loam", "clayey_soil"]:
            for run in a.run or ["pivot_speeds", "diag_loop"]:
                study(soil, run, Path(tmp) / run)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
