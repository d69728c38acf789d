"""The next run to drive when two effects explain the bags equally well.

Both fitted explanations are driven through every candidate manoeuvre of the field generator
(:data:`CANDIDATE_RUNS`, noise-free): the run is recorded as the robot would be with explanation A, then
validated twice, with the model plus A and with the model plus B.  The difference of the two residuals is
what B predicts that A does not, on the same inputs (the model's own replay error against the generator,
which both share, cancels); on the blocks the diagnosis judges the two on
(:func:`polibot_sim.diagnosis.stepwise.effect_blocks`), in its units (the noise scales), it says how far
apart the two would look on that run.  The run where they differ most is recommended.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from ..bags import read_field_bag
from ..tools.fieldgen import RUNS, generate
from ..validation.validate import validate_data
from . import stepwise as S
from .search import with_measurement

# candidate manoeuvres (polibot_sim.tools.fieldgen.RUNS) and the terrain the model is told each is on
CANDIDATE_RUNS = {"diag_loop": None, "shuttle": None, "slip_ramp": "slope", "pivot_speeds": None}


def _gen(args):
    run, out, effects = args
    return generate(RUNS[run], Path(out), effects=effects, noise=False, seed=0)


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(r * r))) if len(r) else 0.0


def _split(search, names, theta) -> dict:
    effs = search.effects_at(names, theta)
    return {e.name: e for e in effs}


def recommend(search, st) -> dict:
    """The run that best separates the last confounded pair of the search's state *st* (a
    :class:`.records.StepState`; see the module doc)."""
    pairs = [c for c in st.confounded if c.kept in st.kept and c.rival not in st.kept]
    if not pairs:  # each pair named has its kept one out of the model now, or both in it: nothing to separate
        return None
    a_name, b_name, cand_b = pairs[-1]
    a = _split(search, st.kept[:st.kept.index(a_name) + 1],
               st.theta[:sum(len(search.cat[n].params) for n in st.kept[:st.kept.index(a_name) + 1])])
    a = a[a_name]
    # the rival's values: the last of its refit's parameters (it was fitted after the effects kept then)
    b = _split(search, [b_name], np.asarray(cand_b.fit.theta)[-len(search.cat[b_name].params):])[b_name]
    # the blocks the diagnosis judges the two on (a physical effect: every signal of the motion)
    judged = {blk for n in (a_name, b_name) for blk in S.effect_blocks(search.cat[n])}
    with tempfile.TemporaryDirectory(prefix="polibot_next_run_") as tmp:
        jobs = [(run, str(Path(tmp) / run), [a]) for run in CANDIDATE_RUNS]
        paths = list(search.ex.map(_gen, jobs)) if search.ex is not None else [_gen(j) for j in jobs]
        fds = [read_field_bag(p) for p in paths]
        sims = search._map([("sim", (fd, search.cfg, search.base + [e], CANDIDATE_RUNS[run], run))
                            for fd, run in zip(fds, CANDIDATE_RUNS) for e in (a, b)])
        rows = []
        for i, (fd, run) in enumerate(zip(fds, CANDIDATE_RUNS)):
            blk = [S.blocks_of(validate_data(fd, search.cfg, search.base + [e], name=run, terrain=CANDIDATE_RUNS[run],
                                             sim=with_measurement(tr, search.base + [e])), search.sig)
                   for e, tr in zip((a, b), sims[2 * i:2 * i + 2])]  # a pool job's run is as simulated
            keys = tuple(k for k in blk[0] if k in judged and k in blk[1] and len(blk[0][k]) == len(blk[1][k]))
            ra, rb = S.vec([blk[0]], keys), S.vec([blk[1]], keys)
            rows.append({"run": run, "separation_sigma": _rms(rb - ra), "floor_sigma": _rms(ra),
                         "duration_s": float(fd.joints.t[-1] - fd.joints.t[0])})
    best = max(rows, key=lambda x: (x["separation_sigma"], -x["duration_s"]))
    base = [x for x in rows if x["run"] in (c.name for c in search.cases)]
    return {"effects": [a_name, b_name], "explanations": [a.as_dict(), b.as_dict()], "run": best["run"],
            "candidates": rows,
            "text": f"{a_name} and {b_name} explain these bags equally well; drive '{best['run']}' next "
                    f"(python -m polibot_sim.tools.fieldgen OUT --run {best['run']} shows it): there the two "
                    f"explanations differ by {best['separation_sigma']:.1f} noise sigmas per sample"
                    + (f", against {base[0]['separation_sigma']:.1f} on '{base[0]['run']}'" if base else "")}
