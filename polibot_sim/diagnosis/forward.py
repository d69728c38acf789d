"""The stepwise search itself: the nonlinear effects' stage, the forward steps with a backward check after each
addition, the final backward elimination and the joint fits of look-alikes (module doc of
:mod:`polibot_sim.diagnosis.stepwise`).  Its state is a :class:`.records.StepState`."""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy import optimize, stats

from .candidates import _alike, _best, _candidates, _disagrees, _fit_step, _refit_top, _step_record, _weakest
from .costs import all_blocks, half_cost, param_index, required_by, residual_ratio, union_blocks
from .records import (Addition, BackwardTest, Candidate, Confounded, Dropped, JointFit, ModelFit, SignatureTest,
                      StepState)
from .settings import BACKWARD_EVALS, FALLBACKS, LINEARITY, UNEXPLAINED
from .stepwise import bonferroni, gain, intervals, p_value, predicted_gain, signature_blocks, signature_rows, vec


def stepwise(search, max_effects: int) -> StepState:
    """Forward selection against the null, with a backward check after each addition (see
    :mod:`polibot_sim.diagnosis.stepwise`)."""
    st = StepState(kept=[], theta=np.zeros(0), vals=search.base_vals, blocks=search.base_blocks)
    excluded = st.excluded
    columns_off = dict(search.columns)  # the candidates' columns at the nominal model (the alternative's start)
    _nonlinear_stage(search, st, max_effects)
    _forward(search, st, excluded, max_effects)
    if _converge(search, st)[0] and len(st.kept) < max_effects:
        # the converged fit leaves another residual: a candidate may now be significant
        cands = _candidates(search, st.kept + sorted(excluded), st.blocks, kept=st.kept)
        if any(c.p < bonferroni(len(cands)) for c in cands):
            _forward(search, st, excluded, max_effects)
            _converge(search, st)
    _linear_alternative(search, st, columns_off, max_effects)
    _backward(search, st, excluded)
    _alike_joint(search, st, excluded)
    st.last_candidates = _candidates(search, st.kept, st.blocks, kept=st.kept)
    return st


def _drop(search, st: StepState, weak) -> None:
    """Take *weak* out of the model and refit the rest."""
    n, p, F, _idx = weak
    st.theta, st.vals, st.blocks = _refit_without(search, st, n)
    st.kept = [x for x in st.kept if x != n]
    st.history = [h for h in st.history if h.effect != n]
    st.dropped.append(Dropped(n, F, p, (
        f"dropped: with {', '.join(st.kept)} in the model its parameter is not resolved from off "
        f"(Wald F = {F:.3g} against the null copies, p = {p:.2g})")))


def _refit_without(search, st: StepState, n: str) -> ModelFit:
    """The kept effects but *n* refitted from their values in the model."""
    idx = param_index(search, st.kept)[n]
    rest = [i for i in range(len(st.theta)) if i not in idx]
    names = [x for x in st.kept if x != n]
    th, vals, blk, _cost, _n, _J = search.refit(names, np.asarray(st.theta, float)[rest], None,
                                                union_blocks(names, search.cat))
    return ModelFit(th, vals, blk)


