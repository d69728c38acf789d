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

The ranking is by ``improvement``: the fraction of the baseline error removed
on the metric the effect drives (``Effect.metric``).  **No false discovery:**
an effect is ``significant`` only if (1) it removes at least
``SIGNIFICANT_IMPROVEMENT`` (30 %) of the baseline error on its metric *and*
(2) its fitted parameter lies more than ``SIGNIFICANT_SIGMA`` (3) standard
errors from its "off" value (standard errors from the fit's Jacobian,
sigma^2 (J^T J)^-1).  Noise alone moves a fit a little on every effect; (1)
asks for an improvement a 1.5 cm GNSS noise and the IMU's noise cannot give on
a correct model (E_p and E_psi of a noise-only bag are already near their
noise floor), (2) asks that the parameter be resolved.
"""
from __future__ import annotations

import copy
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..effects import catalog, make_effect
from ..validation import metrics as M
from ..validation.replay_sim import SimTrace, simulate_bag
from ..validation.validate import model_effects, validate_data

SIGMA_P = 0.05  # m: position residual scale (GNSS noise plus model tolerance)
SIGMA_PSI = math.radians(1.0)  # rad
SIGMA_T = 0.05  # N m, summed motor torque
SIGMA_A = 0.02  # m/s^2, vertical acceleration RMS
SIGNIFICANT_IMPROVEMENT = 0.30
SIGNIFICANT_SIGMA = 3.0
METRIC_KEYS = {"E": "E", "E_p": "E_p", "E_psi": "E_psi_deg", "torque": "torque_rms_error_pct",
               "vertical_acceleration": "vertical_acc_rms_error_pct"}


@dataclass
class BagCase:
    name: str
    fd: object
    terrain: str | None = None


def residual_vector(v) -> np.ndarray:
    r = [v.residuals["dx"] / SIGMA_P, v.residuals["dy"] / SIGMA_P,
         np.radians(v.residuals["head_err_deg"]) / SIGMA_PSI]
    if "torque_err" in v.residuals and np.isfinite(v.residuals["torque_err"]):
        n = max(1, len(v.t) // 4)  # weight: as many samples as a quarter of the positions
        r.append(np.full(n, v.residuals["torque_err"] / SIGMA_T))
    if "vertical_acc_rms_sim" in v.metrics:
        n = max(1, len(v.t) // 4)
        r.append(np.full(n, (v.metrics["vertical_acc_rms_sim"] - v.metrics["vertical_acc_rms_mea"]) / SIGMA_A))
    return np.concatenate([np.asarray(x, dtype=float).ravel() for x in r])


def _with_measurement(trace: SimTrace, eff, base_effects) -> SimTrace:
    from ..effects import apply_measurement
    t = copy.copy(trace)
    _, t.gps = apply_measurement([eff], "gps", trace.t, trace.gps, {"yaw": trace.yaw})
    _, t.yaw = apply_measurement([eff], "yaw", trace.t, trace.yaw)
    return t


def evaluate(cases, cfg, base_effects, eff, baseline_traces=None):
    """Validations of every bag with *eff* added to the model's effects."""
    out = []
    for i, c in enumerate(cases):
        effs = list(base_effects) + ([eff] if eff is not None else [])
        if eff is not None and eff.kind == "measurement" and baseline_traces is not None:
            sim = _with_measurement(baseline_traces[i], eff, base_effects)
            out.append(validate_data(c.fd, cfg, effs, name=c.name, terrain=c.terrain, sim=sim))
        else:
            out.append(validate_data(c.fd, cfg, effs, name=c.name, terrain=c.terrain))
    return out


def applicable(effect_cls, cases) -> tuple[bool, str]:
    """Whether the bags can show the effect at all (its driven metric exists in them)."""
    if effect_cls.metric == "vertical_acceleration" and not any(
            (c.terrain or "") in ("strips", "bump") or c.name.startswith(("strips", "bump")) for c in cases):
        return False, "no vertical excitation in these bags (flat runs): the shocks cannot be seen"
    if effect_cls.metric == "torque" and not all(getattr(c.fd, "battery", None) is not None for c in cases):
        return False, "no /battery in the bags: no torque estimate (Eq. 11)"
    return True, ""


