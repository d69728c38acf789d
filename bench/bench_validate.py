"""Benchmark: offline validation speed (field seconds per wall second), target >= 20x on the asphalt bag.

    python bench/bench_validate.py [--runs N] [BAG ...]

Each run is a fresh Python process doing what ``polibot-sim validate BAG`` does (``validate_bag``: read
the bag, simulate it, compute the metrics), timed from the call to its return, so every one-time cost
(typestore, the model's static analysis) is counted; only the interpreter start and the imports are not.
The median over the runs is the figure (this machine's timings vary by about 10 % run to run).
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
from polibot_sim.config import load_config
from polibot_sim.validation.validate import validate_bag
cfg = load_config()
t0 = time.perf_counter()
v = validate_bag(sys.argv[1], cfg)
wall = time.perf_counter() - t0
print(json.dumps({"wall": wall, "duration": v.metrics["duration_s"], "sim_wall": v.sim.wall_s}))
"""


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("bags", nargs="*", default=[str(ROOT / "bags" / "asphalt_turns")])
    a = ap.parse_args(argv)
    if a.runs < 1:
        ap.error(f"--runs must be at least 1, got {a.runs}")
    for b in a.bags:
        runs = []
        for _ in range(a.runs):
            out = subprocess.run([sys.executable, "-c", CHILD, b], capture_output=True, text=True, cwd=ROOT,
                                 env={**os.environ, "PYTHONPATH": str(ROOT)})
            if out.returncode != 0:
                sys.exit(f"validate_bag({b}) failed:\n{out.stderr.strip()}")
            runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
        walls = [r["wall"] for r in runs]
        dur = runs[0]["duration"]
        med = statistics.median(walls)
        print(f"{Path(b).name}: {dur:.1f} s of field data; validate_bag {med:.2f} s median of {len(walls)} "
              f"(min {min(walls):.2f}, max {max(walls):.2f}; "
              f"simulation {statistics.median(r['sim_wall'] for r in runs):.2f} s)"
              f" -> {dur / med:.1f}x real time (min {dur / max(walls):.1f}x, max {dur / min(walls):.1f}x)")


if __name__ == "__main__":
    main(sys.argv[1:])
