"""Benchmark: many bags, one command: bags per minute on local processes and on Ray, side by side.

    python bench/bench_batch.py [--bags DIR] [--count 20] [--workers 2] [--repeat 1]

Makes *count* short field bags with the field generator (``polibot_sim.tools.fieldgen``: 1 s still, 2 m
straight at 0.5 m/s, 1 s still, each with its own noise seed) in DIR (default ``out/bench_batch``; kept, and
reused when already there), then validates all of them as ``polibot-sim validate DIR`` does, once with
``--engine local --workers N`` and once with ``--engine ray`` on a local Ray of N CPUs (on the cluster at
``RAY_ADDRESS`` when set). Ray's figure is given with and without its start and stop (one start for all the
repeats); a cluster already up pays only the second. ``--repeat N`` alternates the engines N times (local,
ray, local, ...) and gives the median, as this machine's load varies. Both engines must give the same rows
(all but the wall-clock time of each simulation), or it says so.
"""
import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def make_bags(folder: Path, count: int) -> list[Path]:
    from polibot_sim.tools.fieldgen import Run, Segment, generate
    from polibot_sim.validation.batch import expand_bags
    folder.mkdir(parents=True, exist_ok=True)
    segs = [Segment("stop", 1.0), Segment("straight", 2.0, 0.5), Segment("stop", 1.0)]
    for i in range(count):
        name = f"short_{i:02d}"
        if not (folder / name / "metadata.yaml").is_file():
            generate(Run(name, "flat", segs, "asphalt"), folder, seed=100 + i)
    return [b for b in expand_bags([folder]) if b.name.startswith("short_")][:count]


def _numbers(rows):
    return [r | {"metrics": {k: v for k, v in r["metrics"].items() if k != "sim_wall_s"}} if "metrics" in r else r
            for r in rows]


def main(argv) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bags", default=str(ROOT / "out" / "bench_batch"), help="folder for the generated bags")
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1, help="runs of each engine, alternating (the median)")
    a = ap.parse_args(argv)
    if min(a.count, a.workers, a.repeat) < 1:
        ap.error(f"--count, --workers and --repeat must be at least 1, got {a.count}, {a.workers}, {a.repeat}")
    try:
        import ray
    except ImportError:
        sys.exit("bench_batch: ray is not installed (pip install '.[cluster]'; requirements.txt has it)")
    from polibot_sim.validation.batch import validate_many

    t0 = time.perf_counter()
    bags = make_bags(Path(a.bags), a.count)
    print(f"{len(bags)} bags in {a.bags} (made or found in {time.perf_counter() - t0:.1f} s)")
    t0 = time.perf_counter()
    if os.environ.get("RAY_ADDRESS"):
        ray.init(include_dashboard=False)
    else:
        ray.init(num_cpus=a.workers, include_dashboard=False)
    t_init = time.perf_counter() - t0
    walls = {"local": [], "ray": []}
    for _ in range(a.repeat):
        for engine in ("local", "ray"):
            t0 = time.perf_counter()
            res = validate_many(bags, workers=a.workers, engine=engine)
            walls[engine].append(time.perf_counter() - t0)
            if engine == "local":
                local = res
            else:
                on_ray = res
    t0 = time.perf_counter()
    ray.shutdown()
    t_stop = time.perf_counter() - t0
    t_local, t_ray = statistics.median(walls["local"]), statistics.median(walls["ray"])

    n = len(bags)
    field = sum(r["metrics"]["duration_s"] for r in local["bags"] if "metrics" in r)
    print(f"{n} bags, {field:.0f} s of field data in all ({field / n:.1f} s a bag); "
          f"{os.cpu_count()} cores on this machine; OMP_NUM_THREADS {os.environ.get('OMP_NUM_THREADS', 'unset')} "
          "(Ray sets 1 in its workers where it is unset)")
    print(f"{'engine (median of ' + str(a.repeat) + ')':<40}{'wall s':>8}{'bags/min':>10}   each run, s")
    rows = [(f"local processes (--workers {local['workers']})", t_local, walls["local"]),
            (f"ray, {on_ray['workers']} CPUs, tasks only", t_ray, walls["ray"]),
            (f"ray, with its start {t_init:.1f} s and stop {t_stop:.1f} s", t_init + t_ray + t_stop, [])]
    for label, wall, each in rows:
        print(f"{label:<40}{wall:>8.1f}{n / wall * 60:>10.1f}   {' '.join(f'{w:.1f}' for w in each)}")
    same = _numbers(on_ray["bags"]) == _numbers(local["bags"])
    failed = [r["name"] for r in local["bags"] if "error" in r]
    print(f"rows: {'the same on both engines' if same else 'DIFFERENT between the engines'}; "
          f"failed: {failed or 'none'}; E mean {local['totals'].get('E_mean', math.nan):.2f} %")
    return 0 if same and not failed else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
