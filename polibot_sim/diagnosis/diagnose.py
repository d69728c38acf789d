"""Find the missing physics: fit each catalog effect to the validation residuals and rank them.

For each effect, its parameters are fitted by bounded least squares
(``scipy.optimize.least_squares``) on the validation residual vector of every
bag given:

* position residuals (measured - simulated antenna, ENU x and y) / sigma_p,
* heading residuals (wrapped) / sigma_psi,
* the summed motor torque residual on straight driving / sigma_T (where the bag has /battery),
* the vertical-acceleration RMS difference / sigma_a (strips, bump).

Measurement effects re-use the baseline simulation (they change what the
sensors read, not the motion); physical effects re-simulate the bag for every
evaluation.  Candidate fits run in parallel processes.

Each effect reports ``improvement``: the fraction of the baseline error removed
on the metric the effect drives (``Effect.metric``).  The ranking puts the
significant effects first, ordered by ``score``: the share of the baseline's
whole normalised residual (every metric) that the fitted effect removes -- a
missing effect explains every metric it touches, a stand-in only its own.  **No false discovery:**
an effect is ``significant`` only if (1) it removes at least
``SIGNIFICANT_IMPROVEMENT`` (30 %) of the baseline error on its metric *and*
(2) its fitted parameter lies more than ``SIGNIFICANT_SIGMA`` (3) standard
errors from its "off" value (standard errors from the fit's Jacobian,
sigma^2 (J^T J)^-1).  Noise alone moves a fit a little on every effect; (1)
asks for an improvement a 1.5 cm GNSS noise and the IMU's noise cannot give on
a correct model, (2) asks that the parameter be resolved, and (3) the baseline
error on that metric must stand above the noise floor (``NOISE_FLOOR``: about
three times what the nominal model scores on a noise-only bag of itself), since
removing 80 % of an error that is itself noise is no discovery.
"""
from __future__ import annotations

import copy
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..effects import catalog
from ..validation.replay_sim import SimTrace, simulate_bag
from ..validation.validate import model_effects, validate_data

SIGMA_P = 0.05  # m: position residual scale (GNSS noise plus model tolerance)
SIGMA_PSI = math.radians(1.0)  # rad
SIGMA_T = 0.05  # N m, summed motor torque
SIGMA_A = 0.1  # m/s^2, vertical acceleration (IMU noise 0.02 plus the unmodelled high-frequency content)
SIGNIFICANT_IMPROVEMENT = 0.30
SIGNIFICANT_SIGMA = 3.0
# (3) the baseline error on the effect's metric must stand above the noise floor: about 3x what the
# nominal model scores on a noise-only bag of itself (E 0.3 %, E_p 0.3 %, E_psi 0.5 deg, torque 15 %)
NOISE_FLOOR = {"E": 1.0, "E_p": 1.0, "E_psi": 1.5, "torque": 30.0, "vertical_acceleration": 20.0}
METRIC_KEYS = {"E": "E", "E_p": "E_p", "E_psi": "E_psi_deg", "torque": "torque_rms_error_pct",
               "vertical_acceleration": "vertical_acc_rms_error_pct"}


@dataclass
class BagCase:
    name: str
    fd: object
    terrain: str | None = None


def residual_vector(v, metrics=("E", "E_p", "E_psi", "torque", "vertical_acceleration")) -> np.ndarray:
    """Normalised residuals of the metrics given (an effect is fitted on the metric it drives: the
    trajectory of a skid-steered robot on Coulomb friction is sensitive to small changes, so mixing in
    the residuals an effect does not drive only adds noise to its fit)."""
    m = set(metrics)
    r = []
    if m & {"E", "E_p"}:
        r += [v.residuals["dx"] / SIGMA_P, v.residuals["dy"] / SIGMA_P]
    if "E_psi" in m:
        r.append(np.radians(v.residuals["head_err_deg"]) / SIGMA_PSI)
    if "torque" in m and "torque_err_series" in v.residuals:
        r.append(v.residuals["torque_err_series"] / SIGMA_T)
    if "vertical_acceleration" in m and "az_err_series" in v.residuals:
        r.append(v.residuals["az_err_series"] / SIGMA_A)
    if not r:
        return np.zeros(1)
    return np.concatenate([np.asarray(x, dtype=float).ravel() for x in r])


def _with_measurement(trace: SimTrace, eff) -> SimTrace:
    from ..effects import apply_measurement
    t = copy.copy(trace)
    _, t.gps = apply_measurement([eff], "gps", trace.t, trace.gps, {"yaw": trace.yaw})
    _, t.yaw = apply_measurement([eff], "yaw", trace.t, trace.yaw)
    return t


def applicable(effect_cls, cases) -> tuple[bool, str]:
    """Whether the bags can show the effect at all (its driven metric exists in them)."""
    if effect_cls.metric == "vertical_acceleration" and not any(
            (c.terrain or "") in ("strips", "bump") or c.name.startswith(("strips", "bump")) for c in cases):
        return False, "no vertical excitation in these bags (flat runs): the shocks cannot be seen"
    if effect_cls.metric == "torque" and not all(getattr(c.fd, "battery", None) is not None for c in cases):
        return False, "no /battery in the bags: no torque estimate (Eq. 11)"
    return True, ""


