"""The checks after the stepwise search: stand-ins (a kept effect whose fit is not one constant over the run, or
sits at a bound; taken out once no other catalog effect is missing), what the model leaves unexplained beyond
its own copies, and where an error grows (its signature)."""
from __future__ import annotations

import numpy as np

from .candidates import _candidates
from .costs import half_cost, null_costs, param_index, residual_ratio, union_blocks
from .forward import _backward, _forward, _relinearise
from .records import Dropped, StandIn, StepState
from .settings import UNEXPLAINED
from .stepwise import ALPHA, SPLITS, split_masks, stability, vec

PHASE_WORDS = {"pivot": "turning on the spot", "straight": "driving straight", "curve": "curving",
               "stopped": "standing still"}


def _stand_ins(search, st: StepState, alpha) -> list[StandIn]:
    """The kept effects whose parameters are not one constant over the run (:func:`stepwise.stability`):
    each split of the data in two, each effect, at *alpha* over all of them (Bonferroni)."""
    kept, idx_of = st.kept, param_index(search, st.kept)
    blocks = union_blocks(kept, search.cat)
    X, r, nulls = search.X(kept, blocks), vec(st.blocks, blocks), search.null_vecs(blocks)
    masks = {split: split_masks(st.vals, st.blocks, blocks, split) for split in SPLITS}
    tests = []
    for n in kept:
        idx, ps = idx_of[n], search.cat[n].params
        for split, (m1, m2) in masks.items():
            t = stability(X[:, idx], r, nulls, m1, m2)
            if t is not None:
                tests.append({"effect": n, "split": split, "p": t[0], "parts": [
                    {q.name: float(st.theta[i] + d[j]) for j, (i, q) in enumerate(zip(idx, ps))}
                    for d in (t[1], t[2])]})
    level = alpha / max(1, len(tests))
    worst = {}
    for t in tests:
        if t["p"] < level and (t["effect"] not in worst or t["p"] < worst[t["effect"]].p):
            worst[t["effect"]] = StandIn(**t, level=level)
    for n in kept:  # pinned at a bound: the residual asks for more than the effect can give, not for its value
        vals = [(q, float(st.theta[i])) for i, q in zip(idx_of[n], search.cat[n].params)]
        at = [q.name for q, v in vals if min(v - q.lo, q.hi - v) <= 1e-6 * (q.hi - q.lo)]
        if at and n not in worst:
            worst[n] = StandIn(n, None, float("nan"), [{q.name: v for q, v in vals}], level, at_bound=at)
    return list(worst.values())


def _catalog_exhausted(search, st: StepState, blocks_all, max_effects: int) -> bool:
    """Whether the model still leaves more than UNEXPLAINED times the null once the candidates are judged on
    columns at the model as it is (:func:`_relinearise`; the forward search and the backward elimination made
    again where they were not)."""
    if not residual_ratio(search, st, blocks_all) > UNEXPLAINED:
        return False
    if st.kept and _relinearise(search, st):
        _forward(search, st, st.excluded, max_effects)
        _backward(search, st, st.excluded)
        st.last_candidates = _candidates(search, st.kept, st.blocks, kept=st.kept)
    return bool(st.kept) and residual_ratio(search, st, blocks_all) > UNEXPLAINED


def _stand_in_reason(b: StandIn) -> str:
    parts = [", ".join(f"{k} {v:.3g}" for k, v in part.items()) for part in b.parts]
    return "a stand-in, not kept: " + (
        f"it fits, but not as one constant: on {b.split} it asks for {parts[0]} and {parts[1]} (stability "
        f"p = {b.p:.2g}, level {b.level:.2g}), and no other catalog effect, judged on columns at this "
        "model, removes what is left" if b.split else
        f"its fit ({parts[0]}) is pinned at the bound of {', '.join(b.at_bound)}: the residual asks for "
        "more than this effect can give, not for a value of it")


def _drop_stand_ins(search, st: StepState, blocks_all, rounds: int = 3, max_effects: int = 4) -> None:
    """Take out the kept effects that are stand-ins (their fit differs between parts of the run: not the
    effect, only something it resembles on average) and refit the rest, until none is left or the residual is
    explained.  A split test says "stand-in" only where no other catalog effect is missing: while a large
    residual remains, a parameter that differs between the parts is as likely to mean another effect is
    missing, so the candidates are first judged on columns at the model as it is and any that is significant
    is added (:func:`_catalog_exhausted`); a model that then explains the bag keeps its effects."""
    for _ in range(rounds):
        if not _catalog_exhausted(search, st, blocks_all, max_effects):
            return
        bad = _stand_ins(search, st, ALPHA)
        if not bad:
            return
        out = {b.effect for b in bad}
        # an effect that requires one taken out goes with it (the soil's sinkage without its shear is no soil)
        out |= {n for n in st.kept if set(search.cat[n].requires) & out}
        st.excluded.update(out)
        idx_of = param_index(search, st.kept)
        keep = [i for n in st.kept if n not in out for i in idx_of[n]]
        names = [n for n in st.kept if n not in out]
        for b in bad:
            b.reason = _stand_in_reason(b)
            st.dropped.append(Dropped(b.effect, float("nan"), b.p, b.reason))
        for n in sorted(out - {b.effect for b in bad}):
            st.dropped.append(Dropped(n, float("nan"), float("nan"), (
                f"taken out with {', '.join(search.cat[n].requires)}, which it requires")))
        st.stand_ins += bad
        st.history = [h for h in st.history if h.effect not in out]
        st.confounded = [c for c in st.confounded if c.kept in names and c.rival not in out]
        if names:
            th, vals, blk, _c, _n, _J = search.refit(names, st.theta[keep], None, union_blocks(names, search.cat))
        else:
            th, vals, blk = np.zeros(0), search.base_vals, search.base_blocks
        st.kept, st.theta, st.vals, st.blocks = names, th, vals, blk
        st.signatures = {}  # made at the model the stand-ins were in; the next backward elimination makes them again
        st.last_candidates = _candidates(search, st.kept, st.blocks, kept=st.kept)


