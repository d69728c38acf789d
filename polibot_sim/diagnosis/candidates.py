"""A step's candidates: each effect's predicted gain beyond the kept ones against the null copies', the refits
of the best (and of its look-alike runner-up), their stop rules, and which refit the step keeps."""
from __future__ import annotations

import numpy as np
from scipy import stats

from .costs import all_blocks, required_by, residual_ratio, union_blocks
from .records import Candidate, ModelFit
from .settings import FALLBACKS, LINEARITY, RUNNER_UP, RUNNER_UP_EVALS
from .stepwise import bounded_gain, gain, p_value, vec, wald


def _candidates(search, skip, cur_blocks, kept) -> list[Candidate]:
    """Every effect not in *skip*: its predicted gain (linear, beyond the *kept* effects), the null copies'
    gains on the same blocks, and the ratio F of the two; best first."""
    out = []
    for n in search.names:
        if n in skip or not search.cat[n].linear:  # judged by a fit, in _nonlinear_stage
            continue
        blocks = union_blocks(kept + [n], search.cat)
        y = vec(cur_blocks, blocks)
        Xk, Xn = search.X(kept, blocks), search.X([n], blocks)
        d, pred = bounded_gain(Xk, Xn, y, search.cat[n].params)
        nulls = np.array([gain(Xk, Xn, e) for e in search.null_vecs(blocks)])  # unbounded: conservative
        F, p = p_value(d, nulls, Xn.shape[1])
        out.append(Candidate(n, blocks=blocks, pred=d, null=nulls, F=F, p=p, k=Xn.shape[1], c0=0.5 * float(y @ y),
                             pred_params=pred))
    return sorted(out, key=lambda c: -_excess(c, "pred"))


def _excess(c: Candidate, key: str) -> float:
    """The share of the residual on the candidate's blocks that its fit removes beyond what the same fit
    removes on the null copies (its mean): how candidates are ranked and the better of two refits chosen.
    (The ratio F would penalise an effect with two parameters twice for its null, the excess only once.)"""
    g = getattr(c, key)
    if g is None or not c.c0 > 0:
        return float("-inf")
    return (g - (float(np.mean(c.null)) if len(c.null) else 0.0)) / c.c0


def _never_significant(c: Candidate, alpha):
    """stop(lowest) for a candidate's refit: whether a cost of *lowest* would still leave its gain short of
    significant (its F against its null copies at *alpha*), so that refitting further cannot keep it."""
    B, m = len(c.null), float(np.mean(c.null)) if len(c.null) else 0.0
    bound = c.c0 - m * stats.f.isf(alpha, c.k, c.k * B) if B and m > 0 else float("-inf")
    return lambda lowest: lowest >= bound


def _moot(lead: Candidate, rival: Candidate, alpha):
    """moot(lead_cost, lowest): whether the rival's refit can stop, the lead's having ended at lead_cost and
    the rival's cost being unable to fall below *lowest*: it can then be neither significant, nor chosen
    over the lead (:func:`_best`), nor named alike to it (:func:`_alike`)."""
    B = len(lead.null)
    m_b, m_r = (float(np.mean(lead.null)), float(np.mean(rival.null))) if B else (0.0, 0.0)
    never = _never_significant(rival, alpha)

    def moot(lead_cost, lowest):
        if not (B and m_b > 0 and m_r > 0 and rival.c0 > 0 and lead.c0 > 0):
            return False
        if never(lowest):
            return True
        if p_value(lead.c0 - lead_cost, lead.null, lead.k)[1] >= alpha:
            return False  # the lead is not significant: the rival may be the one that is
        chosen = rival.c0 * (1.0 - (lead.c0 - lead_cost - m_b) / lead.c0) - m_r
        alike = (lead_cost + m_b * stats.f.isf(alpha, lead.k, lead.k * B) if lead.c0 == rival.c0
                 else float("-inf"))
        return lowest >= max(chosen, alike)
    return moot


def _refit_top(search, kept, theta, cur_blocks, cands, alpha) -> list[Candidate]:
    """Joint refits of the kept effects with the best candidate, and with the runner-up where it is predicted
    to remove at least RUNNER_UP of what the best removes (a look-alike: fitting, not the prediction, decides).
    A refit stops once it can no longer be significant, and the runner-up's once it cannot matter
    (:func:`_never_significant`, :func:`_moot`)."""
    top = cands[:1] + [c for c in cands[1:] if _excess(c, "pred") >= RUNNER_UP * _excess(cands[0], "pred")][:1]
    jobs = [(kept + [c.effect], np.concatenate([theta, [q.off for q in search.cat[c.effect].params]]),
             cur_blocks, c.blocks, None if i == 0 else RUNNER_UP_EVALS) for i, c in enumerate(top)]
    moot = _moot(top[0], top[1], alpha) if len(top) > 1 else None
    stops = [_never_significant(c, alpha) for c in top]
    if len(top) == 1 and kept and search.workers > len(search.cases):
        search.speculate_jacobian(kept, theta)  # one refit of one bag leaves a worker idle
    for c, (th, vals, blk, cost, n_eval, _J) in zip(top, search.refit_many(jobs, stops=stops, moot=moot)):
        c.obs = c.c0 - cost
        c.F_obs, c.p_obs = p_value(c.obs, c.null, c.k)
        c.fit = ModelFit(th, vals, blk)
        c.J = _J
        c.n_eval = n_eval
    return top


