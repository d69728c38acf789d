"""Find the missing physics: fit each catalog effect to the validation residuals and rank them.

Each effect's parameters are fitted, one at a time (coordinate-wise), by a bounded derivative-free search
on the weighted least-squares cost of the residuals of the metrics it drives (``Effect.fit_on``, by
default ``Effect.metric``), over every bag given:

* position: measured - simulated antenna / sigma_p,
* heading (wrapped) / sigma_psi,
* attitude: IMU pitch and roll / sigma_att,
* the summed motor torque on straight driving, Eq. (11) / sigma_T (where the bag has /battery),
* the RMS of the filtered vertical acceleration, simulated - measured / sigma_a (strips, bump).

Position and heading residuals come in two frames (``residual_vector``).  *World*: the accumulated errors
E, E_p and E_psi are made of.  *Segment*: the errors made within each manoeuvre segment, from its start
and in its body frame.  Physical effects are fitted in the segment frame: a skid-steered twin on Coulomb
friction reaches a pivot's end heading with a scatter of about a degree for a 1e-9 rad change of its
inputs (the pads chatter while the tracks slide), and the accumulated errors carry that jump to the end
of the run, so their cost is jagged in the parameters while the segment errors are smooth.  The search
(``_search_1d``) is a coarse grid, bisection of the best bracket and the vertex of a least-squares
parabola (``numpy.polyfit``) through the points nearest the best: the response-surface method, which
averages the cost's small-scale noise where gradient (``scipy.optimize.least_squares``) and Brent
(``scipy.optimize.minimize_scalar``) steps chase it.  A parameter leaves its starting value only if the
cost falls by more than both ``PARSIMONY`` (2 %) and twice the reduced chi-square.

Measurement effects re-use the baseline simulation (they change what the sensors read, not the motion);
physical effects re-simulate the bag for every evaluation.  Candidate fits run in parallel processes.

Each effect reports ``improvement``: the fraction of the baseline error removed on the metric the effect
drives (``Effect.metric``).  The ranking puts the significant effects first, ordered by ``score``: the
share of the baseline's whole normalised residual (every metric, both frames) that the fitted effect
removes -- a missing effect explains every metric it touches, a stand-in only its own.  **No false
discovery:** an effect is ``significant`` only if (1) it removes at least ``SIGNIFICANT_IMPROVEMENT``
(30 %) of the baseline error on its metric, (2) one of its fitted parameters lies more than
``SIGNIFICANT_SIGMA`` (3) standard errors from its "off" value (standard errors from the curvature of the
cost, sigma^2 (J^T J)^-1 in one dimension), and (3) the baseline error on that metric stands above the
noise floor (``NOISE_FLOOR``: about three times what the nominal model scores on a noise-only bag of
itself), since removing 80 % of an error that is itself noise is no discovery.  (1) asks for an
improvement a 1.5 cm GNSS noise and the IMU's noise cannot give on a correct model, (2) that the
parameter be resolved.
"""
from __future__ import annotations

import copy
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..effects import catalog
from ..validation.replay_sim import SimTrace, model_readings, simulate_bag, terrain_for_bag
from ..validation.validate import model_effects, on_obstacles, validate_data

SIGMA_P = 0.05  # m: position residual scale (GNSS noise plus model tolerance)
SIGMA_PSI = math.radians(1.0)  # rad
SIGMA_T = 0.05  # N m, summed motor torque
SIGMA_ATT = 0.3  # deg, IMU pitch / roll (the attitude filter's noise, 0.005 rad)
SIGMA_A = 0.1  # m/s^2, vertical acceleration (IMU noise 0.02 plus the unmodelled high-frequency content)
SIGNIFICANT_IMPROVEMENT = 0.30
CONFOUNDED = 0.9  # a rival significant effect scoring this share of an effect's score is named beside it
PARSIMONY = 0.02  # a fitted parameter must cut its cost by this fraction to leave its starting value
SIGNIFICANT_SIGMA = 3.0
# (3) the baseline error on the effect's metric must stand above the noise floor: about 3x what the
# nominal model scores on a noise-only bag of itself (E 0.3 %, E_p 0.3 %, E_psi 0.5 deg, torque 15 %)
NOISE_FLOOR = {"E": 1.0, "E_p": 1.0, "E_psi": 1.5, "torque": 30.0, "vertical_acceleration": 20.0,
               "attitude": 1.2}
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
    t = copy.copy(trace)
    t.gps, t.yaw = model_readings([eff], trace.t, trace.gps, trace.yaw)
    return t