def _backward_tests(search, st: StepState, J) -> list[BackwardTest]:
    """Each kept effect against the model with all the others refitted without it (from the joint fit, its
    fresh columns *J* as the first Jacobian): the cost the others leave beyond the joint fit's, against the
    first-order gain the effect's columns make beyond the others' on each null copy, F(k, k B) at ALPHA over
    the kept effects.  A refit stops once it can no longer bring the effect's gain below significance (so a
    real effect costs one evaluation), and none is made where the first order already says so with room to
    spare (:func:`_first_order`).  An effect another kept one requires is not tested (it goes with it)."""
    kept, theta = st.kept, np.asarray(st.theta, float)
    blocks = union_blocks(kept, search.cat)
    c_with = half_cost(st.blocks, blocks)
    idx_of, nulls_v = param_index(search, kept), search.null_vecs(blocks)
    alpha = bonferroni(len(kept))
    required = required_by(search, kept)
    first = _first_order(search, st, vec(st.blocks, blocks), J, c_with)
    tests, jobs, stops, meta = [], [], [], []
    for n in kept:
        if n in required:
            continue
        idx = idx_of[n]
        rest = [i for i in range(len(theta)) if i not in idx]
        nulls = np.array([gain(J[:, rest], J[:, idx], e) for e in nulls_v])
        m, B = (float(np.mean(nulls)) if len(nulls) else 0.0), len(nulls)
        need = c_with + m * stats.f.isf(alpha, len(idx), len(idx) * B) if B and m > 0 else float("inf")
        others = [x for x in kept if x != n]
        low = first(n, idx, rest, need)
        if low is not None:
            F, p = p_value(low, nulls, len(idx))
            tests.append(BackwardTest(n, float(low), float(np.mean(nulls)), F, p, alpha, others, None))
            continue
        jobs.append((others, theta[rest], None, blocks, BACKWARD_EVALS, J[:, rest]))
        stops.append(lambda lowest, need=need: lowest >= need)
        meta.append((n, idx, nulls, others))
    for (n, idx, nulls, others), (th, vals, blk, cost, _n, _J) in zip(meta, search.refit_many(jobs, stops=stops)):
        F, p = p_value(cost - c_with, nulls, len(idx))
        tests.append(BackwardTest(n, float(cost - c_with), float(np.mean(nulls)), F, p, alpha, others,
                                  ModelFit(th, vals, blk)))
    return sorted(tests, key=lambda t: kept.index(t.effect))


def _first_order(search, st: StepState, r_with, J, c_with):
    """stays(n, idx, rest, need): the backward test of *n* without a simulation, where the first order decides it
    with room to spare: the lowest cost the others could leave beyond the joint fit's without *n*, its share
    predicted from the fresh columns *J* at the joint fit (r + J (off - theta) on its parameters) and trusted to
    within the factor LINEARITY, less twice the others' bounded linear gain from there (the refit's own stop
    rule: a margin for their nonlinearity).  Only for a model of near-linear effects whose fit agreed with its
    prediction when it entered (:func:`.candidates._disagrees`); None where that bound is not above *need* (the
    refit decides)."""
    theta = np.asarray(st.theta, float)
    offs = np.array([q.off for x in st.kept for q in search.cat[x].params])
    lo, hi = search._bounds(st.kept)
    linear = all(search.cat[x].linear for x in st.kept)

    def stays(n, idx, rest, need) -> float | None:
        h = next((a for a in st.history if a.effect == n), None)
        if not linear or h is None or h.cand.obs is None or not h.cand.pred or _disagrees(h.cand):
            return None
        r0 = r_with + J[:, idx] @ (offs[idx] - theta[idx])
        share = 0.5 * float(r0 @ r0) - c_with
        step = optimize.lsq_linear(J[:, rest], -r0, bounds=(lo[rest] - theta[rest], hi[rest] - theta[rest])).x
        low = share / LINEARITY - 2.0 * predicted_gain(J[:, rest], r0, step)
        return float(low) if c_with + low > need else None
    return stays


def _backward(search, st: StepState, excluded: set) -> None:
    """Backward elimination once the forward search ends: every kept effect is tested against the model with
    ALL the others refitted (:func:`_backward_tests`, the same null copies), not only at the step it entered;
    the least significant one that fails is dropped, the rest refitted, and the test made again.  Once all pass,
    each kept effect with a physical signature must show there (:func:`_signature_tests`), or the one that
    shows least is dropped as a stand-in and the tests made again.  The tests of the effects that stay are kept
    for the report (why each stayed)."""
    st.stays, st.signatures = {}, {}
    while len(st.kept) > 1 or (st.kept and signature_blocks(search.cat[st.kept[0]])):
        tests = _backward_tests(search, st, _converge(search, st)[1]) if len(st.kept) > 1 else []
        st.stays = {t.effect: t for t in tests}
        out = [t for t in tests if not t.p < t.level]
        if out:
            t = max(out, key=lambda t: t.p)
            _take_out(st, t.effect, t.others, t.fit, excluded, (
                f"dropped in the final backward elimination: with {', '.join(t.others)} refitted without it the "
                f"model leaves {t.delta:.3g} more of the cost, the nominal model's own copies {t.null_mean:.3g} on "
                f"average (F = {t.F:.3g}, p = {t.p:.2g}, level {t.level:.2g})"), t.F, t.p)
            continue
        sigs = _signature_tests(search, st)
        st.signatures = {t.effect: t for t in sigs}
        if not any(_drop_unsigned(search, st, t, excluded)
                   for t in sorted([t for t in sigs if not t.shows], key=lambda t: -t.p)):
            return
    st.stays = {}


