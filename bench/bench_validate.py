"""Benchmark: offline validation speed (simulated seconds per wall second), target >= 20x on the asphalt bag.

    python bench/bench_validate.py [BAG ...]
"""
import sys
import time
from pathlib import Path

from polibot_sim.bags import read_field_bag
from polibot_sim.config import load_config
from polibot_sim.validation.validate import validate_data

ROOT = Path(__file__).resolve().parents[1]


def main(argv):
    bags = argv or [str(ROOT / "bags" / "asphalt_turns")]
    cfg = load_config()
    for b in bags:
        t0 = time.perf_counter()
        fd = read_field_bag(b, skip=("gps_aux", "currents", "pwm", "cmd_vel"))  # as validate_bag reads it
        t1 = time.perf_counter()
        v = validate_data(fd, cfg, name=Path(b).name)
        t2 = time.perf_counter()
        dur = v.metrics["duration_s"]
        print(f"{Path(b).name}: {dur:.1f} s of field data; read {t1 - t0:.2f} s, validate {t2 - t1:.2f} s "
              f"-> {dur / (t2 - t0):.1f}x real time (whole command path, bag read included)")


if __name__ == "__main__":
    main(sys.argv[1:])
