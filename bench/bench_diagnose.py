"""Benchmark: `diagnose` on the asphalt bag with the whole catalog, 2 processes (issue 12 target: <= 60 s on
the 2-core machine), the stepwise search against the nominal model's own null.

    python bench/bench_diagnose.py [BAG]
"""
import sys
import time
from pathlib import Path

from polibot_sim.bags import read_field_bag
from polibot_sim.config import load_config
from polibot_sim.diagnosis.diagnose import BagCase, diagnose

ROOT = Path(__file__).resolve().parents[1]


def main(argv):
    bag = argv[0] if argv else str(ROOT / "bags" / "asphalt_turns")
    t0 = time.perf_counter()
    res = diagnose([BagCase(Path(bag).name, read_field_bag(bag))], load_config(), workers=2)
    wall = time.perf_counter() - t0
    kept = ", ".join(f"{e['effect']} {e['params']}" for e in res["ranking"] if e["significant"])
    print(f"diagnose {Path(bag).name}: {wall:.0f} s wall, {res['null']['simulations']} simulations, "
          f"{len(res['steps'])} steps, {len(res['not_applicable'])} effects not applicable; kept: {kept or 'none'}")


if __name__ == "__main__":
    main(sys.argv[1:])