def applicable(effect_cls, cases) -> tuple[bool, str]:
    """Whether the bags can show the effect at all (its driven metric exists in them)."""
    terrains = [c.terrain or terrain_for_bag(c.name)[0] for c in cases]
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


def _one(args):
    name, cases, cfg, base_effects, traces = args
    cls = catalog()[name]
    ok, why = applicable(cls, cases)
    if not ok:
        return {"effect": name, "applicable": False, "reason": why}
    effs, params, ci, sig, vals, cost, n_eval = fit_effects(cases, cfg, [name], base_effects, traces,
                                                            max_eval=10 if cls.kind == "physical" else 20, passes=1)
    return {"effect": name, "applicable": True, "params": params, "ci": ci, "sigmas": sig,
            "metrics": [v.metrics for v in vals], "cost": cost, "n_eval": n_eval, "_vals": vals}


def diagnose(cases: list[BagCase], cfg, effects: list[str] | None = None, workers: int = 2) -> dict:
    base_effects = model_effects(cfg)
    traces = [simulate_bag(c.fd, cfg, base_effects, terrain=c.terrain, name=c.name) for c in cases]
    base_vals = [validate_data(c.fd, cfg, base_effects, name=c.name, terrain=c.terrain, sim=tr)
                 for c, tr in zip(cases, traces)]
    names = effects or list(catalog())
    jobs = [(n, cases, cfg, base_effects, traces) for n in names]
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            results = list(ex.map(_one, jobs))
    else:
        results = [_one(j) for j in jobs]
    ranking, skipped = [], []
    cat = catalog()
    base_cost = sum(float(np.sum(residual_vector(v, frame="both") ** 2)) for v in base_vals)
    for r in results:
        if not r.get("applicable"):
            skipped.append({"effect": r["effect"], "reason": r["reason"]})
            continue
        cls = cat[r["effect"]]
        key = METRIC_KEYS[cls.metric]
        b = _mean_metric(base_vals, key)
        f = _mean_metric(r["_vals"], key)
        imp = float(1.0 - f / b) if b and np.isfinite(b) and np.isfinite(f) and b > 0 else 0.0
        resolved = any(s > SIGNIFICANT_SIGMA for s in r["sigmas"].values())  # one parameter resolved is enough
        above_noise = bool(np.isfinite(b) and b > NOISE_FLOOR[cls.metric])
        sig = bool(imp >= SIGNIFICANT_IMPROVEMENT and resolved and above_noise)
        # ranking score: the share of the baseline's whole normalised residual (all metrics) removed; an
        # effect that is really missing explains every metric it touches, a stand-in only its own
        c_all = sum(float(np.sum(residual_vector(v, frame="both") ** 2)) for v in r["_vals"])
        score = float(1.0 - c_all / base_cost) if base_cost > 0 else 0.0
        ranking.append({"effect": r["effect"], "params": r["params"], "ci": r["ci"], "score": score,
                        "metrics": r["metrics"][0] if len(r["metrics"]) == 1 else r["metrics"],
                        "metric": cls.metric, "improvement": imp, "significant": sig,
                        "param_sigmas": r["sigmas"], "evaluations": r["n_eval"],
                        "evidence": _evidence(cls, base_vals, r["_vals"], imp)})
    ranking.sort(key=lambda e: (not e["significant"], -e["score"]))
    # confounding: another significant effect that explains the residual nearly as well (90 % of the score)
    # is named beside it -- the bag cannot tell the two apart, and a different manoeuvre must
    sig_effects = [e for e in ranking if e["significant"]]
    for e in sig_effects:
        rivals = [o for o in sig_effects if o is not e and e["score"] > 0 and o["score"] >= CONFOUNDED * e["score"]]
        e["confounded_with"] = [o["effect"] for o in rivals]
        if rivals:
            e["evidence"] += "; " + ", ".join(
                f"{o['effect']} explains it {'as well or better' if o['score'] >= e['score'] else 'nearly as well'} "
                f"(score {o['score']:.2f} against {e['score']:.2f})" for o in rivals) \
                + ": this bag does not tell them apart"
    for e in ranking:
        e["metrics"] = _strip(e["metrics"])
    return {"baseline": _strip(base_vals[0].metrics if len(base_vals) == 1 else [v.metrics for v in base_vals]),
            "ranking": ranking, "not_applicable": skipped,
            "threshold": {"improvement": SIGNIFICANT_IMPROVEMENT, "param_sigma": SIGNIFICANT_SIGMA,
                          "noise_floor": NOISE_FLOOR},
            "_base_vals": base_vals}


def _strip(m):
    if isinstance(m, list):
        return [_strip(x) for x in m]
    return {k: v for k, v in m.items() if k not in ("phases", "worst_windows_position")}