def _signature_tests(search, st: StepState) -> list[SignatureTest]:
    """Each kept effect with a physical signature (``Effect.must_show_on``: a CoG shift must pitch the hull at
    rest) against the residual on those blocks alone: what the model without it would leave there, to first
    order from the joint fit (r + J (off - theta) on its parameters), projected on its columns there beyond
    the other kept effects' columns, against the same projection of each null copy's blocks; F(k, k B) at
    ALPHA over the kept effects.  The columns on the signature's blocks are made of the joint fit's own
    finite-difference evaluations (no simulation once it has converged).  A bag without those blocks (no
    orientation) tests nothing."""
    kept, theta = st.kept, np.asarray(st.theta, float)
    idx_of, alpha, out = param_index(search, kept), bonferroni(len(kept)), []
    for n in kept:
        sb = signature_blocks(search.cat[n])
        if not sb or not len(vec(search.base_blocks, sb)):
            continue
        Js, (vals, blk) = search.jacobian_at(kept, theta, sb)
        rows = signature_rows(search.cat[n], vals, blk, sb)
        if not rows.any():
            continue
        Js = Js[rows]
        idx = idx_of[n]
        rest = [i for i in range(len(theta)) if i not in idx]
        off = np.array([q.off for q in search.cat[n].params])
        r0 = vec(blk, sb)[rows] + Js[:, idx] @ (off - theta[idx])
        obs = gain(Js[:, rest], Js[:, idx], r0)
        nulls = np.array([gain(Js[:, rest], Js[:, idx], e[rows]) for e in search.null_vecs(sb)])
        F, p = p_value(obs, nulls, len(idx))
        null_mean = float(np.mean(nulls)) if len(nulls) else float("nan")
        out.append(SignatureTest(n, tuple(search.cat[n].must_show_on), float(obs), null_mean, F, p, alpha))
    return out


def _drop_unsigned(search, st: StepState, t: SignatureTest, excluded: set) -> bool:
    """Take out the kept effect whose signature is absent (*t*), the others refitted without it, if they still
    explain the bags (at most UNEXPLAINED times the copies' largest cost; whether it was taken out).  Where they
    do not, the effect stands in for something the catalog does not express, and taking it out would only hand
    the residual to the split tests (a grade of 6.3 deg with a radius asymmetry on arcs, a CoG shift beside
    them with no pitch of its own: without it the model left more than the copies, and the grade went as a
    stand-in too); it stays, and the report says so (*t.needed*)."""
    others = [x for x in st.kept if x != t.effect]
    fit = _refit_without(search, st, t.effect) if others else ModelFit(np.zeros(0), search.base_vals,
                                                                           search.base_blocks)
    t.without = residual_ratio(search, fit, all_blocks(search))
    if t.without > UNEXPLAINED:
        return False
    alike = next((c for c in st.confounded if c.kept == t.effect and c.rival not in st.kept
                  and c.rival not in excluded and set(search.cat[c.rival].requires) <= set(others)), None)
    _take_out(st, t.effect, others, fit, excluded, (
        f"dropped as a stand-in: its physical signature is absent: it must show in the {t.words} residual, and "
        f"there its columns remove {t.gain:.3g} of what the model without it leaves, the nominal model's own "
        f"copies {t.null_mean:.3g} on average (F = {t.F:.3g}, p = {t.p:.2g}, level {t.level:.2g}): it improved the "
        "fit elsewhere only" + (f"; {alike.rival}, named alike with it, takes its place" if alike else "")), t.F, t.p)
    if alike is not None:
        _in_place_of(search, st, alike)
    return True


