"""Find the missing physics: which catalog effects, added to the model, explain the bags' residuals.

``diagnose`` is a forward-stepwise search against a calibrated null (:mod:`.stepwise` has the statistics,
:mod:`.null` the nominal model's own copies of each bag, :mod:`.search` the simulations, :mod:`.next_run`
the separating run).  Residuals are weighted by the scales below and come in blocks (world and segment
frames for position and heading, attitude, Eq. (11) torque, vertical-acceleration RMS); each effect is
judged on the blocks it drives (``Effect.fit_on`` / ``Effect.metric``, ``Effect.fit_frame``).

An effect is kept only if its fitted gain beats, at the stated level, the gains the same fit makes on
copies of the bag recorded from the nominal model itself with fresh sensor noise, re-quantised encoders
and another time step; after each addition every kept effect must stay resolved (a Wald test against
the same copies), or it is dropped.  Intervals come from the linearised estimator on the copies.  When
the best model still leaves well above what the copies leave, the report says so and shows where the
error grows; when two effects explain the bags equally well, it recommends the run that separates them.

``fit_effects`` (coordinate-wise bounded searches) is the earlier one-effect-at-a-time fitter, kept for
the Coulomb track (``track_ground.model: 0``) whose cost is jagged; ``fit_model`` is the joint fit the
``fit`` command uses.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from ..effects import catalog
from ..validation.replay_sim import SimTrace, terrain_of
from ..validation.validate import model_effects, on_obstacles, validate_data
from .null import STEP_FACTORS
from .stepwise import (ALPHA, SPLITS, bonferroni, bounded_gain, effect_blocks, gain, intervals, p_value, split_masks,
                       stability, vec, wald)

SIGMA_P = 0.05  # m: position residual scale (GNSS noise plus model tolerance)
SIGMA_PSI = math.radians(1.0)  # rad
SIGMA_T = 0.05  # N m, summed motor torque
SIGMA_ATT = 0.3  # deg, IMU pitch / roll (the attitude filter's noise, 0.005 rad)
SIGMA_A = 0.1  # m/s^2, vertical acceleration (IMU noise 0.02 plus the unmodelled high-frequency content)
FALLBACKS = 2  # candidates significant by prediction refitted in turn when the best one's fit fails the test
RUNNER_UP = 0.7  # the runner-up is refitted too when it is predicted to remove this share of what the best does
RUNNER_UP_EVALS = 4  # its refit's evaluations (it runs beside the best's; the best's refit takes 2-4)
LINEARITY = 2.0  # a fitted gain off its linear prediction by more than this factor: the prediction is not trusted
BACKWARD_EVALS = 6  # the evaluations of each refit without one kept effect in the final backward elimination
PARSIMONY = 0.02  # fit_effects: a fitted parameter must cut its cost by this fraction to leave its start
METRIC_KEYS = {"E": "E", "E_p": "E_p", "E_psi": "E_psi_deg", "torque": "torque_rms_error_pct",
               "vertical_acceleration": "vertical_acc_rms_error_pct", "attitude": "attitude_rms_error_deg"}


@dataclass
class BagCase:
    name: str
    fd: object
    terrain: str | None = None


ALL_METRICS = ("E", "E_p", "E_psi", "torque", "vertical_acceleration", "attitude")


def residual_vector(v, metrics=ALL_METRICS, frame: str = "world") -> np.ndarray:
    """Normalised residuals of the metrics given.

    *frame* 'world': the accumulated errors the metrics are made of (antenna position in ENU, heading).
    'segment': the errors made within each manoeuvre segment, measured from its start in its body frame
    (:func:`polibot_sim.validation.validate.segment_residuals`); physical effects are fitted on these,
    since a pivot's outcome jumps with tiny input changes and the accumulated errors carry the jump to
    the end of the run.  'both': the two together (the ranking's common yardstick).  An effect is fitted
    on the metric it drives only: mixing in residuals it does not drive only adds noise to its fit.
    """
    if frame not in ("world", "segment", "both"):
        raise ValueError(f"frame must be 'world', 'segment' or 'both', got {frame!r}")
    m = set(metrics)
    r = []
    res = v.residuals
    frames = ("world", "segment") if frame == "both" else (frame,)
    for fr in frames:
        if m & {"E", "E_p"}:
            r += [res["dx"] / SIGMA_P, res["dy"] / SIGMA_P] if fr == "world" else \
                [res["seg_fwd"] / SIGMA_P, res["seg_lat"] / SIGMA_P]
        if "E_psi" in m:
            r.append(np.radians(res["head_err_deg"] if fr == "world" else res["seg_head_deg"]) / SIGMA_PSI)
    if "attitude" in m and "att_err_deg" in res:
        r.append(res["att_err_deg"] / SIGMA_ATT)
    if "torque" in m and "torque_err_series" in res:
        r.append(res["torque_err_series"] / SIGMA_T)
    if "vertical_acceleration" in m and "vertical_acc_rms_sim" in v.metrics:
        # the paper's comparison (Figs. 8-9): the RMS, not the waveform -- over strips the waveform is
        # impact-dominated and jumps with tiny input changes
        r.append(np.array([v.metrics["vertical_acc_rms_sim"] - v.metrics["vertical_acc_rms_mea"]]) / SIGMA_A)
    if not r:
        return np.zeros(1)
    return np.concatenate([np.asarray(x, dtype=float).ravel() for x in r])


def _with_measurement(trace: SimTrace, eff) -> SimTrace:
    from .search import with_measurement
    return with_measurement(trace, [eff])


def applicable(effect_cls, cases) -> tuple[bool, str]:
    """Whether the bags can show the effect at all (its driven metric exists in them)."""
    terrains = [c.terrain or terrain_of(c.fd, c.name)[0] for c in cases]
    if effect_cls.metric == "vertical_acceleration" and not any(t in ("strips", "bump") for t in terrains):
        return False, "no vertical excitation in these bags (flat runs): the shocks cannot be seen"
    if effect_cls.metric == "torque" and not all(getattr(c.fd, "battery", None) is not None for c in cases):
        return False, "no /battery in the bags: no torque estimate (Eq. 11)"
    if effect_cls.metric == "torque" and all(on_obstacles(t) for t in terrains):
        return False, "the Eq. (11) torque is compared on smooth ground only; over obstacles impacts dominate it"
    return True, ""


def _search_1d(cost, lo: float, hi: float, off: float, max_eval: int = 10) -> tuple[float, float, list]:
    """Derivative-free bounded search for a noisy cost: a coarse grid spreading out from "off" (geometric
    steps), bisection of the best bracket, then the vertex of a least-squares parabola through the points
    nearest the best one.  The cost is not smooth at small scales (Coulomb friction sticks and slips, a
    pivot's outcome jumps), so finite-difference gradients and Brent's method chase noise; a parabola
    fitted to several points averages it out.  Returns (x_best, cost_best, [(x, cost), ...])."""
    span = hi - lo
    pts = {off}
    for f in (0.04, 0.12, 0.35, 1.0):
        for sgn in (-1.0, 1.0):
            x = off + sgn * f * span
            if lo <= x <= hi:
                pts.add(x)
    if len(pts) < 4:
        pts |= {lo, hi}
    if len(pts) > max(3, max_eval - 2):  # a small budget (a second sweep): the grid points nearest the start
        pts = set(sorted(pts, key=lambda x: abs(x - off))[:max(3, max_eval - 2)])
    seen: dict[float, float] = {}

    def c(x):
        x = float(min(max(x, lo), hi))
        if x not in seen:
            seen[x] = float(cost(x))
        return seen[x]

    for x in sorted(pts):
        c(x)
    tol = 0.004 * span
    while len(seen) < max_eval - 1:
        xs = sorted(seen)
        i = int(np.argmin([seen[x] for x in xs]))
        new = [0.5 * (xs[j] + xs[i]) for j in (i - 1, i + 1) if 0 <= j < len(xs) and abs(xs[j] - xs[i]) > 2 * tol]
        if not new:
            break
        for x in sorted(new, key=lambda x: -abs(x - xs[i]))[:max_eval - 1 - len(seen)]:
            c(x)
    xb = min(seen, key=seen.get)
    xv = _vertex(sorted(seen.items()), xb)
    if xv is not None and len(seen) < max_eval and all(abs(xv - x) > tol for x in seen):
        # the smoothed optimum is taken unless the cost there is clearly worse than the best sample's:
        # by more than a tenth of what the search gained over its start
        if c(xv) <= seen[xb] + 0.1 * max(0.0, seen[min(seen, key=lambda x: abs(x - off))] - seen[xb]):
            xb = xv
    return xb, seen[xb], sorted(seen.items())


def _parabola(samples: list, xb: float, k: int):
    """Least-squares parabola (a2, a1, a0) through the *k* samples nearest *xb* and the x-range they span;
    None when there are fewer than 3 distinct points or the fit fails."""
    xs = np.array([x for x, _ in samples])
    cs = np.array([c for _, c in samples])
    order = np.argsort(np.abs(xs - xb))[:k]
    X, C = xs[order], cs[order]
    if len(X) < 3 or np.ptp(X) == 0:
        return None
    try:
        return np.polyfit(X, C, 2), (float(X.min()), float(X.max()))
    except (np.linalg.LinAlgError, ValueError):
        return None


def _vertex(samples: list, xb: float) -> float | None:
    """Vertex of the least-squares parabola through the (up to 5) samples nearest *xb*, if it curves up
    and falls inside the bracket those samples span."""
    fit = _parabola(samples, xb, 5)
    if fit is None:
        return None
    (a2, a1, _), (lo, hi) = fit
    if not a2 > 0:
        return None
    xv = -a1 / (2 * a2)
    return float(xv) if lo <= xv <= hi else None


def _curvature_se(samples: list, xb: float, s2: float) -> float:
    """Standard error from a parabola through the three evaluations nearest the optimum:
    SSR(x) ~ SSR* + (x - x*)^2 / (2 var) ... i.e. var = 2 s^2 / SSR''."""
    a2 = -1.0
    # the nearest three first; if noise bends that parabola the wrong way, widen to 5, then to all
    for k in (3, 5, len(samples)):
        fit = _parabola(samples, xb, k)
        if fit is None:
            continue
        a2 = fit[0][0]
        if a2 > 0:
            break
    ssr2 = 2.0 * a2 * 2.0  # cost = SSR / 2 -> SSR'' = 2 * cost'' = 2 * (2 a2)
    if ssr2 <= 0:
        return float("inf")
    return float(math.sqrt(2.0 * s2 / ssr2))


def fit_effects(cases, cfg, names: list[str], base_effects=None, baseline_traces=None, max_eval: int = 12,
                passes: int | None = None):
    """Fit the named effects (coordinate-wise bounded searches); returns
    (effects, params, ci, sigmas, validations, cost, n_eval)."""
    base_effects = model_effects(cfg) if base_effects is None else base_effects
    cat = catalog()
    classes = [cat[n] for n in names]
    layout = [(cls, p) for cls in classes for p in cls.params]
    x = np.array([p.off for _, p in layout], dtype=float)
    n_eval = [0]
    last = {}

    def build(xv):
        effs, k = [], 0
        for cls in classes:
            vals = {}
            for p in cls.params:
                vals[p.name] = float(xv[k])
                k += 1
            effs.append(cls(**vals))
        return effs

    def validations(xv):
        effs = build(xv)
        phys = [e for e in effs if e.kind == "physical" and not e.is_off]
        all_e = list(base_effects) + effs
        out = []
        for i, c in enumerate(cases):
            if not phys and baseline_traces is not None:
                sim = baseline_traces[i]
                for e in effs:
                    sim = _with_measurement(sim, e)
                out.append(validate_data(c.fd, cfg, all_e, name=c.name, terrain=c.terrain, sim=sim))
            else:
                out.append(validate_data(c.fd, cfg, all_e, name=c.name, terrain=c.terrain))
        return out

    drives = tuple({m for cls in classes for m in (getattr(cls, "fit_on", ()) or (cls.metric,))})
    # fitted on the errors within each manoeuvre segment, unless an effect is only seen in the accumulated
    # errors (a heading bias rotates the whole run); both when effects of both kinds are fitted together
    frames = {getattr(cls, "fit_frame", "segment") for cls in classes}
    frame = frames.pop() if len(frames) == 1 else "both"

    def cost_of(xv):
        n_eval[0] += 1
        r = np.concatenate([residual_vector(v, drives, frame) for v in validations(xv)])
        last["n"] = len(r)
        return 0.5 * float(r @ r)

    samples_by = {}
    passes = (1 if len(layout) == 1 else 2) if passes is None else passes
    for sweep in range(passes):
        for j, (cls, p) in enumerate(layout):
            def cj(val, j=j):
                xv = x.copy()
                xv[j] = val
                return cost_of(xv)
            budget = max_eval if sweep == 0 else max(4, max_eval // 2)
            x0 = float(x[j]) if sweep else p.off
            xb, cb, samples = _search_1d(cj, p.lo, p.hi, x0, max_eval=budget)
            # parsimony: a parameter leaves its starting value only for a real fall in cost (twice the
            # reduced chi-square, and 2 %: the run-to-run scatter of the twin's cost), so one the data do
            # not inform stays at "off" instead of wandering with the noise
            c0 = dict(samples).get(x0)
            if c0 is not None and c0 - cb < max(4.0 * c0 / max(1, last.get("n", 1)), PARSIMONY * c0):
                xb = x0
            x[j] = xb
            samples_by[j] = samples
    vals = validations(x)
    r = np.concatenate([residual_vector(v, drives, frame) for v in vals])
    cost = 0.5 * float(r @ r)
    s2 = 2 * cost / max(1, len(r) - len(x))
    params, ci, sig = {}, {}, {}
    for j, ((cls, p), xv) in enumerate(zip(layout, x)):
        se = _curvature_se(samples_by.get(j, []), xv, s2)
        key = f"{cls.name}.{p.name}" if len(classes) > 1 else p.name
        params[key] = float(xv)
        ci[key] = [float(xv - 1.96 * se), float(xv + 1.96 * se)]
        sig[key] = float(abs(xv - p.off) / se) if se > 0 else float("inf")
    return build(x), params, ci, sig, vals, cost, n_eval[0]


def _mean_metric(vals, key):
    xs = [v.metrics.get(key) for v in vals]
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.mean(xs)) if xs else float("nan")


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


PHASE_WORDS = {"pivot": "turning on the spot", "straight": "driving straight", "curve": "curving",
               "stopped": "standing still"}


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


NULL_COPIES = 6  # nominal-model copies of each bag behind the null (module polibot_sim.diagnosis.null)
SIG = {"p": SIGMA_P, "psi": SIGMA_PSI, "att": SIGMA_ATT, "T": SIGMA_T, "a": SIGMA_A}
UNEXPLAINED = 1.5  # the best model's residual over the largest of the copies' that is called unexplained


def _union_blocks(names, cat) -> tuple[str, ...]:
    return tuple(sorted({b for n in names for b in effect_blocks(cat[n])}))


def _half_cost(blocks_per_case, blocks) -> float:
    r = vec(blocks_per_case, blocks)
    return 0.5 * float(r @ r)


def _candidates(search, skip, cur_blocks, kept) -> list[dict]:
    """Every effect not in *skip*: its predicted gain (linear, beyond the *kept* effects), the null copies'
    gains on the same blocks, and the ratio F of the two; best first."""
    out = []
    for n in search.names:
        if n in skip or not search.cat[n].linear:  # judged by a fit, in _nonlinear_stage
            continue
        blocks = _union_blocks(kept + [n], search.cat)
        y = vec(cur_blocks, blocks)
        Xk, Xn = search.X(kept, blocks), search.X([n], blocks)
        d, pred = bounded_gain(Xk, Xn, y, search.cat[n].params)
        nulls = np.array([gain(Xk, Xn, e) for e in search.null_vecs(blocks)])  # unbounded: conservative
        F, p = p_value(d, nulls, Xn.shape[1])
        out.append({"effect": n, "blocks": blocks, "pred": d, "null": nulls, "F": F, "p": p, "k": Xn.shape[1],
                    "c0": 0.5 * float(y @ y), "pred_params": pred})
    return sorted(out, key=lambda c: -_excess(c, "pred"))


def _excess(c, key: str) -> float:
    """The share of the residual on the candidate's blocks that its fit removes beyond what the same fit
    removes on the null copies (its mean): how candidates are ranked and the better of two refits chosen.
    (The ratio F would penalise an effect with two parameters twice for its null, the excess only once.)"""
    g = c.get(key)
    if g is None or not c["c0"] > 0:
        return float("-inf")
    return (g - (float(np.mean(c["null"])) if len(c["null"]) else 0.0)) / c["c0"]


def _never_significant(c, alpha):
    """stop(lowest) for a candidate's refit: whether a cost of *lowest* would still leave its gain short of
    significant (its F against its null copies at *alpha*), so that refitting further cannot keep it."""
    B, m = len(c["null"]), float(np.mean(c["null"])) if len(c["null"]) else 0.0
    bound = c["c0"] - m * stats.f.isf(alpha, c["k"], c["k"] * B) if B and m > 0 else float("-inf")
    return lambda lowest: lowest >= bound


def _moot(lead, rival, alpha):
    """moot(lead_cost, lowest): whether the rival's refit can stop, the lead's having ended at lead_cost and
    the rival's cost being unable to fall below *lowest*: it can then be neither significant, nor chosen
    over the lead (:func:`_best`), nor named alike to it (:func:`_alike`)."""
    B = len(lead["null"])
    m_b, m_r = (float(np.mean(lead["null"])), float(np.mean(rival["null"]))) if B else (0.0, 0.0)
    never = _never_significant(rival, alpha)

    def moot(lead_cost, lowest):
        if not (B and m_b > 0 and m_r > 0 and rival["c0"] > 0 and lead["c0"] > 0):
            return False
        if never(lowest):
            return True
        if p_value(lead["c0"] - lead_cost, lead["null"], lead["k"])[1] >= alpha:
            return False  # the lead is not significant: the rival may be the one that is
        chosen = rival["c0"] * (1.0 - (lead["c0"] - lead_cost - m_b) / lead["c0"]) - m_r
        alike = (lead_cost + m_b * stats.f.isf(alpha, lead["k"], lead["k"] * B) if lead["c0"] == rival["c0"]
                 else float("-inf"))
        return lowest >= max(chosen, alike)
    return moot


def _refit_top(search, kept, theta, cur_blocks, cands, alpha) -> list[dict]:
    """Joint refits of the kept effects with the best candidate, and with the runner-up where it is predicted
    to remove at least RUNNER_UP of what the best removes (a look-alike: fitting, not the prediction, decides).
    A refit stops once it can no longer be significant, and the runner-up's once it cannot matter
    (:func:`_never_significant`, :func:`_moot`)."""
    top = cands[:1] + [c for c in cands[1:] if _excess(c, "pred") >= RUNNER_UP * _excess(cands[0], "pred")][:1]
    jobs = [(kept + [c["effect"]], np.concatenate([theta, [q.off for q in search.cat[c["effect"]].params]]),
             cur_blocks, c["blocks"], None if i == 0 else RUNNER_UP_EVALS) for i, c in enumerate(top)]
    moot = _moot(top[0], top[1], alpha) if len(top) > 1 else None
    stops = [_never_significant(c, alpha) for c in top]
    if len(top) == 1 and kept and search.workers > len(search.cases):
        search.speculate_jacobian(kept, theta)  # one refit of one bag leaves a worker idle
    for c, (th, vals, blk, cost, n_eval, _J) in zip(top, search.refit_many(jobs, stops=stops, moot=moot)):
        c["obs"] = c["c0"] - cost
        c["F_obs"], c["p_obs"] = p_value(c["obs"], c["null"], c["k"])
        c["fit"] = (th, vals, blk)
        c["J"] = _J
        c["n_eval"] = n_eval
    return top


def _alike(best, rival, alpha) -> bool:
    """Whether the rival's fit is as good as the best's within what the null copies give: the gain it
    falls short by is not significant (its F against the best effect's null)."""
    if best["c0"] != rival["c0"]:  # judged on other residuals: not comparable
        return False
    _F, p = p_value(best["obs"] - rival["obs"], best["null"], best["k"])
    return p >= alpha


def _best(top, alpha):
    fitted = [c for c in top if c["fit"][1] is not None]
    sig = [c for c in fitted if c["p_obs"] < alpha]
    best = max(sig or fitted, key=lambda c: _excess(c, "obs")) if fitted else top[0]
    return best, bool(sig)


def _weakest(search, kept, theta, J, blocks, alpha):
    """The kept effect whose parameters, given the others, are least resolved from "off", if it is not
    resolved at *alpha*: the Wald statistic of its deviation against the same on the null copies."""
    offs = np.array([q.off for n in kept for q in search.cat[n].params])
    nulls = search.null_vecs(blocks)
    worst, k = None, 0
    for n in kept:
        idx = list(range(k, k + len(search.cat[n].params)))
        k += len(idx)
        obs, null = wald(J, theta, offs, idx, nulls)
        F, p = p_value(obs, null, len(idx))
        if worst is None or p > worst[1]:
            worst = (n, p, F, idx)
    return worst if worst is not None and worst[1] >= alpha and len(kept) > 1 else None


def _drop(search, st, weak, blocks):
    """Take *weak* out of the model and refit the rest."""
    n, p, F, idx = weak
    keep = [i for i in range(len(st["theta"])) if i not in idx]
    names = [x for x in st["kept"] if x != n]
    th, vals, blk, _cost, _n, J = search.refit(names, st["theta"][keep], None, _union_blocks(names, search.cat))
    st["kept"], st["theta"], st["vals"], st["blocks"] = names, th, vals, blk
    st["history"] = [h for h in st["history"] if h["effect"] != n]
    st["dropped"].append({"effect": n, "F": F, "p": p, "reason": (
        f"dropped: with {', '.join(names)} in the model its parameter is not resolved from off "
        f"(Wald F = {F:.3g} against the null copies, p = {p:.2g})")})
    return J


def _step_record(c, alpha) -> dict:
    return {"effect": c["effect"], "gain_predicted": c["pred"], "gain_fitted": c.get("obs"),
            "null_gain_mean": float(np.mean(c["null"])) if len(c["null"]) else None,
            "null_gains": [float(x) for x in c["null"]], "F": c.get("F_obs", c["F"]), "p": c.get("p_obs", c["p"]),
            "level": alpha}


def stepwise(search, max_effects: int) -> dict:
    """Forward selection against the null, with a backward check after each addition (see
    :mod:`polibot_sim.diagnosis.stepwise`)."""
    st = {"kept": [], "theta": np.zeros(0), "vals": search.base_vals, "blocks": search.base_blocks, "steps": [],
          "history": [], "confounded": [], "dropped": []}
    excluded: set[str] = set()
    _nonlinear_stage(search, st, max_effects)
    _forward(search, st, excluded, max_effects)
    if _converge(search, st)[0] and len(st["kept"]) < max_effects:
        # the converged fit leaves another residual: a candidate may now be significant
        cands = _candidates(search, st["kept"] + sorted(excluded), st["blocks"], kept=st["kept"])
        if any(c["p"] < bonferroni(len(cands)) for c in cands):
            _forward(search, st, excluded, max_effects)
            _converge(search, st)
    st["excluded"] = excluded
    _backward(search, st, excluded)
    _alike_joint(search, st, excluded)
    st["last_candidates"] = _candidates(search, st["kept"], st["blocks"], kept=st["kept"])
    return st


def _backward_tests(search, st, J) -> list[dict]:
    """Each kept effect against the model with all the others refitted without it (from the joint fit, its
    fresh columns *J* as the first Jacobian): the cost the others leave beyond the joint fit's, against the
    first-order gain the effect's columns make beyond the others' on each null copy, F(k, k B) at ALPHA over
    the kept effects.  A refit stops once it can no longer bring the effect's gain below significance (so a
    real effect costs one evaluation).  An effect another kept one requires is not tested (it goes with it)."""
    kept, theta = st["kept"], np.asarray(st["theta"], float)
    blocks = _union_blocks(kept, search.cat)
    c_with = _half_cost(st["blocks"], blocks)
    idx_of, nulls_v = _param_index(search, kept), search.null_vecs(blocks)
    alpha = bonferroni(len(kept))
    required = {r for n in kept for r in search.cat[n].requires}
    jobs, stops, meta = [], [], []
    for n in kept:
        if n in required:
            continue
        idx = idx_of[n]
        rest = [i for i in range(len(theta)) if i not in idx]
        nulls = np.array([gain(J[:, rest], J[:, idx], e) for e in nulls_v])
        m, B = (float(np.mean(nulls)) if len(nulls) else 0.0), len(nulls)
        need = c_with + m * stats.f.isf(alpha, len(idx), len(idx) * B) if B and m > 0 else float("inf")
        others = [x for x in kept if x != n]
        jobs.append((others, theta[rest], None, blocks, BACKWARD_EVALS, J[:, rest]))
        stops.append(lambda lowest, need=need: lowest >= need)
        meta.append((n, idx, nulls, others))
    tests = []
    for (n, idx, nulls, others), (th, vals, blk, cost, _n, _J) in zip(meta, search.refit_many(jobs, stops=stops)):
        F, p = p_value(cost - c_with, nulls, len(idx))
        tests.append({"effect": n, "delta": float(cost - c_with), "null_mean": float(np.mean(nulls)), "F": F,
                      "p": p, "level": alpha, "others": others, "fit": (th, vals, blk)})
    return tests


def _backward(search, st, excluded: set) -> None:
    """Backward elimination once the forward search ends: every kept effect is tested against the model with
    ALL the others refitted (:func:`_backward_tests`, the same null copies), not only at the step it entered;
    the least significant one that fails is dropped, the rest refitted, and the test made again.  The tests
    of the effects that stay are kept for the report (why each stayed)."""
    st["stays"] = {}
    while len(st["kept"]) > 1:
        _moved, J = _converge(search, st)
        tests = _backward_tests(search, st, J)
        st["stays"] = {t["effect"]: t for t in tests}
        out = [t for t in tests if not t["p"] < t["level"]]
        if not out:
            return
        _drop_backward(st, max(out, key=lambda t: t["p"]), excluded)
    st["stays"] = {}


def _drop_backward(st, t, excluded: set) -> None:
    n = t["effect"]
    excluded.add(n)
    st["kept"], (st["theta"], st["vals"], st["blocks"]) = list(t["others"]), t["fit"]
    st["history"] = [h for h in st["history"] if h["effect"] != n]
    # a look-alike pair stays named while one of it is kept (the data do not tell them apart)
    st["confounded"] = [c for c in st["confounded"] if n not in (c[0], c[1]) or
                        (c[1] if n == c[0] else c[0]) in st["kept"]]
    st["dropped"].append({"effect": n, "F": t["F"], "p": t["p"], "reason": (
        f"dropped in the final backward elimination: with {', '.join(t['others'])} refitted without it the model "
        f"leaves {t['delta']:.3g} more of the cost, the nominal model's own copies {t['null_mean']:.3g} on average "
        f"(F = {t['F']:.3g}, p = {t['p']:.2g}, level {t['level']:.2g})")})


def _alike_joint(search, st, excluded: set) -> None:
    """Honest intervals for look-alikes: each kept effect named alike with a candidate is fitted jointly with
    it.  The joint fit's marginal intervals (its fresh columns against the null copies) are kept for both; the
    candidate then enters the model if it beats the kept model against the null (its gain beyond the others'
    columns on the copies), and the backward elimination decides whether both stay (together they beat each
    alone) or which one goes.  The one that stays alone reports the joint marginal interval, which allows for
    the other (an interval conditional on the other being absent is too narrow)."""
    st.setdefault("joint", {})
    for best, rival, _c in list(st["confounded"]):
        if best not in st["kept"] or rival in st["kept"] or best in st["joint"]:
            continue
        kept = list(st["kept"])
        names = kept + [rival]
        blocks = _union_blocks(names, search.cat)
        c0 = _half_cost(st["blocks"], blocks)
        th0 = np.concatenate([st["theta"], [q.off for q in search.cat[rival].params]])
        th, vals, blk, cost, n_eval, _J = search.refit(names, th0, st["blocks"], blocks)
        J, (vals, blk) = search.jacobian_at(names, th, blocks)
        lo, hi, _se = intervals(J, th, search.null_vecs(blocks))
        idx_of = _param_index(search, names)
        for n, other in ((best, rival), (rival, best)):
            st["joint"][n] = {"with": other, "params": {q.name: float(th[i]) for i, q in
                                                        zip(idx_of[n], search.cat[n].params)},
                              "ci": {q.name: [float(lo[i]), float(hi[i])] for i, q in
                                     zip(idx_of[n], search.cat[n].params)}}
        k0 = len(st["theta"])
        nulls = np.array([gain(J[:, :k0], J[:, k0:], e) for e in search.null_vecs(blocks)])
        F, p = p_value(c0 - cost, nulls, len(search.cat[rival].params))
        alpha = bonferroni(len(names))
        st["joint"][best]["test"] = {"gain": float(c0 - cost), "null_mean": float(np.mean(nulls)), "F": F, "p": p,
                                     "level": alpha}
        if not p < alpha:
            continue
        cand = {"effect": rival, "null": nulls, "obs": float(c0 - cost), "F_obs": F, "p_obs": p, "c0": c0,
                "fit": (th, vals, blk), "n_eval": n_eval}
        st["history"].append({"effect": rival, "before": st["vals"], "cand": cand, "rivals": [best],
                              "before_blocks": st["blocks"]})
        st["kept"], st["theta"], st["vals"], st["blocks"] = names, th, vals, blk
        _backward(search, st, excluded)
        if best in st["kept"] and rival in st["kept"]:  # told apart: no run to recommend for them
            st["confounded"] = [c for c in st["confounded"] if {c[0], c[1]} != {best, rival}]


def _nonlinear_order(search) -> list[str]:
    """The effects whose "off" is another law (``Effect.linear`` False, the soil's), those they require first."""
    names = [n for n in search.names if not search.cat[n].linear]
    return sorted(names, key=lambda n: len(search.cat[n].requires))


def _screen_record(n, c0, cost, why) -> dict:
    nan = float("nan")
    return {"effect": n, "gain_predicted": nan, "gain_fitted": c0 - cost, "null_gain_mean": nan, "null_gains": [],
            "F": nan, "p": nan, "level": nan, "screen": why}


def _fit_nonlinear(search, st, n, blocks, th0, c0) -> dict:
    """The candidate record of the nonlinear effect *n* fitted with the kept effects from *th0*: Gauss-Newton
    from finite-difference columns at the start, its gain against the null copies projected on fresh columns
    at the fit (which become the effect's columns, :meth:`Search.set_columns`)."""
    names = st["kept"] + [n]
    search.set_columns(names, th0, only=n)  # the kept effects' columns stand as they are
    th, _v, _b, _cost, n_eval, _J = search.refit(names, th0, None, blocks)
    search.set_columns(names, th, only=n)
    J = search.X(names, blocks)
    vals, blk = search.evaluation(names, th)
    k0 = len(st["theta"])
    Xk, Xn = J[:, :k0], J[:, k0:]
    nulls = np.array([gain(Xk, Xn, e) for e in search.null_vecs(blocks)])
    cost = 0.5 * float(np.sum(vec(blk, blocks) ** 2))
    F, p = p_value(c0 - cost, nulls, Xn.shape[1])
    return {"effect": n, "blocks": blocks, "pred": c0 - cost, "null": nulls, "F": F, "p": p, "k": Xn.shape[1],
            "c0": c0, "obs": c0 - cost, "F_obs": F, "p_obs": p, "fit": (th, vals, blk), "J": J, "n_eval": n_eval,
            "pred_params": {q.name: float(th[k0 + i]) for i, q in enumerate(search.cat[n].params)}}


def _nonlinear_stage(search, st, max_effects: int) -> None:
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
    order = [n for n in _nonlinear_order(search) if len(st["kept"]) < max_effects]
    if not order:
        return
    alpha = bonferroni(len(order))
    records = []
    for n in order:
        cls = search.cat[n]
        missing = [r for r in cls.requires if r not in st["kept"]]
        if missing:
            st["dropped"].append({"effect": n, "F": float("nan"), "p": float("nan"), "reason": (
                f"not fitted: it needs {', '.join(missing)} in the model first")})
            continue
        names = st["kept"] + [n]
        blocks = _union_blocks(names, search.cat)
        y = vec(st["blocks"], blocks)
        c0 = 0.5 * float(y @ y)
        th0 = np.concatenate([st["theta"], [q.off if q.start is None else q.start for q in cls.params]])
        # the screen: only for an effect that needs none before it (one that does is fitted once those are in)
        start_cost = search.cost_of(names, th0, blocks) if not cls.requires else float("-inf")
        if not start_cost < c0:
            why = (f"not fitted: at its start ({', '.join(f'{q.name} {q.start:g} {q.unit}' for q in cls.params)}) "
                   f"it leaves {start_cost:.4g} of the cost, more than the model without it ({c0:.4g})")
            records.append(_screen_record(n, c0, start_cost, why))
            st["dropped"].append({"effect": n, "F": float("nan"), "p": float("nan"), "reason": why})
            continue
        c = _fit_nonlinear(search, st, n, blocks, th0, c0)
        records.append(_step_record(c, alpha))
        if not c["p"] < alpha:
            st["dropped"].append({"effect": n, "F": c["F"], "p": c["p"], "reason": (
                f"not kept: fitted from its start it removes {c['obs']:.3g} of the cost, the nominal model's own "
                f"copies {float(np.mean(c['null'])):.3g} on average (F = {c['F']:.3g}, p = {c['p']:.2g}, "
                f"level {alpha:.2g})")})
            continue
        st["history"].append({"effect": n, "before": st["vals"], "cand": c, "rivals": [],
                              "before_blocks": st["blocks"]})
        st["kept"] = names
        st["theta"], (_th, st["vals"], st["blocks"]) = c["fit"][0], c["fit"]
    st["steps"].append({"step": len(st["steps"]) + 1, "stage": "nonlinear", "candidates": records,
                        "chosen": ", ".join(n for n in order if n in st["kept"]) or None})


def _fit_step(search, st, cands, alpha) -> tuple[list, dict, bool]:
    """The step's refits: the best candidate by prediction (and its look-alike runner-up), then, while none is
    significant by its fit, the next ones significant by prediction (at most FALLBACKS): (top, best, ok)."""
    top = _refit_top(search, st["kept"], st["theta"], st["blocks"], cands, alpha)
    best, ok = _best(top, alpha)
    for c in [c for c in cands if c not in top and c["p"] < alpha][:FALLBACKS]:
        if ok:
            break
        # the prediction is linear: a strongly nonlinear effect can fit better than predicted, or worse
        top += _refit_top(search, st["kept"], st["theta"], st["blocks"], [c], alpha)
        best, ok = _best(top, alpha)
    return top, best, ok


def _disagrees(c) -> bool:
    """Whether a candidate's fitted gain is off its linear prediction by more than the factor LINEARITY."""
    pred, obs = c.get("pred"), c.get("obs")
    if obs is None or not np.isfinite(obs) or obs <= 0:
        return False
    return not (pred > 0 and 1.0 / LINEARITY <= obs / pred <= LINEARITY)


def _relinearise(search, st) -> bool:
    """The candidates' columns taken at the model as it is (:meth:`Search.relinearise`), once for each set of
    kept effects (the nominal model's columns are at off already); whether it did."""
    key = tuple(st["kept"])
    if st.get("fresh", ()) == key:
        return False
    st["fresh"] = key
    search.relinearise(st["kept"], st["theta"], search.names)
    st.setdefault("relinearised", []).append(list(key))
    return True


def _forward(search, st, excluded: set, max_effects: int) -> None:
    """Forward steps from the model in *st* until no candidate's refit beats the null (or *max_effects*).

    The candidates are ranked by the linear prediction from their columns.  Where it is unreliable -- the chosen
    effect's fitted gain off its prediction by more than LINEARITY, or none significant while the model leaves
    more than UNEXPLAINED times the null -- the columns are taken again at the model as it is and the step is
    made again; where the prediction still disagrees, more candidates are fitted and the best by its *fitted*
    gain is chosen."""
    blocks_all = tuple(sorted({b for bb in search.base_blocks for b in bb}))
    while len(st["kept"]) < max_effects and len(st["steps"]) < 2 * max_effects + 2:
        cands = _candidates(search, st["kept"] + sorted(excluded), st["blocks"], kept=st["kept"])
        if not cands:
            break
        alpha = bonferroni(len(cands))
        top, best, ok = _fit_step(search, st, cands, alpha)
        unreliable = _disagrees(best) if ok else _residual_ratio(search, st, blocks_all) > UNEXPLAINED
        if unreliable and _relinearise(search, st):
            continue  # the step again, its predictions from columns at this model
        if ok and _disagrees(best):
            more = [c for c in cands if c not in top and c["p"] < alpha][:FALLBACKS]
            for c in more:
                top += _refit_top(search, st["kept"], st["theta"], st["blocks"], [c], alpha)
            best, ok = _best(top, alpha)
        fitted = [c for c in top if c["fit"][1] is not None]
        st["steps"].append({"step": len(st["steps"]) + 1, "candidates": [_step_record(c, alpha) for c in cands],
                            "chosen": best["effect"] if ok else None,
                            "columns": "at the model" if st.get("fresh", ()) == tuple(st["kept"]) else "at off"})
        if not ok:
            break
        _add(search, st, best, fitted, alpha, excluded)


def _add(search, st, best, fitted, alpha, excluded: set) -> None:
    """Add the step's chosen effect, then the backward check: the least resolved kept effect (Wald, against the
    null copies) is dropped if it is not resolved.  When that is the chosen one, the model goes back to the one
    before it, at the kept effects' values from the joint refit where those leave less (the refit's gain was
    theirs: a refit of the model as it was would have found it)."""
    rivals = [c["effect"] for c in fitted if c is not best and c["p_obs"] < alpha and _alike(best, c, alpha)]
    if rivals:
        st["confounded"].append((best["effect"], rivals[0], [c for c in fitted if c["effect"] == rivals[0]][0]))
    search.stop_speculation()  # the model changes: the columns of the one before are not needed
    st["history"].append({"effect": best["effect"], "before": st["vals"], "cand": best, "rivals": rivals,
                          "before_blocks": st["blocks"]})
    before = (list(st["kept"]), st["theta"], st["vals"], st["blocks"])
    st["kept"].append(best["effect"])
    st["theta"], st["vals"], st["blocks"] = best["fit"]
    blocks = _union_blocks(st["kept"], search.cat)
    weak = _weakest(search, st["kept"], st["theta"], best["J"], blocks, bonferroni(len(st["kept"])))
    if weak is None:
        return
    excluded.add(weak[0])
    st["steps"][-1]["dropped"] = weak[0]
    if weak[0] != best["effect"]:
        _drop(search, st, weak, blocks)
        return
    st["kept"], st["theta"], st["vals"], st["blocks"] = before
    st["history"].pop()
    st["dropped"].append({"effect": weak[0], "F": weak[2], "p": weak[1], "reason": (
        f"not kept: fitted jointly with {', '.join(before[0]) or 'nothing'} its parameter is not resolved "
        f"from off (Wald F = {weak[2]:.3g} against the null copies, p = {weak[1]:.2g})")})
    if before[0]:
        kb = _union_blocks(before[0], search.cat)
        th = np.asarray(best["fit"][0], float)[:len(before[1])]
        vals, blk = search.evaluation(before[0], th)
        if _half_cost(blk, kb) < _half_cost(before[3], kb):
            st["theta"], st["vals"], st["blocks"] = th, vals, blk


def _converge(search, st) -> tuple[bool, np.ndarray | None]:
    """The kept effects' fit made a converged one (:meth:`Search.converged_fit`): whether it moved, and the
    fresh columns at it (None with nothing kept)."""
    if not st["kept"]:
        return False, None
    theta = st["theta"]
    st["theta"], J, (st["vals"], st["blocks"]) = search.converged_fit(
        st["kept"], theta, _union_blocks(st["kept"], search.cat))
    return not np.array_equal(theta, st["theta"]), J


def _kept_entries(search, st, base_cost_all, blocks_all) -> tuple[list, dict]:
    """Ranking entries of the kept effects (selection order) with their joint fit and intervals."""
    cat, kept = search.cat, st["kept"]
    if not kept:
        return [], {}
    blocks = _union_blocks(kept, cat)
    moved, J = _converge(search, st)  # a stand-in taken out since: the rest's refit
    vals = st["vals"]
    if moved:  # the others' predictions on what the converged fit leaves
        st["last_candidates"] = _candidates(search, kept, st["blocks"], kept=kept)
    lo, hi, se = intervals(J, st["theta"], search.null_vecs(blocks))
    entries, k = [], 0
    for h in st["history"]:
        cls, c = cat[h["effect"]], h["cand"]
        key = METRIC_KEYS[cls.metric]
        b, f = _mean_metric(h["before"], key), _mean_metric(c["fit"][1], key)
        imp = float(1.0 - f / b) if b and np.isfinite(b) and np.isfinite(f) and b > 0 else 0.0
        after_all = _half_cost(c["fit"][2], blocks_all)
        before_all = _half_cost(h["before_blocks"], blocks_all)
        j0 = kept.index(h["effect"])
        k = sum(len(cat[n].params) for n in kept[:j0])
        ps = cls.params
        params = {p.name: float(st["theta"][k + i]) for i, p in enumerate(ps)}
        ci = {p.name: [float(lo[k + i]), float(hi[k + i])] for i, p in enumerate(ps)}
        sig = {p.name: float(abs(st["theta"][k + i] - p.off) / se[k + i]) if se[k + i] > 0 else float("inf")
               for i, p in enumerate(ps)}
        nm = float(np.mean(c["null"])) if len(c["null"]) else float("nan")
        ev = (_evidence(cls, h["before"], c["fit"][1], imp) + f"; it removes {c['obs']:.3g} of the cost, the nominal "
              f"model's own copies {nm:.3g} on average (F = {c['F_obs']:.3g}, p = {c['p_obs']:.2g})")
        ev += _why_kept(st, h, kept)
        ci, how = _alike_ci(st, h["effect"], ci, kept)
        ev += f"; {how}" if how else ""
        entries.append({"effect": h["effect"], "params": params, "ci": ci, "param_sigmas": sig, "fitted": True,
                        "metric": cls.metric, "improvement": imp, "significant": True,
                        "score": float((before_all - after_all) / base_cost_all) if base_cost_all > 0 else 0.0,
                        "metrics": vals[0].metrics if len(vals) == 1 else [v.metrics for v in vals],
                        "F": c["F_obs"], "p_value": c["p_obs"], "gain": c["obs"], "null_gain_mean": nm,
                        "evaluations": c["n_eval"], "confounded_with": h["rivals"], "evidence": ev,
                        **({"ci_alike": how} if how else {})})
    return entries, {"vals": vals}


def _why_kept(st, h, kept) -> str:
    """Why a kept effect stayed: its final backward test, and how a look-alike was dealt with."""
    n, ev = h["effect"], ""
    t = st.get("stays", {}).get(n)
    if t is not None:
        ev += (f"; it stays: with {', '.join(t['others'])} refitted without it the model leaves {t['delta']:.3g} "
               f"more of the cost, the copies {t['null_mean']:.3g} on average (F = {t['F']:.3g}, p = {t['p']:.2g}, "
               f"level {t['level']:.2g})")
    j = st.get("joint", {}).get(n)
    if h["rivals"] and j is not None and j["with"] in kept:
        ev += (f"; {j['with']} was named alike, but the two together beat each alone against the null: both "
               "kept, with their joint intervals")
    elif h["rivals"]:
        ev += f"; {', '.join(h['rivals'])} explains it nearly as well: this data does not tell them apart"
    return ev


def _alike_ci(st, n, ci, kept) -> tuple[dict, str | None]:
    """The interval of an effect named alike with one that is not kept: its joint fit's marginal interval
    (which allows for the other), widened to hold the effect's own fit; and a sentence saying so."""
    j = st.get("joint", {}).get(n)
    if j is None or j["with"] in kept:
        return ci, None
    out = {k: [min(v[0], j["ci"][k][0]), max(v[1], j["ci"][k][1])] for k, v in ci.items()}
    vals = ", ".join(f"{k} {j['params'][k]:.3g}" for k in ci)
    return out, (f"the interval allows for {j['with']}: the marginal interval of the joint fit of both ({vals}), "
                 "joined with this fit's own, since the data do not tell the two apart")


def _other_entries(search, st, base_cost_all) -> list:
    """The effects left out: their predicted fit on what the kept effects leave, and why they are out."""
    out = []
    dropped = {d["effect"]: d["reason"] + "; " for d in st["dropped"]}
    for c in st["last_candidates"]:
        cls = search.cat[c["effect"]]
        share = c["pred"] / c["c0"] if c["c0"] > 0 else 0.0
        nm = float(np.mean(c["null"])) if len(c["null"]) else float("nan")
        out.append({"effect": c["effect"], "params": c["pred_params"],
                    "ci": {k: [float("nan"), float("nan")] for k in c["pred_params"]}, "param_sigmas": {},
                    "fitted": False, "metric": cls.metric, "improvement": float(share), "significant": False,
                    "score": float(c["pred"] / base_cost_all) if base_cost_all > 0 else 0.0, "metrics": {},
                    "F": c["F"], "p_value": c["p"], "gain": c["pred"], "null_gain_mean": nm, "evaluations": 0,
                    "confounded_with": [], "evidence": dropped.get(c["effect"], "") +
                    f"{cls.name} would remove {100 * share:.0f} % of what is left on its residuals "
                                f"(linear prediction), {c['pred']:.3g} against the copies' {nm:.3g}: "
                                f"F = {c['F']:.3g}, p = {c['p']:.2g}" +
                    (", not significant" if c["effect"] not in dropped else "")})
    listed = set(st["kept"]) | {e["effect"] for e in out}
    for d in st["dropped"]:  # the nonlinear effects (the soil's) screened out or not kept: fitted, not predicted
        if d["effect"] in listed or search.cat[d["effect"]].linear:
            continue
        listed.add(d["effect"])
        cls = search.cat[d["effect"]]
        out.append({"effect": d["effect"], "params": {}, "ci": {}, "param_sigmas": {}, "fitted": False,
                    "metric": cls.metric, "improvement": 0.0, "significant": False, "score": 0.0, "metrics": {},
                    "F": d["F"], "p_value": d["p"], "gain": float("nan"), "null_gain_mean": float("nan"),
                    "evaluations": 0, "confounded_with": [], "evidence": d["reason"]})
    return out


def diagnose(cases: list[BagCase], cfg, effects: list[str] | None = None, workers: int = 2, max_effects: int = 4,
             null_copies: int = NULL_COPIES, seed: int = 0, next_run: bool = True, cache=None) -> dict:
    """Forward-stepwise diagnosis of the bags against the nominal model's own null (module doc of
    :mod:`polibot_sim.diagnosis.stepwise`).  Returns the ranking (kept effects first, in the order they
    were added, then the rest), the steps, the null, what stays unexplained and the run to drive next.
    Simulations go through *cache* (a :class:`polibot_sim.cache.SimCache`; default the user's, see
    :func:`polibot_sim.cache.default_root`): the null copies, the baselines and the evaluations of a bag
    diagnosed before are reused; ``result["cache"]`` counts them."""
    from ..cache import SimCache
    from .search import Search
    cache = SimCache.default() if cache is None else cache
    base_effects = model_effects(cfg)
    names = effects or list(catalog())
    cat = catalog()
    skipped, usable = [], []
    for n in names:
        ok, why = applicable(cat[n], cases)
        (usable.append(n) if ok else skipped.append({"effect": n, "reason": why}))
    reused0, simulated0, spec0 = cache.reused, cache.simulated, cache.speculative  # the constructor simulates
    search = Search(cases, cfg, base_effects, usable, SIG, workers=workers, copies=null_copies, seed=seed,
                    cache=cache, starts=True)
    try:
        st = stepwise(search, max_effects)
        blocks_all = tuple(sorted({b for bb in search.base_blocks for b in bb}))
        _drop_stand_ins(search, st, blocks_all, max_effects=max_effects)
        base_all = _half_cost(search.base_blocks, blocks_all)
        kept, final = _kept_entries(search, st, base_all, blocks_all)
        final_vals = final.get("vals", search.base_vals)
        ranking = kept + _other_entries(search, st, base_all)
        unexplained = _unexplained(search, st, final_vals, blocks_all)
        rec = None
        if next_run and st["confounded"]:
            from .next_run import recommend
            rec = recommend(search, st)
    finally:
        search.close()
    for e in ranking:
        e["metrics"] = _strip(e["metrics"])
    base_vals = search.base_vals
    return {"baseline": _strip(base_vals[0].metrics if len(base_vals) == 1 else [v.metrics for v in base_vals]),
            "ranking": ranking, "not_applicable": skipped, "selected": st["kept"],
            "model": {"effects": [e.as_dict() for e in search.effects_at(st["kept"], st["theta"])],
                      "metrics": _strip(final_vals[0].metrics if len(final_vals) == 1
                                        else [v.metrics for v in final_vals])},
            "steps": st["steps"], "unexplained": unexplained, "next_run": rec,
            "null": {"copies": null_copies, "step_factors": list(STEP_FACTORS), "level": ALPHA,
                     "simulations": search.n_sim},
            "cache": {"reused": cache.reused - reused0, "simulated": cache.simulated - simulated0,
                      "speculative": cache.speculative - spec0,
                      "dir": None if cache.root is None else str(cache.root)},
            "threshold": {"level": ALPHA, "null_copies": null_copies, "test": "F(k, k B) on the null copies' gains, "
                          "Bonferroni over each step's candidates"},
            "_base_vals": base_vals, "_final_vals": final_vals}


def _param_index(search, names) -> dict[str, list[int]]:
    """Each effect's positions in the joint parameter vector of *names*."""
    out, k = {}, 0
    for n in names:
        out[n] = list(range(k, k + len(search.cat[n].params)))
        k += len(out[n])
    return out


def _stand_ins(search, st, alpha) -> list[dict]:
    """The kept effects whose parameters are not one constant over the run (:func:`stepwise.stability`):
    each split of the data in two, each effect, at *alpha* over all of them (Bonferroni)."""
    kept, idx_of = st["kept"], _param_index(search, st["kept"])
    blocks = _union_blocks(kept, search.cat)
    X, r, nulls = search.X(kept, blocks), vec(st["blocks"], blocks), search.null_vecs(blocks)
    masks = {split: split_masks(st["vals"], st["blocks"], blocks, split) for split in SPLITS}
    tests = []
    for n in kept:
        idx, ps = idx_of[n], search.cat[n].params
        for split, (m1, m2) in masks.items():
            t = stability(X[:, idx], r, nulls, m1, m2)
            if t is not None:
                tests.append({"effect": n, "split": split, "p": t[0], "parts": [
                    {q.name: float(st["theta"][i] + d[j]) for j, (i, q) in enumerate(zip(idx, ps))}
                    for d in (t[1], t[2])]})
    level = alpha / max(1, len(tests))
    worst = {}
    for t in tests:
        if t["p"] < level and (t["effect"] not in worst or t["p"] < worst[t["effect"]]["p"]):
            worst[t["effect"]] = {**t, "level": level}
    for n in kept:  # pinned at a bound: the residual asks for more than the effect can give, not for its value
        vals = [(q, float(st["theta"][i])) for i, q in zip(idx_of[n], search.cat[n].params)]
        at = [q.name for q, v in vals if min(v - q.lo, q.hi - v) <= 1e-6 * (q.hi - q.lo)]
        if at and n not in worst:
            worst[n] = {"effect": n, "split": None, "p": float("nan"), "level": level, "at_bound": at,
                        "parts": [{q.name: v for q, v in vals}]}
    return list(worst.values())


def _catalog_exhausted(search, st, blocks_all, max_effects: int) -> bool:
    """Whether the model still leaves more than UNEXPLAINED times the null once the candidates are judged on
    columns at the model as it is (:func:`_relinearise`; the forward search and the backward elimination made
    again where they were not)."""
    if not _residual_ratio(search, st, blocks_all) > UNEXPLAINED:
        return False
    if st["kept"] and _relinearise(search, st):
        excluded = st.setdefault("excluded", set())
        _forward(search, st, excluded, max_effects)
        _backward(search, st, excluded)
        st["last_candidates"] = _candidates(search, st["kept"], st["blocks"], kept=st["kept"])
    return bool(st["kept"]) and _residual_ratio(search, st, blocks_all) > UNEXPLAINED


def _drop_stand_ins(search, st, blocks_all, rounds: int = 3, max_effects: int = 4) -> None:
    """Take out the kept effects that are stand-ins (their fit differs between parts of the run: not the
    effect, only something it resembles on average) and refit the rest, until none is left or the residual is
    explained.  A split test says "stand-in" only where no other catalog effect is missing: while a large
    residual remains, a parameter that differs between the parts is as likely to mean another effect is
    missing, so the candidates are first judged on columns at the model as it is and any that is significant
    is added (:func:`_catalog_exhausted`); a model that then explains the bag keeps its effects."""
    st.setdefault("stand_ins", [])
    for _ in range(rounds):
        if not _catalog_exhausted(search, st, blocks_all, max_effects):
            return
        bad = _stand_ins(search, st, ALPHA)
        if not bad:
            return
        out = {b["effect"] for b in bad}
        st.setdefault("excluded", set()).update(out)
        idx_of = _param_index(search, st["kept"])
        keep = [i for n in st["kept"] if n not in out for i in idx_of[n]]
        names = [n for n in st["kept"] if n not in out]
        for b in bad:
            parts = [", ".join(f"{k} {v:.3g}" for k, v in part.items()) for part in b["parts"]]
            b["reason"] = ("a stand-in, not kept: " + (
                f"it fits, but not as one constant: on {b['split']} it asks for {parts[0]} and {parts[1]} (stability "
                f"p = {b['p']:.2g}, level {b['level']:.2g}), and no other catalog effect, judged on columns at this "
                "model, removes what is left" if b["split"] else
                f"its fit ({parts[0]}) is pinned at the bound of {', '.join(b['at_bound'])}: the residual asks for "
                "more than this effect can give, not for a value of it"))
            st["dropped"].append({"effect": b["effect"], "F": float("nan"), "p": b["p"], "reason": b["reason"]})
        st["stand_ins"] += bad
        st["history"] = [h for h in st["history"] if h["effect"] not in out]
        st["confounded"] = [c for c in st["confounded"] if c[0] in names and c[1] not in out]
        if names:
            th, vals, blk, _c, _n, _J = search.refit(names, st["theta"][keep], None, _union_blocks(names, search.cat))
        else:
            th, vals, blk = np.zeros(0), search.base_vals, search.base_blocks
        st["kept"], st["theta"], st["vals"], st["blocks"] = names, th, vals, blk
        st["last_candidates"] = _candidates(search, st["kept"], st["blocks"], kept=st["kept"])


def _null_costs(search, blocks_all) -> list[float]:
    return [0.5 * float(e @ e) for e in search.null_vecs(blocks_all)]


def _residual_ratio(search, st, blocks_all) -> float:
    """The model's cost on all blocks over the largest of the null copies' (the unexplained test)."""
    c_null = _null_costs(search, blocks_all)
    return _half_cost(st["blocks"], blocks_all) / max(c_null) if c_null else 0.0


def _unexplained(search, st, final_vals, blocks_all) -> dict | None:
    """What the best model leaves above what it leaves on copies of itself, with its signature."""
    c_final = _half_cost(st["blocks"], blocks_all)
    c_null = _null_costs(search, blocks_all)
    if not c_null:
        return None
    ratio = _residual_ratio(search, st, blocks_all)
    per_block = {b: _half_cost(st["blocks"], (b,)) / max(1e-12, np.mean([0.5 * float(e @ e) for e in
                                                                          search.null_vecs((b,))]))
                 for b in blocks_all}
    out = {"cost": c_final, "null_cost_max": max(c_null), "ratio": ratio, "by_block": per_block,
           "unexplained": bool(ratio > UNEXPLAINED)}
    if not out["unexplained"]:
        return out
    worst = max(per_block, key=per_block.get)
    out["signature"] = signature(final_vals[0], "head_err_deg" if worst.endswith("head") else "pos_err")
    stand = {b["effect"] for b in st.get("stand_ins", [])}
    best = max((c["pred"] / c["c0"] for c in st["last_candidates"] if c["c0"] > 0 and c["effect"] not in stand),
               default=0.0)
    out["best_remaining_share"] = best
    out["stand_ins"] = [{k: b.get(k) for k in ("effect", "split", "p", "parts", "level", "at_bound")}
                        for b in st.get("stand_ins", [])]
    out["text"] = (f"the model leaves {ratio:.1f}x the residual it leaves on copies of itself (worst: {worst}, "
                   f"{per_block[worst]:.1f}x); {out['signature']['text']}; no catalog effect removes more than "
                   f"{100 * best:.0f} % of it" + (f" as one constant ({', '.join(sorted(stand))} fit part of it "
                                                  "only with a parameter that changes over the run or sits at its "
                                                  "bound)" if stand else ""))
    return out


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


def _strip(m):
    if isinstance(m, list):
        return [_strip(x) for x in m]
    return {k: v for k, v in m.items() if k not in ("phases", "worst_windows_position")}


def fit_model(cases, cfg, names: list[str], base_effects=None, workers: int = 2, null_copies: int = NULL_COPIES,
              seed: int = 0, cache=None):
    """Joint fit of the named effects (Gauss-Newton from "off" on the blocks they drive, then converged as the
    diagnosis' final fit: :meth:`Search.converged_fit`) with intervals from the nominal model's own copies, as
    the stepwise diagnosis gives them.  Returns (effects, params, ci, sigmas, validations, cost, n_eval): cost
    is 0.5 |r|^2 on those blocks, n_eval the evaluations of the effects (each a simulation of every bag for a
    physical effect).  Simulations go through *cache* as in :func:`diagnose` (its counters say what was
    reused)."""
    from ..cache import SimCache
    from ..errors import UserError
    from .search import Search
    cat = catalog()
    for n in names:
        missing = [r for r in getattr(cat.get(n), "requires", ()) if r not in names]
        if missing:
            raise UserError(f"effect '{n}' is fitted only with {', '.join(missing)} (add --effect "
                            f"{' --effect '.join(missing)})")
    base_effects = model_effects(cfg) if base_effects is None else base_effects
    search = Search(cases, cfg, base_effects, names, SIG, workers=workers, copies=null_copies, seed=seed,
                    cache=SimCache.default() if cache is None else cache)
    try:
        cat = search.cat
        blocks = _union_blocks(names, cat)
        # from off; an effect whose off is another law (the soil) from its start, its columns taken there
        th0 = np.array([p.off if cat[n].linear or p.start is None else p.start for n in names
                        for p in cat[n].params], float)
        nonlinear = [n for n in names if not cat[n].linear]
        for n in nonlinear:
            search.set_columns(names, th0, only=n)
        th, vals, _blk, cost, n_eval, _J = search.refit(names, th0, None if nonlinear else search.base_blocks, blocks)
        n_seen = search.n_evaluations
        th, J, _at = search.converged_fit(names, th, blocks)
        vals, cost = _at[0], search.cost_at(names, th, blocks)
        n_eval += search.n_evaluations - n_seen  # the converged fit's evaluations (its columns included)
        lo, hi, se = intervals(J, th, search.null_vecs(blocks))
    finally:
        search.close()
    params, ci, sig, k = {}, {}, {}, 0
    for n in names:
        for p in cat[n].params:
            key = f"{n}.{p.name}" if len(names) > 1 else p.name
            params[key], ci[key] = float(th[k]), [float(lo[k]), float(hi[k])]
            sig[key] = float(abs(th[k] - p.off) / se[k]) if se[k] > 0 else float("inf")
            k += 1
    return search.effects_at(names, th), params, ci, sig, vals, cost, n_eval
