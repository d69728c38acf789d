"""Benchmark: the C shear law built from a source with other compiler flags, in one process, alternating; the CPU
time of one replay of a bag with each build and whether their runs are the same to the bit.

    python bench/shear_flags.py                                  # this tree's source: -O2 against FLAGS
    python bench/shear_flags.py --source /tmp/old/polibot_sim/physics/_shear.c --reps 6
    python bench/shear_flags.py --bag bags/asphalt_turns --flags="-O2" --flags="-O3 -march=native -ffp-contract=off"
    python bench/shear_flags.py --soil sandy_loam     # the model on a soil of the config's soils: (the soil law)

Each build is compiled into a temporary folder as polibot_sim.physics.shear_c does (against the mujoco wheel's
headers), loaded with ctypes and put in place of the library the Twin uses; the replay is
polibot_sim.validation.replay_sim.simulate_bag with skid resistance and track slip (the shear law's lateral mu and
K moved).  Prints, for each (source, flags), the least and the median process CPU time over --reps replays (the
machine is shared: CPU time, not wall time, and the least is the least disturbed) and the digest of the runs
(every array of the trace): one digest for every build means the same runs to the bit.
"""
from __future__ import annotations

import argparse
import ctypes as C
import hashlib
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import mujoco

from polibot_sim.physics import shear_c as SC

ROOT = Path(__file__).resolve().parents[1]


def build(src: Path, flags: list[str], out: Path):
    mj = Path(mujoco.__file__).parent
    lib = sorted(mj.glob("libmujoco.so*"))[0]
    subprocess.run(["cc", *flags, "-shared", "-fPIC", "-std=c99", f"-I{mj / 'include'}", str(src), "-o", str(out),
                    str(lib), f"-Wl,-rpath,{mj}", "-lm"], check=True)
    so = C.CDLL(str(out))
    so.shear_update.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(SC._Ctx), C.c_double, SC._D]
    so.shear_period.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(SC._Ctx), C.c_int, C.c_int, SC._D, C.c_double,
                                SC._I]
    return so


def digest(tr) -> str:
    fields = ("t", "gps", "yaw", "acc_z", "torque_motor", "sprocket_speed", "base", "battery", "attitude")
    return hashlib.sha256(b"".join(getattr(tr, f).tobytes() for f in fields)).hexdigest()[:12]


def main(argv=None) -> int:
    from polibot_sim.bags import read_field_bag
    from polibot_sim.config import load_config
    from polibot_sim.effects import make_effect
    from polibot_sim.validation.replay_sim import simulate_bag
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", action="append", help="a _shear.c (default: this tree's); several: each is built")
    ap.add_argument("--flags", action="append", help="compiler flags, one string a build (default: -O2 and FLAGS)")
    ap.add_argument("--bag", default=str(ROOT / "bags" / "asphalt_turns"))
    ap.add_argument("--reps", type=int, default=4)
    ap.add_argument("--soil", help="the model on this soil of the config's soils: (default: firm ground)")
    a = ap.parse_args(argv)
    sources = [Path(s) for s in (a.source or [SC._SRC])]
    variants = [f.split() for f in a.flags] if a.flags else [["-O2"], list(SC.FLAGS)]
    fd, cfg = read_field_bag(a.bag), load_config()
    if a.soil:
        cfg.extra["soil"] = a.soil
    effs = [make_effect("skid_resistance", mu_t=0.1), make_effect("track_slip", k=0.1)]
    builds, times, digests = {}, {}, {}
    with tempfile.TemporaryDirectory(prefix="shear-flags-") as tmp:
        for i, src in enumerate(sources):
            for j, flags in enumerate(variants):
                name = f"{src} {' '.join(flags)}"
                builds[name] = build(src, flags, Path(tmp) / f"shear-{i}-{j}.so")
        simulate_bag(fd, cfg, effs, name=Path(a.bag).name)  # the static setup, once
        for r in range(a.reps):
            for name in (list(builds) if r % 2 == 0 else list(builds)[::-1]):
                SC._LIB = builds[name]
                t0 = time.process_time()
                tr = simulate_bag(fd, cfg, effs, name=Path(a.bag).name)
                times.setdefault(name, []).append(time.process_time() - t0)
                digests.setdefault(name, set()).add(digest(tr))
    base = min(times[next(iter(builds))])
    print(f"{a.bag}: {a.reps} replays each, alternating; process CPU s")
    for name in builds:
        ts = times[name]
        print(f"  least {min(ts):6.3f} ({min(ts) / base:5.3f}) median {statistics.median(ts):6.3f}  runs "
              f"{', '.join(sorted(digests[name]))}  {name}")
    same = len(set().union(*digests.values())) == 1
    print(f"the same runs to the bit: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