def _in_place_of(search, st: StepState, c: Confounded) -> None:
    """The look-alike *c.rival* of an effect just dropped for its absent signature into the model, from its own
    fit at the step the two were named alike, the kept effects refitted with it; the backward elimination then
    judges it as it judges the rest."""
    names = st.kept + [c.rival]
    th_r = _own_fit(search, c.rival, c.candidate)
    th_r = search.start_of(c.rival) if th_r is None else th_r
    th, vals, blk, *_ = search.refit(names, np.concatenate([np.asarray(st.theta, float), th_r]), None,
                                     union_blocks(names, search.cat))
    st.history.append(Addition(c.rival, st.vals, c.candidate, [], st.blocks))
    st.kept, st.theta, st.vals, st.blocks = names, th, vals, blk


def _take_out(st: StepState, n: str, others, fit, excluded: set, reason: str, F: float, p: float) -> None:
    """The kept effect *n* out of the model, the others at *fit*, and why."""
    excluded.add(n)
    st.kept, (st.theta, st.vals, st.blocks) = list(others), fit
    st.history = [h for h in st.history if h.effect != n]
    st.signatures.pop(n, None)
    # a look-alike pair stays named while one of it is kept (the data do not tell them apart)
    st.confounded = [c for c in st.confounded if n not in (c.kept, c.rival) or
                     (c.rival if n == c.kept else c.kept) in st.kept]
    st.dropped.append(Dropped(n, F, p, reason))


def _alike_joint(search, st: StepState, excluded: set) -> None:
    """Honest intervals for look-alikes: each kept effect named alike with a candidate is fitted jointly with
    it.  The joint fit's marginal intervals (its fresh columns against the null copies) are kept for both; the
    candidate then enters the model if it beats the kept model against the null (its gain beyond the others'
    columns on the copies), and the backward elimination decides whether both stay (together they beat each
    alone) or which one goes.  The one that stays alone reports the joint marginal interval, which allows for
    the other (an interval conditional on the other being absent is too narrow)."""
    for best, rival, _c in list(st.confounded):
        if best not in st.kept or rival in st.kept or best in st.joint:
            continue
        kept = list(st.kept)
        names = kept + [rival]
        blocks = union_blocks(names, search.cat)
        c0 = half_cost(st.blocks, blocks)
        th, cost, n_eval, start = _joint_fit(search, st, best, rival, _c, names, blocks)
        J, (vals, blk) = search.jacobian_at(names, th, blocks)
        lo, hi, _se = intervals(J, th, search.null_vecs_at(names, th, blocks))
        idx_of = param_index(search, names)
        for n, other in ((best, rival), (rival, best)):
            st.joint[n] = JointFit(other, {q.name: float(th[i]) for i, q in zip(idx_of[n], search.cat[n].params)},
                                   {q.name: [float(lo[i]), float(hi[i])] for i, q in
                                    zip(idx_of[n], search.cat[n].params)}, start=start)
        k0 = len(st.theta)
        nulls = np.array([gain(J[:, :k0], J[:, k0:], e) for e in search.null_vecs(blocks)])
        F, p = p_value(c0 - cost, nulls, len(search.cat[rival].params))
        alpha = bonferroni(len(names))
        st.joint[best].test = {"gain": float(c0 - cost), "null_mean": float(np.mean(nulls)), "F": F, "p": p,
                               "level": alpha}
        if not p < alpha:
            continue
        cand = Candidate(rival, null=nulls, obs=float(c0 - cost), F_obs=F, p_obs=p, c0=c0,
                         fit=ModelFit(th, vals, blk), n_eval=n_eval)
        st.history.append(Addition(rival, st.vals, cand, [best], st.blocks))
        st.kept, st.theta, st.vals, st.blocks = names, th, vals, blk
        _backward(search, st, excluded)
        # told apart: with the rival in, the backward elimination kept both, or dropped one (the pair), or dropped
        # another kept effect the rival was named alike with (it took that one's place): no run to recommend
        st.confounded = [c for c in st.confounded if c.kept in st.kept and c.rival not in st.kept]


