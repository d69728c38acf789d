"""Are the diagnosis' intervals as wide as its estimates spread?  One coverage case, many noise seeds.

For a case of ``bench/coverage_cases.json`` the bag is made again with N noise seeds (the same hidden truth and
manoeuvre).  On each, the joint estimate of the true effects is linearised at the truth (finite-difference
columns on the blocks the diagnosis judges them on, ``-(J^T J)^-1 J^T r``): the RMS of those estimates over the
seeds is the estimator's real sampling error.  On the first seed's bag it is set beside the standard error the
diagnosis' intervals take (``stepwise.intervals``: the same estimator applied to the residual copies), from
copies of the nominal model (as behind the tests: the initial heading's offset drawn) and from copies of the
model at the truth (as behind the intervals, ``Search.null_vecs_at``: that offset stratified).

    PYTHONPATH=. python bench/interval_spread.py --case 21 --seeds 12
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from coverage import _bag, load_cases  # noqa: E402

from polibot_sim.config import load_config  # noqa: E402
from polibot_sim.diagnosis import null as N  # noqa: E402
from polibot_sim.diagnosis import stepwise as S  # noqa: E402
from polibot_sim.diagnosis.costs import union_blocks  # noqa: E402
from polibot_sim.diagnosis.search import _aligned, with_measurement  # noqa: E402
from polibot_sim.diagnosis.settings import SIG  # noqa: E402
from polibot_sim.effects import catalog, make_effect, simulated_effects  # noqa: E402
from polibot_sim.validation.replay_sim import simulate_bag  # noqa: E402
from polibot_sim.validation.validate import validate_data  # noqa: E402


class Bag:
    """One bag of the case and the model's residual blocks on it, its runs kept by their physics."""

    def __init__(self, fd, cfg, name):
        self.fd, self.cfg, self.name, self.runs = fd, cfg, name, {}

    def blocks(self, vals: dict) -> tuple[dict, object]:
        effs = [make_effect(n, **p) for n, p in vals.items()]
        phys = simulated_effects(effs, "flat")
        key = json.dumps([(e.name, e.values) for e in phys], default=float)
        if key not in self.runs:
            self.runs[key] = simulate_bag(self.fd, self.cfg, phys, readings=False, name=self.name)
        tr = with_measurement(self.runs[key], effs)
        return S.blocks_of(validate_data(self.fd, self.cfg, effs, name=self.name, sim=tr), SIG), tr

    def copies(self, vals: dict, ref: dict, names, stratified: bool) -> list[np.ndarray]:
        """The residual copies of the model *vals* (six, as the diagnosis makes them; *stratified*: the initial
        heading's offset as behind the intervals), on the blocks *names*."""
        effs = [make_effect(n, **p) for n, p in vals.items()]
        _, tr = self.blocks(vals)
        out = []
        for b in range(6):
            cp = N.null_copy((self.fd, self.cfg, effs, None, self.name, b, 0, stratified))
            bc = _aligned(S.blocks_of(validate_data(cp, self.cfg, effs, name=self.name, sim=tr), SIG), ref)
            out.append(np.concatenate([bc[k] for k in names]))
        return out


def estimate(bag: Bag, truth: dict, params, names) -> tuple[np.ndarray, np.ndarray, dict]:
    """The linearised joint estimate's error at the truth, its columns and the truth's blocks."""
    b0, _ = bag.blocks(truth)
    cols = []
    for eff, p, h in params:
        v = json.loads(json.dumps(truth))
        v[eff][p] += h
        bh = _aligned(bag.blocks(v)[0], b0)
        cols.append(np.concatenate([(bh[k] - b0[k]) / h for k in names]))
    J = np.stack(cols, axis=1)
    r = np.concatenate([b0[k] for k in names])
    return np.linalg.lstsq(J, -r, rcond=None)[0], J, b0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", type=int, default=21)
    ap.add_argument("--seeds", type=int, default=12)
    a = ap.parse_args(argv)
    case = {c.id: c for c in load_cases()}[a.case]
    if not case.effects:
        print(f"case {a.case} hides no effect; expected a case with hidden effects")
        return 2
    cfg, cat = load_config(), catalog()
    name = f"case_{case.id:02d}"  # the bag's name, as coverage._bag writes it
    params = [(n, p.name, 0.02 * (p.hi - p.lo)) for n in case.effects for p in cat[n].params]
    labels = [f"{n}.{p}" for n, p, _ in params]
    est, names = [], None
    for s in range(a.seeds):
        fd = _bag(dataclasses.replace(case, seed=case.seed + 100 * s), Path("/tmp") / f"interval_spread_{case.id}_{s}")
        bag = Bag(fd, cfg, name)
        if names is None:
            nominal, _ = bag.blocks({})
            names = [k for k in union_blocks(list(case.effects), cat) if k in nominal]
        e, J, _b0 = estimate(bag, case.effects, params, names)
        est.append(e)
        print(f"seed {s}: estimate minus truth {dict(zip(labels, np.round(e, 5).tolist()))}", flush=True)
        if s == 0:
            z = np.zeros(J.shape[1])
            se_nom = S.intervals(J, z, bag.copies({}, nominal, names, False))[2]
            se_fit = S.intervals(J, z, bag.copies(case.effects, nominal, names, True))[2]
    spread = np.sqrt(np.mean(np.square(est), axis=0))
    print(f"case {case.id} {case.effects}; blocks {names}")
    for i, lab in enumerate(labels):
        print(f"{lab}: spread over {a.seeds} seeds {spread[i]:.4g}; SE from the nominal copies (the tests') "
              f"{se_nom[i]:.4g}, from the copies at the truth (the intervals') {se_fit[i]:.4g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