def _alike(best: Candidate, rival: Candidate, alpha) -> bool:
    """Whether the rival's fit is as good as the best's within what the null copies give: the gain it
    falls short by is not significant (its F against the best effect's null)."""
    if best.c0 != rival.c0:  # judged on other residuals: not comparable
        return False
    _F, p = p_value(best.obs - rival.obs, best.null, best.k)
    return p >= alpha


def _best(top: list[Candidate], alpha) -> tuple[Candidate, bool]:
    fitted = [c for c in top if c.fit is not None and c.fit[1] is not None]
    sig = [c for c in fitted if c.p_obs < alpha]
    best = max(sig or fitted, key=lambda c: _excess(c, "obs")) if fitted else top[0]
    return best, bool(sig)


def _weakest(search, kept, theta, J, blocks, alpha):
    """The kept effect whose parameters, given the others, are least resolved from "off", if it is not
    resolved at *alpha*: the Wald statistic of its deviation against the same on the null copies.  An effect
    another kept one requires (the soil's shear, for its sinkage) is not tested: it goes with that one."""
    offs = np.array([q.off for n in kept for q in search.cat[n].params])
    nulls = search.null_vecs(blocks)
    required = required_by(search, kept)  # goes with what requires it, not alone
    worst, k = None, 0
    for n in kept:
        idx = list(range(k, k + len(search.cat[n].params)))
        k += len(idx)
        if n in required:
            continue
        obs, null = wald(J, theta, offs, idx, nulls)
        F, p = p_value(obs, null, len(idx))
        if worst is None or p > worst[1]:
            worst = (n, p, F, idx)
    return worst if worst is not None and worst[1] >= alpha and len(kept) > 1 else None


def _step_record(c: Candidate, alpha) -> dict:
    """A candidate's entry in a step's record (the JSON's "steps")."""
    return {"effect": c.effect, "gain_predicted": c.pred, "gain_fitted": c.obs,
            "null_gain_mean": float(np.mean(c.null)) if len(c.null) else None,
            "null_gains": [float(x) for x in c.null], "F": c.F_judged, "p": c.p_judged, "level": alpha}


def _fit_step(search, st, cands, alpha) -> tuple[list[Candidate], Candidate, bool]:
    """The step's refits: the best candidate by prediction (and its look-alike runner-up), then, while none is
    significant by its fit, the next ones significant by prediction (at most FALLBACKS): (top, best, ok).  None
    is refitted once the model is within the null copies' range and no candidate could be significant at
    LINEARITY times its prediction (:func:`_settled`): then the best is returned unfitted, and not ok."""
    if _settled(search, st, cands, alpha):
        return cands[:1], cands[0], False
    top = _refit_top(search, st.kept, st.theta, st.blocks, cands, alpha)
    best, ok = _best(top, alpha)
    for c in [c for c in cands if c not in top and c.p < alpha][:FALLBACKS]:
        if ok:
            break
        # the prediction is linear: a strongly nonlinear effect can fit better than predicted, or worse
        top += _refit_top(search, st.kept, st.theta, st.blocks, [c], alpha)
        best, ok = _best(top, alpha)
    return top, best, ok


def _settled(search, st, cands, alpha) -> bool:
    """Whether the search can end without a refit: the model's cost on every block is within the null copies'
    (at most the largest copy's: what the nominal model leaves against bags of itself), and no candidate's
    gain, at LINEARITY times its linear prediction (the factor within which a prediction is trusted,
    :func:`_disagrees`), would be significant against its null copies at *alpha*.  A nonlinear effect whose
    prediction misjudges it by more leaves a residual beyond the copies' (a slip of k 0.3 on a 4 deg grade:
    issue 25), where the top candidates are refitted as before."""
    if residual_ratio(search, st, all_blocks(search)) > 1.0:
        return False
    return all(_never_significant(c, alpha)(c.c0 - LINEARITY * max(c.pred or 0.0, 0.0)) for c in cands)


def _disagrees(c: Candidate) -> bool:
    """Whether a candidate's fitted gain is off its linear prediction by more than the factor LINEARITY."""
    pred, obs = c.pred, c.obs
    if obs is None or not np.isfinite(obs) or obs <= 0:
        return False
    return not (pred > 0 and 1.0 / LINEARITY <= obs / pred <= LINEARITY)