def _joint_fit(search, st: StepState, best, rival, cand: Candidate, names, blocks):
    """The joint fit of the kept effects with the look-alike *rival* of *best*, from both sides of the valley the
    two share: the kept fit with the rival at off, and the rival at its own fit (*cand*, the step that named
    them alike) with *best* at off, the other kept effects as they are; each refitted from fresh columns at its
    start (the nominal model's misjudge the rival where the kept effect changes what it does: on a figure
    eight with skid resistance at mu_t 0.19 every step the CoG shift's columns at off asked for raised the
    cost, and the fit from the kept side alone never left it), the two at once; the one that leaves less is
    the joint fit.  Returns (theta, cost, evaluations, which start)."""
    idx = param_index(search, names)
    a = np.concatenate([st.theta, [q.off for q in search.cat[rival].params]])
    starts = [("the kept fit, " + rival + " at off", a)]
    own = _own_fit(search, rival, cand)
    if own is not None:
        b = a.copy()
        b[idx[best]] = [q.off for q in search.cat[best].params]
        b[idx[rival]] = own
        if not np.array_equal(a, b):
            starts.append((f"{rival}'s own fit, {best} at off", b))

    def fit(start):
        J0, at = search.jacobian_at(names, start[1], blocks)
        th, _v, _b, cost, n_eval, _J = search.refit(names, start[1], at[1], blocks, J0=J0)
        return th, cost, n_eval, start[0]
    with ThreadPoolExecutor(max_workers=len(starts)) as tp:
        fits = list(tp.map(fit, starts))
    return min(fits, key=lambda f: f[1])


def _own_fit(search, rival: str, cand: Candidate) -> np.ndarray | None:
    """The look-alike *rival*'s parameters in its own refit (*cand*, the step that named it; None without one)."""
    if cand.fit is None or cand.fit[0] is None:
        return None
    return np.asarray(cand.fit[0], float)[-len(search.cat[rival].params):]


def _nonlinear_order(search) -> list[str]:
    """The effects whose "off" is another law (``Effect.linear`` False, the soil's), those they require first."""
    names = [n for n in search.names if not search.cat[n].linear]
    return sorted(names, key=lambda n: len(search.cat[n].requires))


def _screen_record(n, c0, cost, why) -> dict:
    nan = float("nan")
    return {"effect": n, "gain_predicted": nan, "gain_fitted": c0 - cost, "null_gain_mean": nan, "null_gains": [],
            "F": nan, "p": nan, "level": nan, "screen": why}


def _fit_nonlinear(search, st: StepState, n, blocks, th0, c0) -> Candidate:
    """The candidate record of the nonlinear effect *n* fitted with the kept effects from *th0*: Gauss-Newton
    from finite-difference columns at the start, its gain against the null copies projected on fresh columns
    at the fit (which become the effect's columns, :meth:`Search.set_columns`)."""
    names = st.kept + [n]
    search.set_columns(names, th0, only=n)  # the kept effects' columns stand as they are
    th, _v, _b, _cost, n_eval, _J = search.refit(names, th0, None, blocks)
    search.set_columns(names, th, only=n)
    J = search.X(names, blocks)
    vals, blk = search.evaluation(names, th)
    k0 = len(st.theta)
    Xk, Xn = J[:, :k0], J[:, k0:]
    nulls = np.array([gain(Xk, Xn, e) for e in search.null_vecs(blocks)])
    cost = 0.5 * float(np.sum(vec(blk, blocks) ** 2))
    F, p = p_value(c0 - cost, nulls, Xn.shape[1])
    return Candidate(n, blocks=blocks, pred=c0 - cost, null=nulls, F=F, p=p, k=Xn.shape[1], c0=c0, obs=c0 - cost,
                     F_obs=F, p_obs=p, fit=ModelFit(th, vals, blk), J=J, n_eval=n_eval,
                     pred_params={q.name: float(th[k0 + i]) for i, q in enumerate(search.cat[n].params)})


