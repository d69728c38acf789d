"""The fitters of named effects: ``fit_model``, the joint fit the ``fit`` command uses (Gauss-Newton from "off",
then converged as the diagnosis' final fit, intervals from the nominal model's own copies), and ``fit_effects``
(coordinate-wise bounded searches), the earlier one-effect-at-a-time fitter, kept for the Coulomb track
(``track_ground.model: 0``) whose cost is jagged; with the residual vector the latter fits."""
from __future__ import annotations

import math

import numpy as np

from ..effects import catalog, changes_run
from ..validation.validate import model_effects, validate_data
from .costs import union_blocks
from .records import FitResult
from .search import with_measurement
from .settings import ALL_METRICS, NULL_COPIES, PARSIMONY, SIG, SIGMA_A, SIGMA_ATT, SIGMA_P, SIGMA_PSI, SIGMA_T
from .stepwise import intervals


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
                passes: int | None = None) -> FitResult:
    """Fit the named effects (coordinate-wise bounded searches); returns a :class:`.records.FitResult`."""
    base_effects = model_effects(cfg) if base_effects is None else base_effects
    cat = catalog()
    classes = [cat[n] for n in names]
    layout = [(cls, p) for cls in classes for p in cls.params]
    x = np.array([p.off for _, p in layout], dtype=float)
    n_eval = [0]
    last = {}
    grounds = [c.ground for c in cases]  # as the simulations meet them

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
        all_e = list(base_effects) + effs
        out = []
        for i, c in enumerate(cases):
            # the run itself changes with a physical effect, or a heading bias on a grade (changes_run)
            if baseline_traces is not None and not changes_run(effs, base_effects, grounds[i]):
                sim = with_measurement(baseline_traces[i], effs)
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
    return FitResult(build(x), params, ci, sig, vals, cost, n_eval[0])


def fit_model(cases, cfg, names: list[str], base_effects=None, workers: int = 2, null_copies: int = NULL_COPIES,
              seed: int = 0, cache=None) -> FitResult:
    """Joint fit of the named effects (Gauss-Newton from "off" on the blocks they drive, then converged as the
    diagnosis' final fit: :meth:`Search.converged_fit`) with intervals from the nominal model's own copies, as
    the stepwise diagnosis gives them.  Returns a :class:`.records.FitResult`: its cost is 0.5 |r|^2 on those
    blocks, its n_eval the evaluations of the effects (each a simulation of every bag for a physical effect).
    Simulations go through *cache* as in :func:`diagnose` (its counters say what was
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
        blocks = union_blocks(names, cat)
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
        lo, hi, se = intervals(J, th, search.null_vecs_at(names, th, blocks))
    finally:
        search.close()
    params, ci, sig, k = {}, {}, {}, 0
    for n in names:
        for p in cat[n].params:
            key = f"{n}.{p.name}" if len(names) > 1 else p.name
            params[key], ci[key] = float(th[k]), [float(lo[k]), float(hi[k])]
            sig[key] = float(abs(th[k] - p.off) / se[k]) if se[k] > 0 else float("inf")
            k += 1
    return FitResult(search.effects_at(names, th), params, ci, sig, vals, cost, n_eval)
