"""The diagnosis' ranking: an entry for each kept effect (its joint fit, intervals and why it stayed), then one
for each effect left out (its predicted fit on what the kept ones leave, and why it is out); the JSON's
"ranking" dicts."""
from __future__ import annotations

import numpy as np

from .candidates import _candidates
from .checks import PHASE_WORDS, growth_by_phase
from .costs import half_cost, union_blocks
from .forward import _converge
from .records import Addition, StepState
from .settings import LINEARITY, METRIC_KEYS
from .stepwise import intervals


def _mean_metric(vals, key):
    xs = [v.metrics.get(key) for v in vals]
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.mean(xs)) if xs else float("nan")


def _evidence(eff_cls, base_vals, fit_vals, improvement) -> str:
    key = METRIC_KEYS[eff_cls.metric]
    what = {"E_psi": "heading error", "E": "final position error", "E_p": "position error",
            "torque": "torque error", "vertical_acceleration": "vertical-acceleration error",
            "attitude": "attitude (pitch, roll) error"}[eff_cls.metric]
    s = ""
    if eff_cls.metric in ("E_psi", "E", "E_p"):
        g = growth_by_phase(base_vals[0], "head_err_deg" if eff_cls.metric == "E_psi" else "pos_err")
        if g:
            ph, share = max(g.items(), key=lambda kv: kv[1])
            s = f"the {what} grows {share * 100:.0f} % while {PHASE_WORDS.get(ph, ph)}; "
    elif eff_cls.metric == "torque":
        m = base_vals[0].metrics
        if "torque_mean_est_Nm" in m:
            s = (f"on straight driving the Eq. (11) torque is {m['torque_mean_est_Nm']:.3f} N m against "
                 f"{m['torque_mean_sim_Nm']:.3f} N m simulated; ")
    elif eff_cls.metric == "attitude":
        m = base_vals[0].metrics
        if "pitch_mean_mea_deg" in m:
            s = (f"the IMU's mean pitch is {m['pitch_mean_mea_deg']:.2f} deg against {m['pitch_mean_sim_deg']:.2f} deg "
                 f"simulated; ")
    b = _mean_metric(base_vals, key)
    f = _mean_metric(fit_vals, key)
    return s + f"{eff_cls.name} removes {improvement * 100:.0f} % of it ({key} {b:.3g} -> {f:.3g})"


def _kept_entries(search, st: StepState, base_cost_all, blocks_all) -> tuple[list, list | None]:
    """Ranking entries of the kept effects (selection order) with their joint fit and intervals, and the
    validations of the model they make (None with nothing kept)."""
    cat, kept = search.cat, st.kept
    if not kept:
        return [], None
    blocks = union_blocks(kept, cat)
    moved, J = _converge(search, st)  # a stand-in taken out since: the rest's refit
    vals = st.vals
    if moved:  # the others' predictions on what the converged fit leaves
        st.last_candidates = _candidates(search, kept, st.blocks, kept=kept)
    lo, hi, se = intervals(J, st.theta, search.null_vecs_at(kept, st.theta, blocks))
    entries = []
    for h in st.history:
        cls, c = cat[h.effect], h.cand
        key = METRIC_KEYS[cls.metric]
        b, f = _mean_metric(h.before, key), _mean_metric(c.fit[1], key)
        imp = float(1.0 - f / b) if b and np.isfinite(b) and np.isfinite(f) and b > 0 else 0.0
        after_all = half_cost(c.fit[2], blocks_all)
        before_all = half_cost(h.before_blocks, blocks_all)
        j0 = kept.index(h.effect)
        k = sum(len(cat[n].params) for n in kept[:j0])
        ps = cls.params
        params = {p.name: float(st.theta[k + i]) for i, p in enumerate(ps)}
        ci = {p.name: [float(lo[k + i]), float(hi[k + i])] for i, p in enumerate(ps)}
        sig = {p.name: float(abs(st.theta[k + i] - p.off) / se[k + i]) if se[k + i] > 0 else float("inf")
               for i, p in enumerate(ps)}
        nm = float(np.mean(c.null)) if len(c.null) else float("nan")
        ev = (_evidence(cls, h.before, c.fit[1], imp) + f"; it removes {c.obs:.3g} of the cost, the nominal "
              f"model's own copies {nm:.3g} on average (F = {c.F_obs:.3g}, p = {c.p_obs:.2g})")
        ev += _why_kept(st, h, kept)
        ci, how = _alike_ci(st, h.effect, ci, kept)
        ev += f"; {how}" if how else ""
        entries.append({"effect": h.effect, "params": params, "ci": ci, "param_sigmas": sig, "fitted": True,
                        "metric": cls.metric, "improvement": imp, "significant": True,
                        "score": float((before_all - after_all) / base_cost_all) if base_cost_all > 0 else 0.0,
                        "metrics": vals[0].metrics if len(vals) == 1 else [v.metrics for v in vals],
                        "F": c.F_obs, "p_value": c.p_obs, "gain": c.obs, "null_gain_mean": nm,
                        "evaluations": c.n_eval, "confounded_with": h.rivals, "evidence": ev,
                        **({"ci_alike": how} if how else {}), **_signature_entry(st.signatures.get(h.effect))})
    return entries, vals


