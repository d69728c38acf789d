"""Benchmark (issue 25 item 3): the diagnosis on generated bags with a known truth -- top-k hits, spurious effects
kept, the share of 95 % intervals that hold the truth, wall time a bag.

    python bench/coverage.py                          # every case of bench/coverage_cases.json, resumed
    python bench/coverage.py --cases 0:10             # cases 0 .. 9 only
    python bench/coverage.py --report [--markdown]    # the table of the results so far, nothing run
    python bench/coverage.py --make-cases             # write bench/coverage_cases.json afresh (--seed, --n)

The cases (bench/coverage_cases.json, committed: the seed list) are made by :func:`make_cases` from one seed: one
to three hidden effects of the catalog's flat-ground effects at a time (:data:`POOL`; every fourth case a
look-alike pair of :data:`LOOK_ALIKE`), each parameter drawn uniformly from 25-80 % of the way from "off" to a
bound of the catalog's range (Param.lo/hi; the side at random where off is inside the range: an effect far weaker
than that is not one to find, and a fit pinned at a bound is not kept), a random manoeuvre (straights both ways,
pivots, arcs either way, stops; 30-70 s), a noise seed of its own; and 5 nominal cases (no hidden effect: other
noise seeds, three of them integrated at another time step).  Each case's bag is generated with
``polibot_sim.tools.fieldgen.generate`` and diagnosed on the whole catalog (``diagnose``, 2 workers).

Results go to OUT/results.jsonl (default out/coverage), one line a case as it finishes; a case already there is
not run again, so an interrupted run resumes.  Scores:

* **top-k hit**: the k hidden effects are all kept and are the first k entries of the ranking (kept effects first;
  an effect ranked high but not kept is no hit); a nominal case: nothing kept;
* **spurious**: kept effects that are not hidden (one named alike to a hidden one is counted too, and said);
* **coverage**: of the 95 % intervals given on a hidden effect's parameters, the share holding the truth.
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "bench" / "coverage_cases.json"
# the catalog's effects a flat-ground run on firm ground can show (the suspension needs obstacles; the soil
# effects are issue 22's and a soil run of their own)
POOL = ("track_slip", "skid_resistance", "track_radius_asymmetry", "rolling_resistance", "cog_offset",
        "terrain_slope", "gps_latency", "gps_antenna_offset", "imu_heading_bias")
# pairs the diagnosis has found alike on some manoeuvres (issue 12, issue 25)
LOOK_ALIKE = (("skid_resistance", "cog_offset"), ("gps_latency", "gps_antenna_offset"),
              ("track_slip", "skid_resistance"), ("terrain_slope", "track_slip"),
              ("rolling_resistance", "terrain_slope"))
SHARE = (0.25, 0.8)  # a parameter's distance from off, as a share of the way to the bound


@dataclass
class Case:
    id: int
    kind: str  # 'effects', 'look-alike' or 'nominal'
    effects: dict[str, dict[str, float]]  # hidden effect -> its parameters (every one, off included)
    segments: list[list]  # fieldgen Segments as [kind, value, speed, radius]
    seed: int  # fieldgen's noise seed
    timestep: float | None = None  # the field robot's integration step (None: the config's)


@dataclass
class Outcome:
    id: int
    kind: str
    truth: dict
    kept: list[dict]  # {effect, params, ci, confounded_with}
    ranking: list[str]
    top_k_hit: bool
    spurious: list[str]
    spurious_alike: list[str]  # of the spurious, those named alike to a hidden effect
    intervals: int  # 95 % intervals given on hidden effects' parameters
    covered: int  # of those, how many hold the truth
    missed_effects: list[str]  # hidden effects not kept
    wall_s: float
    simulations: int
    duration_s: float
    unexplained: bool
    misses: list[dict] = field(default_factory=list)  # intervals that missed: {effect, param, truth, ci}
    error: str | None = None  # the diagnosis failed: its exception, in one line (the case counts as a miss)


def _draw_params(cls, rng) -> dict[str, float]:
    out = {}
    for p in cls.params:
        sides = [b for b in (p.lo, p.hi) if b != p.off]
        bound = sides[int(rng.integers(len(sides)))]
        out[p.name] = float(p.off + rng.uniform(*SHARE) * (bound - p.off))
    return out


def _draw_segments(rng) -> list[list]:
    segs, t = [["stop", 1.0, 0.5, 0.0]], 1.0
    while t < 30.0 or (t < 70.0 and rng.random() < 0.6):
        kind = str(rng.choice(["straight", "straight", "pivot", "arc", "arc"]))
        speed = float(rng.uniform(0.3, 0.6))
        if kind == "straight":
            dist = float(rng.uniform(2.0, 6.0))
            segs.append(["straight", dist, speed if rng.random() < 0.75 else -speed, 0.0])
            t += dist / speed
        elif kind == "pivot":
            ang = float(rng.uniform(math.pi / 4, math.pi)) * (1 if rng.random() < 0.5 else -1)
            segs.append(["pivot", ang, speed, 0.0])
            t += abs(ang) * 0.4 / speed  # track gauge about 0.8 m: each track moves B/2 a radian
        else:
            dist, radius = float(rng.uniform(4.0, 10.0)), float(rng.uniform(2.0, 8.0))
            segs.append(["arc", dist, speed, radius * (1 if rng.random() < 0.5 else -1)])
            t += dist / speed
        segs.append(["stop", 0.5, 0.5, 0.0])
        t += 0.5
    segs.append(["stop", 1.0, 0.5, 0.0])
    return segs


def make_cases(seed: int = 2025, n: int = 40, nominal: int = 5) -> list[Case]:
    """*n* cases with hidden effects (every fourth a look-alike pair) and *nominal* without, from *seed*."""
    from polibot_sim.effects import catalog
    cat = catalog()
    rng = np.random.default_rng(seed)
    cases = []
    for i in range(n):
        if i % 4 == 3:
            names, kind = list(LOOK_ALIKE[(i // 4) % len(LOOK_ALIKE)]), "look-alike"
        else:
            names, kind = sorted(rng.choice(POOL, size=int(rng.integers(1, 4)), replace=False).tolist()), "effects"
        cases.append(Case(i, kind, {nm: _draw_params(cat[nm], rng) for nm in names}, _draw_segments(rng),
                          int(rng.integers(1, 10_000))))
    for j in range(nominal):
        cases.append(Case(n + j, "nominal", {}, _draw_segments(rng), int(rng.integers(1, 10_000)),
                          (0.001, 0.00125, 0.002)[j] if j < 3 else None))
    return cases


def load_cases(path: Path = CASES) -> list[Case]:
    return [Case(**c) for c in json.loads(path.read_text())["cases"]]


def _bag(case: Case, folder: Path):
    from polibot_sim.bags import read_field_bag
    from polibot_sim.config import load_config
    from polibot_sim.effects import make_effect
    from polibot_sim.tools.fieldgen import Run, Segment, generate
    cfg = load_config()
    if case.timestep is not None:
        cfg.set("simulation.timestep", case.timestep, source="bench/coverage.py: the field robot's own step")
    run = Run(f"case_{case.id:02d}", "flat", [Segment(k, v, s, r) for k, v, s, r in case.segments], "asphalt")
    effs = [make_effect(n, **p) for n, p in case.effects.items()]
    return read_field_bag(generate(run, folder, cfg=cfg, effects=effs, seed=case.seed))


def score(case: Case, res: dict, wall: float, duration: float) -> Outcome:
    """The case's scores from its diagnosis *res* (see the module doc)."""
    truth = case.effects
    kept = [e for e in res["ranking"] if e["significant"]]
    names = [e["effect"] for e in res["ranking"]]
    k = len(truth)
    hit = {e["effect"] for e in kept[:k]} == set(truth) and (k > 0 or not kept)
    spurious = [e["effect"] for e in kept if e["effect"] not in truth]
    alike = [e["effect"] for e in kept if e["effect"] not in truth and set(e["confounded_with"]) & set(truth)]
    n_ci = n_cov = 0
    misses = []
    for e in kept:
        for p, v in truth.get(e["effect"], {}).items():
            lo, hi = e["ci"][p]
            n_ci += 1
            if lo <= v <= hi:
                n_cov += 1
            else:
                misses.append({"effect": e["effect"], "param": p, "truth": v, "fit": e["params"][p], "ci": [lo, hi]})
    u = res.get("unexplained") or {}
    return Outcome(case.id, case.kind, truth, [{k_: e[k_] for k_ in ("effect", "params", "ci", "confounded_with")}
                                               for e in kept], names, bool(hit), spurious, alike, n_ci, n_cov,
                   [n for n in truth if n not in {e["effect"] for e in kept}], wall, int(res["null"]["simulations"]),
                   duration, bool(u.get("unexplained")), misses)


