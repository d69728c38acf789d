"""Benchmark: `diagnose` on the asphalt bag with the whole catalog (target: within 2 minutes, 2 processes).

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
    top = res["ranking"][0]
    print(f"diagnose {Path(bag).name}: {wall:.0f} s wall, {len(res['ranking'])} effects fitted, "
          f"{len(res['not_applicable'])} not applicable; top: {top['effect']} ({top['improvement'] * 100:.0f} %)")


if __name__ == "__main__":
    main(sys.argv[1:])