def fit_effects(cases, cfg, names: list[str], base_effects=None, baseline_traces=None, max_nfev: int = 14):
    """Jointly fit the named effects; returns (effects, params, ci, validations, cost, n_eval)."""
    from scipy.optimize import least_squares

    base_effects = model_effects(cfg) if base_effects is None else base_effects
    cat = catalog()
    classes = [cat[n] for n in names]
    layout = [(cls, p) for cls in classes for p in cls.params]
    lo = np.array([p.lo for _, p in layout])
    hi = np.array([p.hi for _, p in layout])
    off = np.array([p.off for _, p in layout])
    span = hi - lo
    # start a little away from "off" (finite differences need the effect switched on)
    x0 = np.clip(off + 0.02 * span, lo, hi)
    scale = span
    n_eval = [0]

    def build(x):
        effs, k = [], 0
        for cls in classes:
            vals = {}
            for p in cls.params:
                vals[p.name] = float(x[k])
                k += 1
            effs.append(cls(**vals))
        return effs

    def fun(x):
        n_eval[0] += 1
        effs = build(x)
        vals = []
        for i, c in enumerate(cases):
            phys = [e for e in effs if e.kind == "physical"]
            meas = [e for e in effs if e.kind == "measurement"]
            all_e = list(base_effects) + effs
            if not phys and baseline_traces is not None:
                sim = baseline_traces[i]
                for e in meas:
                    sim = _with_measurement(sim, e, base_effects)
                v = validate_data(c.fd, cfg, all_e, name=c.name, terrain=c.terrain, sim=sim)
            else:
                v = validate_data(c.fd, cfg, all_e, name=c.name, terrain=c.terrain)
            vals.append(residual_vector(v))
        return np.concatenate(vals)

    res = least_squares(fun, x0, bounds=(lo, hi), x_scale=scale, diff_step=0.05, max_nfev=max_nfev,
                        method="trf")
    x = res.x
    J = res.jac
    dof = max(1, len(res.fun) - len(x))
    s2 = float(res.fun @ res.fun) / dof
    try:
        cov = np.linalg.pinv(J.T @ J) * s2
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        se = np.full(len(x), np.inf)
    effs = build(x)
    all_e = list(base_effects) + effs
    vals = []
    for i, c in enumerate(cases):
        phys = [e for e in effs if e.kind == "physical"]
        if not phys and baseline_traces is not None:
            sim = baseline_traces[i]
            for e in effs:
                sim = _with_measurement(sim, e, base_effects)
            vals.append(validate_data(c.fd, cfg, all_e, name=c.name, terrain=c.terrain, sim=sim))
        else:
            vals.append(validate_data(c.fd, cfg, all_e, name=c.name, terrain=c.terrain))
    params, ci, sig = {}, {}, {}
    for (cls, p), xv, sv in zip(layout, x, se):
        key = f"{cls.name}.{p.name}" if len(classes) > 1 else p.name
        params[key] = float(xv)
        ci[key] = [float(xv - 1.96 * sv), float(xv + 1.96 * sv)]
        sig[key] = float(abs(xv - p.off) / sv) if sv > 0 else float("inf")
    return effs, params, ci, sig, vals, float(res.cost), n_eval[0]


def _mean_metric(vals, key):
    xs = [v.metrics.get(key) for v in vals]
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.mean(xs)) if xs else float("nan")


def _evidence(eff_cls, base_vals, fit_vals, improvement) -> str:
    key = METRIC_KEYS[eff_cls.metric]
    phase_src = "heading_deg" if eff_cls.metric == "E_psi" else "position_m"
    ph = base_vals[0].metrics["phases"][phase_src]
    where = max(ph.items(), key=lambda kv: kv[1].get("share", 0.0)) if ph else None
    what = {"E_psi": "heading error", "E": "final position error", "E_p": "position error",
            "torque": "torque error", "vertical_acceleration": "vertical-acceleration RMS error"}[eff_cls.metric]
    s = ""
    if where is not None and eff_cls.metric in ("E_psi", "E", "E_p"):
        name = {"pivot": "turning on the spot", "straight": "driving straight", "curve": "curving",
                "stopped": "standing"}.get(where[0], where[0])
        s = f"{where[1].get('share', 0) * 100:.0f} % of the baseline {what} accrues while {name}; "
    return s + f"{eff_cls.name} removes {improvement * 100:.0f} % of the {what} ({key} " \
               f"{_mean_metric(base_vals, key):.3g} -> {_mean_metric(fit_vals, key):.3g})"


def _one(args):
    name, cases, cfg, base_effects, traces = args
    cls = catalog()[name]
    ok, why = applicable(cls, cases)
    if not ok:
        return {"effect": name, "applicable": False, "reason": why}
    effs, params, ci, sig, vals, cost, n_eval = fit_effects(cases, cfg, [name], base_effects, traces)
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
        sig = bool(imp >= SIGNIFICANT_IMPROVEMENT and resolved)
        ranking.append({"effect": r["effect"], "params": r["params"], "ci": r["ci"],
                        "metrics": r["metrics"][0] if len(r["metrics"]) == 1 else r["metrics"],
                        "metric": cls.metric, "improvement": imp, "significant": sig,
                        "param_sigmas": r["sigmas"], "evaluations": r["n_eval"],
                        "evidence": _evidence(cls, base_vals, r["_vals"], imp)})
    ranking.sort(key=lambda e: (-e["improvement"]))
    for e in ranking:
        e["metrics"] = _strip(e["metrics"])
    return {"baseline": _strip(base_vals[0].metrics if len(base_vals) == 1 else [v.metrics for v in base_vals]),
            "ranking": ranking, "not_applicable": skipped,
            "threshold": {"improvement": SIGNIFICANT_IMPROVEMENT, "param_sigma": SIGNIFICANT_SIGMA},
            "_base_vals": base_vals}


def _strip(m):
    if isinstance(m, list):
        return [_strip(x) for x in m]
    return {k: v for k, v in m.items() if k not in ("phases", "worst_windows_position")}
