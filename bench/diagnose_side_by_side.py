"""Benchmark: ``diagnose`` in this tree beside another tree (a worktree of an older commit), the same bags,
one fresh interpreter a diagnosis, alternating (this, other, other, this, ...), the simulation cache off.

    git worktree add /tmp/diag-before <commit>
    python bench/diagnose_side_by_side.py /tmp/diag-before                       # the asphalt bag, 2 rounds
    python bench/diagnose_side_by_side.py /tmp/diag-before BAG other.pkl --rounds 3 --workers 2

A bag is a bag folder or a pickled ``FieldData`` (``*.pkl``: a bag edited after reading, such as one whose physics
the catalog cannot express).  Each run prints its wall time, the CPU time of the interpreter and its pool, the
simulations asked for and a digest of the result (ranking, steps, model, every float to the bit); the table
gives every wall time of each tree (the machine is shared: the spread is the noise) and whether the two trees'
results are the same to the bit.  The other tree's polibot_sim is imported through PYTHONPATH, with this venv.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_MEASURE = r"""
import hashlib, json, pickle, resource, sys, time
from pathlib import Path
import numpy as np
import polibot_sim
from polibot_sim.bags import read_field_bag
from polibot_sim.cache import SimCache
from polibot_sim.config import load_config
from polibot_sim.diagnosis.diagnose import BagCase, diagnose
bag, workers = sys.argv[1], int(sys.argv[2])
fd = pickle.loads(Path(bag).read_bytes()) if bag.endswith(".pkl") else read_field_bag(bag)
name = Path(bag).stem if bag.endswith(".pkl") else Path(bag).name
cfg = load_config()
t0 = time.perf_counter()
res = diagnose([BagCase(name, fd)], cfg, workers=workers, cache=SimCache(None))
wall = time.perf_counter() - t0
me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
def plain(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    return repr(o)
def nowall(o):  # the seconds a simulation took are not a result
    if isinstance(o, dict):
        return {k: nowall(v) for k, v in o.items() if "wall" not in str(k)}
    if isinstance(o, (list, tuple)):
        return [nowall(v) for v in o]
    return o
keep = nowall({k: res[k] for k in ("ranking", "steps", "selected", "model", "unexplained", "next_run")})
text = json.dumps(keep, default=plain, sort_keys=True)
if len(sys.argv) > 3:
    Path(sys.argv[3]).write_text(json.dumps(keep, default=plain, sort_keys=True, indent=1))
print(json.dumps({"tree": polibot_sim.__file__, "wall": wall, "cpu": me.ru_utime + me.ru_stime + kids.ru_utime
                  + kids.ru_stime, "simulations": res["null"]["simulations"], "digest": hashlib.sha256(
                      text.encode()).hexdigest()[:16],
                  "kept": [(e["effect"], e["params"]) for e in res["ranking"] if e["significant"]]}))
"""


def measure(tree: Path, bag: str, workers: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), POLIBOT_SIM_CACHE="0")
    r = subprocess.run([sys.executable, "-c", _MEASURE, bag, str(workers)], cwd=tree, env=env, capture_output=True,
                       text=True)
    if r.returncode != 0:
        raise SystemExit(f"{tree}: the diagnosis of {bag} failed:\n{r.stderr[-3000:]}")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    if not out["tree"].startswith(str(tree)):
        raise SystemExit(f"{tree}: imported {out['tree']}, not this tree's polibot_sim")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", help="the other tree (a git worktree)")
    ap.add_argument("bags", nargs="*", default=[str(ROOT / "bags" / "asphalt_turns")])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    trees = {"this": ROOT, "other": Path(a.other).resolve()}
    runs = {(t, b): [] for t in trees for b in a.bags}
    for i in range(a.rounds):
        order = list(trees) if i % 2 == 0 else list(trees)[::-1]
        for b in a.bags:
            for t in order:
                r = measure(trees[t], str(Path(b).resolve()), a.workers)
                runs[(t, b)].append(r)
                print(f"round {i + 1} {t:<5} {Path(b).name:<24} {r['wall']:6.1f} s wall, {r['cpu']:6.1f} s CPU, "
                      f"{r['simulations']} simulations, result {r['digest']}", flush=True)
    print(f"\nthis = {ROOT}, other = {trees['other']}; {a.rounds} rounds alternating, {a.workers} workers, cache off")
    print(f"{'bag':<24} {'tree':<6} {'wall s (each run)':<26} {'median':>7} {'CPU s':>7} {'sims':>5}  result")
    for b in a.bags:
        for t in trees:
            rs = runs[(t, b)]
            walls = [r["wall"] for r in rs]
            print(f"{Path(b).name:<24} {t:<6} {', '.join(f'{w:.1f}' for w in walls):<26} "
                  f"{statistics.median(walls):7.1f} {statistics.median(r['cpu'] for r in rs):7.1f} "
                  f"{rs[0]['simulations']:5d}  {rs[0]['digest']}")
        same = {r["digest"] for t in trees for r in runs[(t, b)]}
        ratio = statistics.median(r["wall"] for r in runs[("this", b)]) / \
            statistics.median(r["wall"] for r in runs[("other", b)])
        print(f"{'':<24} this/other median wall {ratio:.3f}; the same result to the bit: {len(same) == 1}")
        print(f"{'':<24} kept (this): {runs[('this', b)][0]['kept']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