def _nonlinear_stage(search, st: StepState, max_effects: int) -> None:
    """The effects whose residual is not near-linear from "off" (the soil: off is firm ground, another law)
    enter first or not at all, judged by a fit, never by sensitivity columns at off:

    * **Screen**: one evaluation at the parameters' ``start`` (a loam for the soil).  If the bag is no closer
      to it than to the model without it, the effect is not fitted (on firm ground every soil of the table
      turns the robot slower than the rubber's friction does).  An effect that requires others (the soil's
      sinkage requires its shear) is not screened: once they are kept it is fitted.
    * **Fit** from the start (Gauss-Newton), then its gain against the null: the null copies projected on the
      fit's own finite-difference columns (the first-order gain a fit of it makes on data it is absent from,
      as for every effect), F(k, k B) at ``ALPHA`` over the stage's effects (Bonferroni).
    * A kept one takes its columns at the fit (:meth:`Search.set_columns`), so the linear search that follows
      projects it out as it does every kept effect."""
    order = [n for n in _nonlinear_order(search) if len(st.kept) < max_effects]
    if not order:
        return
    alpha = bonferroni(len(order))
    records = []
    for n in order:
        cls = search.cat[n]
        missing = [r for r in cls.requires if r not in st.kept]
        if missing:
            st.dropped.append(Dropped(n, float("nan"), float("nan"),
                                      f"not fitted: it needs {', '.join(missing)} in the model first"))
            continue
        names = st.kept + [n]
        blocks = union_blocks(names, search.cat)
        y = vec(st.blocks, blocks)
        c0 = 0.5 * float(y @ y)
        th0 = np.concatenate([st.theta, [q.off if q.start is None else q.start for q in cls.params]])
        # the screen: only for an effect that needs none before it (one that does is fitted once those are in)
        start_cost = search.cost_of(names, th0, blocks) if not cls.requires else float("-inf")
        if not start_cost < c0:
            why = (f"not fitted: at its start ({', '.join(f'{q.name} {q.start:g} {q.unit}' for q in cls.params)}) "
                   f"it leaves {start_cost:.4g} of the cost, more than the model without it ({c0:.4g})")
            records.append(_screen_record(n, c0, start_cost, why))
            st.dropped.append(Dropped(n, float("nan"), float("nan"), why))
            continue
        c = _fit_nonlinear(search, st, n, blocks, th0, c0)
        records.append(_step_record(c, alpha))
        if not c.p < alpha:
            st.dropped.append(Dropped(n, c.F, c.p, (
                f"not kept: fitted from its start it removes {c.obs:.3g} of the cost, the nominal model's own "
                f"copies {float(np.mean(c.null)):.3g} on average (F = {c.F:.3g}, p = {c.p:.2g}, "
                f"level {alpha:.2g})")))
            continue
        st.history.append(Addition(n, st.vals, c, [], st.blocks))
        st.kept = names
        st.theta, (_th, st.vals, st.blocks) = c.fit[0], c.fit
    st.steps.append({"step": len(st.steps) + 1, "stage": "nonlinear", "candidates": records,
                     "chosen": ", ".join(n for n in order if n in st.kept) or None})


def _linear_alternative(search, st: StepState, columns_off: dict, max_effects: int) -> None:
    """The model without its nonlinear effects, searched again with the linear ones alone (a swap test).

    The nonlinear stage runs first, before any near-linear effect has taken up what it can; on firm ground a
    soil then stands in for what a linear effect does better (a grade slows the robot up the hill as a soil
    does everywhere), and the backward elimination cannot see it: without the soil, the model the soil entered
    is missing the grade.  So the kept linear effects are refitted without the nonlinear ones, the forward
    search made again from there (columns at the nominal model, *columns_off*; no nonlinear candidate), and the
    model that leaves less of the cost on the blocks of both is kept.  Where that alternative does not beat the
    model with the soil, it is made once more from the nominal model (the linear effects that entered beside a
    stand-in soil may be stand-ins themselves: coverage case 24, a CoG shift whose place a soil and a slip
    took).  A soil stays where it is the better
    explanation (on a soil bag no firm-ground effect takes up the sinkage and the soil's shear)."""
    nonlinear = [n for n in st.kept if not search.cat[n].linear]
    if not nonlinear:
        return
    rest = [n for n in st.kept if search.cat[n].linear]
    columns_model, search.columns = search.columns, dict(columns_off)
    enough = _out_of_reach(search, st)
    alt, start = _alternative_from(search, st, rest, max_effects, enough), rest
    if rest and not _leaves_less(search, alt, st):
        # the linear effects kept beside the soil entered while it was in: stand-ins for what it got wrong can
        # hold the search from there in their valley, so it is made again from the nominal model too
        search.columns = dict(columns_off)
        scratch = _alternative_from(search, st, [], max_effects, enough)
        if _leaves_less(search, scratch, alt):
            alt, start = scratch, []
    blocks = union_blocks(st.kept + alt.kept, search.cat)
    c_with, c_alt = half_cost(st.blocks, blocks), half_cost(alt.blocks, blocks)
    swap = c_alt < c_with
    names = ", ".join(alt.kept) or "nothing"
    record = {"step": len(st.steps) + 1, "stage": "linear alternative", "candidates": [],
              "chosen": names if swap else None, "without": nonlinear, "kept_without": list(alt.kept),
              "from": list(start), "cost_with": c_with, "cost_without": c_alt, "out_of_reach": bool(enough(alt))}
    if not swap:
        search.columns = columns_model
        st.steps.append(record)
        return
    for s in alt.steps:
        s["step"] += len(st.steps)
        s.setdefault("stage", "linear alternative")
    st.steps += alt.steps + [dict(record, step=len(st.steps) + len(alt.steps) + 1)]
    for n in nonlinear:
        st.dropped.append(Dropped(n, float("nan"), float("nan"), (
            f"dropped for the linear alternative: without {', '.join(nonlinear)} the search keeps {names}, which "
            f"leaves {c_alt:.4g} of the cost, less than {c_with:.4g} with it")))
    st.excluded |= set(nonlinear) | alt.excluded
    st.dropped += alt.dropped
    # the additions of the effects it started from, less those its backward checks dropped, then its own
    st.history = [h for h in st.history if h.effect in start and h.effect in alt.kept] + alt.history
    st.confounded = alt.confounded
    st.kept, st.theta, st.vals, st.blocks = alt.kept, alt.theta, alt.vals, alt.blocks
    st.fresh, st.relinearised = alt.fresh, st.relinearised + alt.relinearised