def _unexplained(search, st: StepState, final_vals, blocks_all) -> dict | None:
    """What the best model leaves above what it leaves on copies of itself, with its signature."""
    c_final = half_cost(st.blocks, blocks_all)
    c_null = null_costs(search, blocks_all)
    if not c_null:
        return None
    ratio = residual_ratio(search, st, blocks_all)
    per_block = {b: half_cost(st.blocks, (b,)) / max(1e-12, np.mean([0.5 * float(e @ e) for e in
                                                                      search.null_vecs((b,))]))
                 for b in blocks_all}
    out = {"cost": c_final, "null_cost_max": max(c_null), "ratio": ratio, "by_block": per_block,
           "unexplained": bool(ratio > UNEXPLAINED)}
    if not out["unexplained"]:
        return out
    worst = max(per_block, key=per_block.get)
    out["signature"] = signature(final_vals[0], "head_err_deg" if worst.endswith("head") else "pos_err")
    stand = {b.effect for b in st.stand_ins}
    best = max((c.pred / c.c0 for c in st.last_candidates if c.c0 > 0 and c.effect not in stand), default=0.0)
    out["best_remaining_share"] = best
    out["stand_ins"] = [b.as_dict() for b in st.stand_ins]
    out["text"] = (f"the model leaves {ratio:.1f}x the residual it leaves on the worst of its copies of itself "
                   f"(worst block: {worst}, {per_block[worst]:.1f}x the copies' mean there); "
                   f"{out['signature']['text']}; no catalog effect removes more than "
                   f"{100 * best:.0f} % of it" + (f" as one constant ({', '.join(sorted(stand))} fit part of it "
                                                  "only with a parameter that changes over the run or sits at its "
                                                  "bound)" if stand else ""))
    return out


def growth_by_phase(v, key: str) -> dict:
    """Share of the error's growth made in each manoeuvre phase: for every contiguous run of one phase,
    the net change of the (1 s-smoothed) error across it; noise does not add up this way."""
    e = np.asarray(v.residuals[key], dtype=float)
    ph = np.asarray(v.phases)
    if len(e) < 3:
        return {}
    k = max(1, min(len(e) // 4, 5))
    es = np.convolve(e, np.ones(2 * k + 1) / (2 * k + 1), mode="same")
    out: dict[str, float] = {}
    start = 0
    for i in range(1, len(ph) + 1):
        if i == len(ph) or ph[i] != ph[start]:
            out[str(ph[start])] = out.get(str(ph[start]), 0.0) + abs(float(es[i - 1] - es[start]))
            start = i
    tot = sum(out.values()) or 1.0
    return {p_: g / tot for p_, g in out.items()}


def signature(v, key: str) -> dict:
    """Where an error grows: by manoeuvre phase, by turning direction and by speed."""
    g = growth_by_phase(v, key)
    e = np.asarray(v.residuals[key], float)
    de = np.diff(e, prepend=e[0])  # signed: the net change over a set of samples, where noise cancels
    yr, sp = np.asarray(v.residuals["yaw_rate"]), np.abs(np.asarray(v.residuals["speed"]))
    left, right = abs(float(de[yr > 0.15].sum())), abs(float(de[yr < -0.15].sum()))
    fast, slow = abs(float(de[sp > 0.3].sum())), abs(float(de[(sp > 0.05) & (sp <= 0.3)].sum()))
    ph, share = max(g.items(), key=lambda kv: kv[1]) if g else ("", 0.0)
    what = "heading error" if key == "head_err_deg" else "position error"
    turn = ("" if left + right == 0 else
            f"; while turning, {100 * left / (left + right):.0f} % of its growth is in left turns")
    text = f"the {what} grows {100 * share:.0f} % while {PHASE_WORDS.get(ph, ph)}{turn}"
    return {"by_phase": g, "turning_left_share": left / (left + right) if left + right else None,
            "fast_share": fast / (fast + slow) if fast + slow else None, "text": text}