def _search_1d(cost, lo: float, hi: float, off: float, x_other: float | None = None,
               max_eval: int = 12) -> tuple[float, float, list]:
    """Derivative-free bounded search: a coarse grid spreading out from "off" (geometric steps), then
    Brent's method in the best bracket.  The simulation's cost is not smooth in the parameters (Coulomb
    friction sticks and slips), so finite-difference gradients are unreliable here.  Returns
    (x_best, cost_best, [(x, cost), ...])."""
    from scipy.optimize import minimize_scalar

    span = hi - lo
    pts = {off}
    for f in (0.04, 0.12, 0.35, 1.0):
        for sgn in (-1.0, 1.0):
            x = off + sgn * f * span
            if lo <= x <= hi:
                pts.add(x)
    if len(pts) < 4:
        pts |= {lo, hi}
    seen: dict[float, float] = {}

    def c(x):
        x = float(min(max(x, lo), hi))
        if x not in seen:
            seen[x] = float(cost(x))
        return seen[x]

    for x in sorted(pts):
        c(x)
    xs = sorted(seen)
    i = int(np.argmin([seen[x] for x in xs]))
    a_, b_ = xs[max(i - 1, 0)], xs[min(i + 1, len(xs) - 1)]
    left = max_eval - len(seen)
    if left > 0 and b_ > a_:
        minimize_scalar(c, bounds=(a_, b_), method="bounded",
                        options={"maxiter": left, "xatol": 0.005 * span})
    xb = min(seen, key=seen.get)
    return xb, seen[xb], sorted(seen.items())


def _curvature_se(samples: list, xb: float, s2: float) -> float:
    """Standard error from a parabola through the three evaluations nearest the optimum:
    SSR(x) ~ SSR* + (x - x*)^2 / (2 var) ... i.e. var = 2 s^2 / SSR''."""
    if len(samples) < 3:
        return float("inf")
    xs = np.array([x for x, _ in samples])
    cs = np.array([c for _, c in samples])
    a2 = -1.0
    # the nearest three first; if noise bends that parabola the wrong way, widen to 5, then to all
    for k in (3, 5, len(xs)):
        order = np.argsort(np.abs(xs - xb))[:k]
        X, C = xs[order], cs[order]
        if len(X) < 3 or np.ptp(X) == 0:
            continue
        try:
            a2 = np.polyfit(X, C, 2)[0]
        except (np.linalg.LinAlgError, ValueError):
            continue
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

    drives = tuple({cls.metric for cls in classes})

    def cost_of(xv):
        n_eval[0] += 1
        r = np.concatenate([residual_vector(v, drives) for v in validations(xv)])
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
            xb, cb, samples = _search_1d(cj, p.lo, p.hi, float(x[j]) if sweep else p.off, max_eval=budget)
            x[j] = xb
            samples_by[j] = samples
    vals = validations(x)
    r = np.concatenate([residual_vector(v, drives) for v in vals])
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
            "torque": "torque error", "vertical_acceleration": "vertical-acceleration error"}[eff_cls.metric]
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
                                                            max_eval=8 if cls.kind == "physical" else 20, passes=1)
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
    base_cost = sum(float(np.sum(residual_vector(v) ** 2)) for v in base_vals)
    for r in results:
        if not r.get("applicable"):
            skipped.append({"effect": r["effect"], "reason": r["reason"]})
            continue
        cls = cat[r["effect"]]
        key = METRIC_KEYS[cls.metric]
        b = _mean_metric(base_vals, key)
        f = _mean_metric(r["_vals"], key)
        imp = float(1.0 - f / b) if b and np.isfinite(b) and np.isfinite(f) and b > 0 else 0.0
        resolved = all(s > SIGNIFICANT_SIGMA for s in r["sigmas"].values())
        above_noise = bool(np.isfinite(b) and b > NOISE_FLOOR[cls.metric])
        sig = bool(imp >= SIGNIFICANT_IMPROVEMENT and resolved and above_noise)
        # ranking score: the share of the baseline's whole normalised residual (all metrics) removed; an
        # effect that is really missing explains every metric it touches, a stand-in only its own
        c_all = sum(float(np.sum(residual_vector(v) ** 2)) for v in r["_vals"])
        score = float(1.0 - c_all / base_cost) if base_cost > 0 else 0.0
        ranking.append({"effect": r["effect"], "params": r["params"], "ci": r["ci"], "score": score,
                        "metrics": r["metrics"][0] if len(r["metrics"]) == 1 else r["metrics"],
                        "metric": cls.metric, "improvement": imp, "significant": sig,
                        "param_sigmas": r["sigmas"], "evaluations": r["n_eval"],
                        "evidence": _evidence(cls, base_vals, r["_vals"], imp)})
    ranking.sort(key=lambda e: (not e["significant"], -e["score"]))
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