def _leaves_less(search, a: StepState, b: StepState) -> bool:
    """Whether the model *a* leaves less of the cost than *b* on the blocks of both."""
    blocks = union_blocks(a.kept + b.kept, search.cat)
    return half_cost(a.blocks, blocks) < half_cost(b.blocks, blocks)


def _alternative_from(search, st: StepState, start: list[str], max_effects: int, enough) -> StepState:
    """The linear alternative's search from the model *start* (linear effects of *st*, refitted without the rest;
    none: the nominal model), on the columns in place."""
    alt = StepState(kept=list(start), theta=np.zeros(0), vals=search.base_vals, blocks=search.base_blocks)
    if start:
        idx = param_index(search, st.kept)
        th0 = np.concatenate([np.asarray(st.theta, float)[idx[n]] for n in start])
        alt.theta, alt.vals, alt.blocks, *_ = search.refit(start, th0, None, union_blocks(start, search.cat))
    _forward(search, alt, alt.excluded, max_effects, enough=enough)
    _converge(search, alt)
    return alt


def _out_of_reach(search, st: StepState):
    """enough(alt) for the linear alternative's forward search: whether the model *st* (with its nonlinear
    effects) is out of the alternative's reach, its cost on every block below what the alternative would leave
    with every linear effect not yet in it fitted at once at twice their joint linear gain (the margin the
    refits' stop rule allows the nonlinearity, :meth:`Search.refit`).  On a soil bag this ends the alternative
    once its stand-ins cannot take up what the soil does; a grade the soil stood in for stays within reach."""
    blocks = all_blocks(search)
    c_with = half_cost(st.blocks, blocks)

    def enough(alt: StepState) -> bool:
        rest = [n for n in search.names if search.cat[n].linear and n not in alt.kept and n not in alt.excluded]
        y = vec(alt.blocks, blocks)
        g = gain(search.X(alt.kept, blocks), search.X(rest, blocks), y) if rest else 0.0
        return 0.5 * float(y @ y) - 2.0 * g >= c_with
    return enough


def _relinearise(search, st: StepState) -> bool:
    """The candidates' columns taken at the model as it is (:meth:`Search.relinearise`), once for each set of
    kept effects (the nominal model's columns are at off already); whether it did."""
    key = tuple(st.kept)
    if st.fresh == key:
        return False
    st.fresh = key
    search.relinearise(st.kept, st.theta, search.names)
    st.relinearised.append(list(key))
    return True