def _signature_entry(t) -> dict:
    """The JSON's record of a kept effect's signature test (none without one): ``stand_in`` where it is absent
    but the model without it leaves the bags unexplained (kept all the same, not a finding)."""
    if t is None:
        return {}
    return {"signature": {"signal": list(t.signal), "gain": t.gain, "null_gain_mean": t.null_mean, "F": t.F,
                          "p": t.p, "level": t.level, "shows": t.shows, "stand_in": t.needed,
                          "without_over_copies": t.without}}


def _why_kept(st: StepState, h: Addition, kept) -> str:
    """Why a kept effect stayed: its final backward test, and how a look-alike was dealt with."""
    n, ev = h.effect, ""
    t = st.stays.get(n)
    if t is not None:
        leaves = (f"would leave at least {t.delta:.3g} more of the cost (to first order from the joint fit's "
                  f"columns, its share divided by {LINEARITY:g} and the others' linear gain doubled; not simulated)"
                  if t.first_order else f"leaves {t.delta:.3g} more of the cost")
        ev += (f"; it stays: with {', '.join(t.others)} refitted without it the model {leaves}, the "
               f"copies {t.null_mean:.3g} on average (F = {t.F:.3g}, p = {t.p:.2g}, level {t.level:.2g})")
    sig = st.signatures.get(n)
    if sig is not None:
        ev += (f"; its physical signature {'shows' if sig.shows else 'is absent'}: in the {sig.words} residual alone "
               f"it removes {sig.gain:.3g} of what the model without it leaves, the copies {sig.null_mean:.3g} on "
               f"average (F = {sig.F:.3g}, p = {sig.p:.2g}, level {sig.level:.2g})")
        if sig.needed:
            ev += (f"; kept all the same: without it the model leaves {sig.without:.3g} times the copies' largest "
                   "cost, so it stands in for something the catalog does not express (a stand-in, not a finding)")
    alt = next((s for s in st.steps if s.get("stage") == "linear alternative" and n in s.get("without", ())), None)
    if alt is not None:  # a nonlinear effect (the soil's) against the search made again without it
        ev += (f"; without it the linear effects alone ({', '.join(alt['kept_without']) or 'none'}) leave "
               f"{alt['cost_without']:.4g} of the cost, more than {alt['cost_with']:.4g} with it" +
               (" (their search ended where the rest, at twice their linear gain, could not reach it)"
                if alt.get("out_of_reach") else ""))
    j = st.joint.get(n)
    if h.rivals and j is not None and j.partner in kept:
        ev += (f"; {j.partner} was named alike, but the two together beat each alone against the null: both "
               "kept, with their joint intervals" + (f" (the joint fit from {j.start})" if j.start else ""))
    elif h.rivals:
        ev += f"; {', '.join(h.rivals)} explains it nearly as well: this data does not tell them apart"
    return ev


def _alike_ci(st: StepState, n, ci, kept) -> tuple[dict, str | None]:
    """The interval of an effect named alike with one that is not kept: its joint fit's marginal interval
    (which allows for the other), widened to hold the effect's own fit; and a sentence saying so."""
    j = st.joint.get(n)
    if j is None or j.partner in kept:
        return ci, None
    out = {k: [min(v[0], j.ci[k][0]), max(v[1], j.ci[k][1])] for k, v in ci.items()}
    vals = ", ".join(f"{k} {j.params[k]:.3g}" for k in ci)
    start = f", the better of two starts: {j.start}" if j.start else ""
    return out, (f"the interval allows for {j.partner}: the marginal interval of the joint fit of both ({vals}"
                 f"{start}), joined with this fit's own, since the data do not tell the two apart")


def _other_entries(search, st: StepState, base_cost_all) -> list:
    """The effects left out: their predicted fit on what the kept effects leave, and why they are out."""
    out = []
    dropped = {d.effect: d.reason + "; " for d in st.dropped}
    for c in st.last_candidates:
        cls = search.cat[c.effect]
        share = c.pred / c.c0 if c.c0 > 0 else 0.0
        nm = float(np.mean(c.null)) if len(c.null) else float("nan")
        out.append({"effect": c.effect, "params": c.pred_params,
                    "ci": {k: [float("nan"), float("nan")] for k in c.pred_params}, "param_sigmas": {},
                    "fitted": False, "metric": cls.metric, "improvement": float(share), "significant": False,
                    "score": float(c.pred / base_cost_all) if base_cost_all > 0 else 0.0, "metrics": {},
                    "F": c.F, "p_value": c.p, "gain": c.pred, "null_gain_mean": nm, "evaluations": 0,
                    "confounded_with": [], "evidence": dropped.get(c.effect, "") +
                    f"{cls.name} would remove {100 * share:.0f} % of what is left on its residuals "
                                f"(linear prediction), {c.pred:.3g} against the copies' {nm:.3g}: "
                                f"F = {c.F:.3g}, p = {c.p:.2g}" +
                    (", not significant" if c.effect not in dropped else "")})
    listed = set(st.kept) | {e["effect"] for e in out}
    for d in st.dropped:  # the nonlinear effects (the soil's) screened out or not kept: fitted, not predicted
        if d.effect in listed or search.cat[d.effect].linear:
            continue
        listed.add(d.effect)
        cls = search.cat[d.effect]
        out.append({"effect": d.effect, "params": {}, "ci": {}, "param_sigmas": {}, "fitted": False,
                    "metric": cls.metric, "improvement": 0.0, "significant": False, "score": 0.0, "metrics": {},
                    "F": d.F, "p_value": d.p, "gain": float("nan"), "null_gain_mean": float("nan"),
                    "evaluations": 0, "confounded_with": [], "evidence": d.reason})
    return out