def run_case(case: Case, out: Path, workers: int, keep_bags: bool) -> Outcome:
    from polibot_sim.cache import SimCache
    from polibot_sim.config import load_config
    from polibot_sim.diagnosis.diagnose import BagCase, diagnose
    folder = out / "bags" / f"case_{case.id:02d}"
    fd = _bag(case, folder)
    duration = float(fd.joints.t[-1] - fd.joints.t[0])
    t0 = time.perf_counter()
    try:
        res = diagnose([BagCase(f"case_{case.id:02d}", fd)], load_config(), workers=workers, cache=SimCache(None))
    except Exception as exc:  # noqa: BLE001 - a failed diagnosis is a result of the benchmark, not its end
        wall = time.perf_counter() - t0
        return Outcome(case.id, case.kind, case.effects, [], [], False, [], [], 0, 0, list(case.effects), wall, 0,
                       duration, False, [], f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
    wall = time.perf_counter() - t0
    if not keep_bags:
        shutil.rmtree(folder, ignore_errors=True)
    return score(case, res, wall, duration)


def done_ids(results: Path) -> set[int]:
    if not results.exists():
        return set()
    return {json.loads(ln)["id"] for ln in results.read_text().splitlines() if ln.strip()}


def _line(o: Outcome) -> str:
    truth = ", ".join(f"{n} " + " ".join(f"{v:.3g}" for v in p.values()) for n, p in o.truth.items()) or "nominal"
    kept = ", ".join(e["effect"] for e in o.kept) or ("FAILED: " + o.error if o.error else "none")
    cov = f"{o.covered}/{o.intervals}" if o.intervals else "-"
    return (f"{o.id:>3} {o.kind:<10} {'hit' if o.top_k_hit else 'MISS':<4} {len(o.spurious):>2} {cov:>5} "
            f"{o.wall_s:6.1f} {o.duration_s:5.1f}  {truth}  ->  {kept}")


def summary(outs: list[Outcome]) -> dict:
    eff = [o for o in outs if o.kind != "nominal"]
    nom = [o for o in outs if o.kind == "nominal"]
    n_ci, n_cov = sum(o.intervals for o in eff), sum(o.covered for o in eff)
    walls = sorted(o.wall_s for o in outs)
    return {"cases": len(eff), "top_k_hits": sum(o.top_k_hit for o in eff), "failed": sum(bool(o.error) for o in outs),
            "spurious": sum(len(o.spurious) for o in eff),
            "spurious_alike": sum(len(o.spurious_alike) for o in eff), "intervals": n_ci, "covered": n_cov,
            "nominal": len(nom), "false_discoveries": sum(len(o.spurious) for o in nom),
            "wall_median_s": walls[len(walls) // 2] if walls else float("nan"),
            "wall_max_s": walls[-1] if walls else float("nan"),
            "duration_max_s": max((o.duration_s for o in outs), default=float("nan"))}


def _pct(a, b) -> str:
    return f"{100 * a / b:.0f} %" if b else "-"


def report(outs: list[Outcome], markdown: bool = False) -> str:
    s = summary(outs)
    pct = _pct
    if markdown:
        rows = [("cases with hidden effects", f"{s['cases']}"),
                ("top-k hits", f"{s['top_k_hits']} / {s['cases']} ({pct(s['top_k_hits'], s['cases'])})"),
                ("spurious effects kept", f"{s['spurious']} ({s['spurious_alike']} of them named alike to a hidden "
                                          "one)"),
                ("95 % intervals holding the truth", f"{s['covered']} / {s['intervals']} "
                                                     f"({pct(s['covered'], s['intervals'])})"),
                ("nominal cases: false discoveries", f"{s['false_discoveries']} in {s['nominal']}"),
                ("diagnoses that failed (counted as misses)", f"{s['failed']}"),
                ("wall time a bag (median, max)", f"{s['wall_median_s']:.0f} s, {s['wall_max_s']:.0f} s (bags up to "
                                                  f"{s['duration_max_s']:.0f} s long)")]
        return "\n".join(["| | |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows])
    lines = [" id kind       top  sp   cov wall_s bag_s  truth  ->  kept"] + [_line(o) for o in outs]
    for o in outs:
        for m in o.misses:
            lines.append(f"    case {o.id}: {m['effect']}.{m['param']} truth {m['truth']:.4g}, fit {m['fit']:.4g} "
                         f"[{m['ci'][0]:.4g}, {m['ci'][1]:.4g}]")
    lines.append(f"top-k hits {s['top_k_hits']}/{s['cases']} ({pct(s['top_k_hits'], s['cases'])}); spurious kept "
                 f"{s['spurious']} ({s['spurious_alike']} named alike to a hidden one); intervals holding the truth "
                 f"{s['covered']}/{s['intervals']} ({pct(s['covered'], s['intervals'])}); nominal: "
                 f"{s['false_discoveries']} false discoveries in {s['nominal']}; {s['failed']} diagnoses failed; "
                 f"wall a bag median "
                 f"{s['wall_median_s']:.1f} s, max {s['wall_max_s']:.1f} s")
    return "\n".join(lines)


def _select(cases: list[Case], spec: str | None) -> list[Case]:
    if not spec:
        return cases
    if "," in spec:
        return [c for part in spec.split(",") for c in _select(cases, part)]
    if ":" not in spec:
        return [c for c in cases if c.id == int(spec)]
    a, b = spec.split(":", 1)
    lo, hi = int(a or 0), int(b) if b else max(c.id for c in cases) + 1
    return [c for c in cases if lo <= c.id < hi]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", help="ids A:B (B excluded), one id, or a comma list of either; default: all")
    ap.add_argument("--out", default=str(ROOT / "out" / "coverage"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep-bags", action="store_true")
    ap.add_argument("--report", action="store_true", help="print the table of OUT/results.jsonl, run nothing")
    ap.add_argument("--markdown", action="store_true", help="with --report: the summary as a Markdown table")
    ap.add_argument("--make-cases", action="store_true", help=f"write {CASES.relative_to(ROOT)} from --seed")
    ap.add_argument("--seed", type=int, default=2025)
    ap.add_argument("--n", type=int, default=40)
    a = ap.parse_args(argv)
    if a.make_cases:
        cases = make_cases(a.seed, a.n)
        CASES.write_text(json.dumps({"generator": f"python bench/coverage.py --make-cases --seed {a.seed} --n {a.n}",
                                     "cases": [asdict(c) for c in cases]}, indent=1) + "\n")
        print(f"{CASES}: {len(cases)} cases")
        return 0
    out = Path(a.out)
    results = out / "results.jsonl"
    chosen = _select(load_cases(), a.cases)
    if not a.report:
        out.mkdir(parents=True, exist_ok=True)
        done = done_ids(results)
        for case in chosen:
            if case.id in done:
                continue
            o = run_case(case, out, a.workers, a.keep_bags)
            with open(results, "a") as fh:
                fh.write(json.dumps(asdict(o)) + "\n")
            print(_line(o), flush=True)
    ids = {c.id for c in chosen}
    outs = [Outcome(**json.loads(ln)) for ln in (results.read_text().splitlines() if results.exists() else [])
            if ln.strip() and json.loads(ln)["id"] in ids]
    print(report(sorted(outs, key=lambda o: o.id), a.markdown))
    return 0


if __name__ == "__main__":
    sys.exit(main())
