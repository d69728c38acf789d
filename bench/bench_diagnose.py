"""Benchmark: `diagnose` on the asphalt bag with the whole catalog, 2 processes (issue 12 target: <= 60 s on
the 2-core machine), the stepwise search against the nominal model's own null; then the same diagnosis again
through the simulation cache the first one filled (issue 24 target: at least 3x faster).

    python bench/bench_diagnose.py [BAG]            # first (no cache) and second (cache) diagnosis
    python bench/bench_diagnose.py --once [BAG]     # the first only, with the cache off (as before issue 24)
    python bench/bench_diagnose.py --speed-set [OUT]  # every bag of bench/speed_bags.py (made into OUT, default
                                                      # out/speed_bags), the cache off (issue 25: each <= 120 s)
    python bench/bench_diagnose.py --speed-set --only=long_side_force,circle_r30   # some of them

The cache is a fresh temporary folder, removed at the end; the user's cache is not touched.  The two
diagnoses must give the same result to every digit (checked; exit status 1 otherwise).
"""
import json
import sys
import tempfile
import time
from pathlib import Path

from polibot_sim.bags import read_field_bag
from polibot_sim.cache import SimCache
from polibot_sim.config import load_config
from polibot_sim.diagnosis.diagnose import BagCase, diagnose

ROOT = Path(__file__).resolve().parents[1]


def _run(bag, cache):
    t0 = time.perf_counter()
    res = diagnose([BagCase(Path(bag).name, read_field_bag(bag))], load_config(), workers=2, cache=cache)
    return res, time.perf_counter() - t0


def _line(bag, what, res, wall):
    kept = ", ".join(f"{e['effect']} {e['params']}" for e in res["ranking"] if e["significant"])
    c = res["cache"]
    print(f"diagnose {Path(bag).name} ({what}): {wall:.1f} s wall, {res['null']['simulations']} simulations "
          f"({c['reused']} from the cache, {c['simulated']} run), {len(res['steps'])} steps, "
          f"{len(res['not_applicable'])} effects not applicable; kept: {kept or 'none'}", flush=True)


def _cpu() -> float:
    """CPU seconds of this process and of its children that have ended (a diagnosis' pool ends with it)."""
    import resource
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _speed_set(out: Path, only: list[str]) -> int:
    import pickle

    from speed_bags import generate_all
    rows = []
    for path, note in generate_all(out):
        if only and path.stem not in only:
            continue
        fd = pickle.loads(path.read_bytes()) if path.suffix == ".pkl" else read_field_bag(path)
        t0, c0 = time.perf_counter(), _cpu()
        res = diagnose([BagCase(path.stem, fd)], load_config(), workers=2, cache=SimCache(None))
        wall, cpu = time.perf_counter() - t0, _cpu() - c0
        dur = float(fd.joints.t[-1] - fd.joints.t[0])
        kept = ", ".join(e["effect"] for e in res["ranking"] if e["significant"]) or "none"
        u = res.get("unexplained") or {}
        rows.append(wall)
        print(f"{path.stem:<28} {dur:6.1f} s bag {wall:7.1f} s wall {cpu:7.1f} s CPU {res['null']['simulations']:4d} "
              f"simulations  "
              f"kept: {kept}{'; unexplained' if u.get('unexplained') else ''}  ({note})", flush=True)
    print(f"{len(rows)} bags: the slowest {max(rows):.1f} s, median {sorted(rows)[len(rows) // 2]:.1f} s")
    return 0


def main(argv):
    if "--speed-set" in argv:
        only = [a.split("=", 1)[1] for a in argv if a.startswith("--only=")]
        rest = [a for a in argv if a != "--speed-set" and not a.startswith("--only=")]
        sys.path.insert(0, str(ROOT / "bench"))
        return _speed_set(Path(rest[0]) if rest else ROOT / "out" / "speed_bags",
                          [n for o in only for n in o.split(",")])
    once = "--once" in argv
    argv = [a for a in argv if a != "--once"]
    bag = argv[0] if argv else str(ROOT / "bags" / "asphalt_turns")
    if once:
        res, wall = _run(bag, SimCache(None))
        _line(bag, "cache off", res, wall)
        return 0
    with tempfile.TemporaryDirectory(prefix="bench-diagnose-cache-") as tmp:
        first, w1 = _run(bag, SimCache(tmp))
        _line(bag, "first, empty cache", first, w1)
        second, w2 = _run(bag, SimCache(tmp))
        _line(bag, "second, same cache", second, w2)
    same = json.dumps([first["ranking"], first["steps"]], default=str) == \
        json.dumps([second["ranking"], second["steps"]], default=str)
    print(f"second / first: {w2 / w1:.3f} ({w1 / w2:.1f}x faster); same ranking and steps: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