def _forward(search, st: StepState, excluded: set, max_effects: int, enough=None) -> None:
    """Forward steps from the model in *st* until no candidate's refit beats the null (or *max_effects*).

    The candidates are ranked by the linear prediction from their columns.  Where it is unreliable -- the chosen
    effect's fitted gain off its prediction by more than LINEARITY, or none significant while the model leaves
    more than UNEXPLAINED times the null -- the columns are taken again at the model as it is and the step is
    made again; where the prediction still disagrees, more candidates are fitted and the best by its *fitted*
    gain is chosen."""
    blocks_all = all_blocks(search)
    while len(st.kept) < max_effects and len(st.steps) < 2 * max_effects + 2:
        if enough is not None and enough(st):
            break
        cands = _candidates(search, st.kept + sorted(excluded), st.blocks, kept=st.kept)
        if not cands:
            break
        alpha = bonferroni(len(cands))
        top, best, ok = _fit_step(search, st, cands, alpha)
        unreliable = _disagrees(best) if ok else residual_ratio(search, st, blocks_all) > UNEXPLAINED
        if unreliable and _relinearise(search, st):
            continue  # the step again, its predictions from columns at this model
        if ok and _disagrees(best):
            more = [c for c in cands if c not in top and c.p < alpha][:FALLBACKS]
            for c in more:
                top += _refit_top(search, st.kept, st.theta, st.blocks, [c], alpha)
            best, ok = _best(top, alpha)
        fitted = [c for c in top if c.fit is not None and c.fit[1] is not None]
        st.steps.append({"step": len(st.steps) + 1, "candidates": [_step_record(c, alpha) for c in cands],
                         "chosen": best.effect if ok else None,
                         "columns": "at the model" if st.fresh == tuple(st.kept) else "at off"})
        if not ok:
            break
        _add(search, st, best, fitted, alpha, excluded)


def _add(search, st: StepState, best: Candidate, fitted, alpha, excluded: set) -> None:
    """Add the step's chosen effect, then the backward check: the least resolved kept effect (Wald, against the
    null copies) is dropped if it is not resolved.  When that is the chosen one, the model goes back to the one
    before it, at the kept effects' values from the joint refit where those leave less (the refit's gain was
    theirs: a refit of the model as it was would have found it)."""
    rivals = [c.effect for c in fitted if c is not best and c.p_obs < alpha and _alike(best, c, alpha)]
    if rivals:
        st.confounded.append(Confounded(best.effect, rivals[0], [c for c in fitted if c.effect == rivals[0]][0]))
    search.stop_speculation()  # the model changes: the columns of the one before are not needed
    st.history.append(Addition(best.effect, st.vals, best, rivals, st.blocks))
    before = (list(st.kept), st.theta, st.vals, st.blocks)
    st.kept.append(best.effect)
    st.theta, st.vals, st.blocks = best.fit
    blocks = union_blocks(st.kept, search.cat)
    weak = _weakest(search, st.kept, st.theta, best.J, blocks, bonferroni(len(st.kept)))
    if weak is None:
        return
    excluded.add(weak[0])
    st.steps[-1]["dropped"] = weak[0]
    if weak[0] != best.effect:
        _drop(search, st, weak)
        return
    st.kept, st.theta, st.vals, st.blocks = before
    st.history.pop()
    st.dropped.append(Dropped(weak[0], weak[2], weak[1], (
        f"not kept: fitted jointly with {', '.join(before[0]) or 'nothing'} its parameter is not resolved "
        f"from off (Wald F = {weak[2]:.3g} against the null copies, p = {weak[1]:.2g})")))
    if before[0]:
        kb = union_blocks(before[0], search.cat)
        th = np.asarray(best.fit[0], float)[:len(before[1])]
        vals, blk = search.evaluation(before[0], th)
        if half_cost(blk, kb) < half_cost(before[3], kb):
            st.theta, st.vals, st.blocks = th, vals, blk


def _converge(search, st: StepState) -> tuple[bool, np.ndarray | None]:
    """The kept effects' fit made a converged one (:meth:`Search.converged_fit`): whether it moved, and the
    fresh columns at it (None with nothing kept)."""
    if not st.kept:
        return False, None
    theta = st.theta
    st.theta, J, (st.vals, st.blocks) = search.converged_fit(st.kept, theta, union_blocks(st.kept, search.cat))
    return not np.array_equal(theta, st.theta), J
