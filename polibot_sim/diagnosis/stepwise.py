"""Forward-stepwise diagnosis against a calibrated null (issue 12).

Residuals come in blocks (:func:`blocks_of`): position and heading in the world frame (the accumulated
errors) and in the segment frame (within each manoeuvre segment), attitude, the Eq. (11) torque and the
vertical-acceleration RMS, each divided by its scale.  An effect is judged on the blocks it drives.

* **Sensitivities.**  Each parameter's column ``g = (r(off + h) - r(off)) / h`` (one simulation for a
  physical effect, none for a measurement effect).  On the shear track the residual is a smooth function
  of the parameters, so these are derivatives, not noise.
* **The null.**  Residual copies ``eps_b`` of the nominal model against bags of itself
  (:mod:`polibot_sim.diagnosis.null`).  The improvement a fit gains on data the effect is absent from is,
  to first order, the squared projection of the residual on the effect's columns (with the effects already
  kept: their columns are projected out first).  For Gaussian residuals, however correlated in time, that
  is ``s chi2_k``; the ratio of the observed improvement to the mean of the B copies' then follows
  ``F(k, k B)``.  An effect is significant when that p-value is below ``ALPHA`` divided by the number of
  candidates at the step (Bonferroni).
* **Stepwise.**  At each step every remaining effect's improvement is predicted from the current residual
  and the columns; the best two are refitted jointly with the effects already kept (Gauss-Newton with the
  columns as its Jacobian and Broyden's update), and the better is kept if its *fitted* improvement beats
  the null.  The search stops when none does, or at ``max_effects``.
* **Intervals.**  The fitted parameters' sampling error is the linearised estimator applied to residual
  copies of the *fitted* model (:meth:`.search.Search.null_vecs_at`), ``(J^T J)^-1 J^T eps_b``; the 95 %
  interval is the estimate +- t(0.975, B) times its RMS.
"""
from __future__ import annotations

import numpy as np
from scipy import optimize, stats

from ..errors import UserError

ALPHA = 0.05  # family-wise level of each step's test (Bonferroni over the candidates)
BLOCKS = ("world_pos", "world_head", "seg_pos", "seg_head", "attitude", "torque", "vacc")


def blocks_of(v, sig) -> dict[str, np.ndarray]:
    """The validation's residual blocks, each divided by its scale in *sig* (a dict: p, psi, att, T, a)."""
    r = v.residuals
    b = {"world_pos": np.concatenate([r["dx"], r["dy"]]) / sig["p"],
         "world_head": np.radians(r["head_err_deg"]) / sig["psi"],
         "seg_pos": np.concatenate([r["seg_fwd"], r["seg_lat"]]) / sig["p"],
         "seg_head": np.radians(r["seg_head_deg"]) / sig["psi"]}
    if "att_err_deg" in r:
        b["attitude"] = np.asarray(r["att_err_deg"], float).ravel() / sig["att"]
    if "torque_err_fixed" in r:
        b["torque"] = np.asarray(r["torque_err_fixed"], float) / sig["T"]
    if "vertical_acc_rms_sim" in v.metrics:
        b["vacc"] = np.array([v.metrics["vertical_acc_rms_sim"] - v.metrics["vertical_acc_rms_mea"]]) / sig["a"]
    return b


PHYSICAL_BLOCKS = ("seg_pos", "seg_head", "attitude", "torque", "vacc")


_BLOCK_OF = {"attitude": "attitude", "torque": "torque", "vertical_acceleration": "vacc"}  # metric -> its block


def signature_blocks(cls) -> tuple[str, ...]:
    """The blocks of an effect's physical signature (``Effect.must_show_on``; position and heading in the
    segment frame; the static pitch is rows of the attitude block, :func:`signature_rows`)."""
    names = {"E": "seg_pos", "E_p": "seg_pos", "E_psi": "seg_head", "static_pitch": "attitude", **_BLOCK_OF}
    return tuple(sorted({names[m] for m in getattr(cls, "must_show_on", ())}))


def signature_rows(cls, vals, blocks_per_case, names) -> np.ndarray:
    """A mask over ``vec(blocks_per_case, names)`` of the rows the effect's signature is in: every row, or for
    the static pitch the pitch rows of the attitude block while the robot does not turn (yaw rate within
    TURNING: stops and straights; a turn's lateral shear rolls and pitches the hull whatever the CoG); a bag
    whose attitude rows have no yaw rate to tell them by has none in it."""
    if "static_pitch" not in getattr(cls, "must_show_on", ()):
        return np.ones(len(vec(blocks_per_case, names)), bool)
    parts = []
    for v, b in zip(vals, blocks_per_case):
        lab = _row_labels(v)
        for n in sorted(names):
            if n not in b:
                continue
            rows = np.zeros(len(b[n]), bool)
            if n == "attitude" and n in lab and len(lab[n][1]) == len(b[n]):
                cols = np.asarray(v.residuals["att_err_deg"]).shape[1]  # (pitch, roll, ...) a sample, raveled
                rows = (np.arange(len(b[n])) % cols == 0) & (np.abs(lab[n][1]) <= TURNING)
            parts.append(rows)
    return np.concatenate(parts) if parts else np.zeros(0, bool)


def effect_blocks(cls) -> tuple[str, ...]:
    """The blocks an effect is judged on.  A physical effect changes the motion, so every signal of the motion:
    position and heading within each segment, attitude, torque and vertical acceleration (an effect that is
    really missing explains every signal it touches; the null is computed on the same blocks, so more blocks
    cost no false discoveries).  A measurement effect: the metrics it drives, in its frame."""
    if cls.kind == "physical":
        return PHYSICAL_BLOCKS
    drives = set(getattr(cls, "fit_on", ()) or (cls.metric,))
    frame = "world" if getattr(cls, "fit_frame", "segment") == "world" else "seg"
    out = []
    if drives & {"E", "E_p"}:
        out.append(f"{frame}_pos")
    if "E_psi" in drives:
        out.append(f"{frame}_head")
    out += [_BLOCK_OF[m] for m in ("attitude", "torque", "vertical_acceleration") if m in drives]
    return tuple(out)


def vec(blocks_per_case: list[dict], names) -> np.ndarray:
    """One vector: the named blocks of every case (absent blocks are left out)."""
    parts = [b[n] for b in blocks_per_case for n in sorted(names) if n in b]
    return np.concatenate(parts) if parts else np.zeros(0)


def _proj_sq(X: np.ndarray, y: np.ndarray) -> float:
    """||P_X y||^2: the squared length of y's projection on the columns of X (0 for no columns)."""
    if X.shape[1] == 0:
        return 0.0
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    p = X @ coef
    return float(p @ p)


def gain(X_kept: np.ndarray, X_new: np.ndarray, y: np.ndarray) -> float:
    """The cost (0.5 r.r) a linear fit of the new columns removes from y beyond the kept columns."""
    return 0.5 * (_proj_sq(np.hstack([X_kept, X_new]), y) - _proj_sq(X_kept, y))


def p_value(delta_obs: float, null_gains: np.ndarray, k: int) -> tuple[float, float]:
    """(F, p): the observed improvement over the copies' mean, against F(k, k B)."""
    B = len(null_gains)
    m = float(np.mean(null_gains)) if B else float("nan")
    if not (B and m > 0):
        return float("inf"), 0.0 if delta_obs > 0 else 1.0
    F = (delta_obs / m)
    return float(F), float(stats.f.sf(F, k, k * B))


def intervals(J: np.ndarray, theta: np.ndarray, null_vecs: list[np.ndarray], level: float = 0.95):
    """(lo, hi, se) per parameter: the linearised estimator's spread over the null copies, t-scaled."""
    B = len(null_vecs)
    if B == 0 or J.shape[1] == 0:
        inf = np.full(len(theta), np.inf)
        return theta - inf, theta + inf, inf
    d = np.array([np.linalg.lstsq(J, e, rcond=None)[0] for e in null_vecs])  # (B, n)
    se = np.sqrt(np.mean(d ** 2, axis=0))  # about 0: the estimator is unbiased to first order
    t = float(stats.t.ppf(0.5 + level / 2, B))
    return theta - t * se, theta + t * se, se


def gauss_newton(evaluate, theta0, J0, lo, hi, r0=None, iters: int = 6, rtol: float = 2e-3,
                 max_eval: int | None = None, min_eval: int = 1, before_eval=None):
    """Bounded Gauss-Newton on 0.5 |r(theta)|^2 with J0 as the first Jacobian and Broyden's rank-one update.
    *evaluate* maps theta to r.  It stops when the last step gained less than *rtol* of the cost, or, from
    *min_eval* evaluations on (Broyden corrects one direction per evaluation: give it the number of
    parameters that moved most), when the next step is predicted to gain less than PREDICTED_RTOL * rtol
    (the linear model's gain in the bounds; each evaluation is a simulation of every bag), or after
    *max_eval* evaluations.  *before_eval(n_eval, cost, gain)*, when given, is called before each evaluation
    after the first with the linear model's gain over the whole box from the current point; True stops there.
    A step whose evaluation the model refuses (a UserError: a parameter set that maps onto a config out of its
    range) costs the step, as one that gains nothing does (it is halved), and not the fit; the start must
    evaluate.  Returns (theta, r, cost, n_eval, J)."""
    th = np.array(theta0, float)
    J = np.array(J0, float)
    r = evaluate(th) if r0 is None else r0
    n_eval = 0 if r0 is not None else 1
    c = 0.5 * float(r @ r)
    for _ in range(iters):
        step = optimize.lsq_linear(J, -r, bounds=(lo - th, hi - th)).x  # the linear model's best step in the box
        pred = predicted_gain(J, r, step)
        if n_eval >= max(1, min_eval) and pred < PREDICTED_RTOL * rtol * c:
            break
        for _half in range(3):
            th_new = np.clip(th + step, lo, hi)
            d = th_new - th
            if not np.any(d) or (max_eval is not None and n_eval >= max_eval):
                return th, r, c, n_eval, J
            if before_eval is not None and n_eval >= 1 and before_eval(n_eval, c, pred):
                return th, r, c, n_eval, J
            try:
                r_new = evaluate(th_new)
            except UserError:
                n_eval += 1
                step = 0.5 * step
                continue
            n_eval += 1
            J = J + np.outer((r_new - r) - J @ d, d) / float(d @ d)
            c_new = 0.5 * float(r_new @ r_new)
            if c_new < c:
                break
            step = 0.5 * step
        else:
            return th, r, c, n_eval, J
        done = (c - c_new) < rtol * c
        th, r, c = th_new, r_new, c_new
        if done:
            break
    return th, r, c, n_eval, J


PREDICTED_RTOL = 0.25  # a prediction is trusted to stop only well below rtol (a weakly determined parameter's
# last steps gain little cost and still move it: the suspension's damping factor 1.30 -> 1.04 for 0.2 %)


def predicted_gain(J: np.ndarray, r: np.ndarray, d: np.ndarray) -> float:
    """The cost the linear model r + J d says the step d removes."""
    r_new = r + J @ d
    return 0.5 * float(r @ r - r_new @ r_new)


def bonferroni(n_candidates: int) -> float:
    return ALPHA / max(1, n_candidates)


def wald(J: np.ndarray, theta: np.ndarray, off: np.ndarray, idx: list[int], null_vecs: list[np.ndarray]):
    """The cost a linear model gains from parameters *idx* leaving "off" given the others (the Wald
    statistic in cost units), and the same for the linearised estimator on each null copy."""
    C = np.linalg.pinv(J.T @ J)
    Ci = np.linalg.pinv(C[np.ix_(idx, idx)])
    d = (theta - off)[idx]
    obs = 0.5 * float(d @ Ci @ d)
    null = []
    for e in null_vecs:
        x = np.linalg.lstsq(J, e, rcond=None)[0][idx]
        null.append(0.5 * float(x @ Ci @ x))
    return obs, np.array(null)


def bounded_gain(X_kept: np.ndarray, X_new: np.ndarray, y: np.ndarray, params) -> tuple[float, dict]:
    """The linear prediction of a new effect's fit within its parameters' bounds: (gain, parameters).  The
    kept columns are projected out; the unconstrained optimum is clipped to the box."""
    if len(y) == 0:
        return 0.0, {q.name: q.off for q in params}
    if X_kept.shape[1]:
        Q, _ = np.linalg.qr(X_kept)
        y_p, X_p = y - Q @ (Q.T @ y), X_new - Q @ (Q.T @ X_new)
    else:
        y_p, X_p = y, X_new
    beta = np.linalg.lstsq(X_p, y_p, rcond=None)[0]  # y ~ X beta, i.e. theta - off = -beta
    dev = np.array([float(np.clip(q.off - b, q.lo, q.hi)) - q.off for q, b in zip(params, beta)])
    r = y_p + X_p @ dev
    return 0.5 * float(y_p @ y_p - r @ r), {q.name: q.off + float(d) for q, d in zip(params, dev)}


# ------------------------------------------------------------------ stability: a real effect is one constant
# A catalog effect that stands in for something outside the catalog fits the residual only on average: its
# parameter differs between the parts of the run (a left-turn gyro error fitted as a track asymmetry).  Each
# kept effect's parameters are re-estimated, to first order from the joint fit, on two parts of the data at a
# time; their difference is tested against the same difference on the null copies (Hotelling's T^2 with the
# copies' covariance, F(k, B - k + 1)).  Blocks without a per-sample time base (torque, vertical RMS) are in
# neither part.
SPLITS = {"the first and the second half of the run": lambda t, yr: (t < 0.5, t >= 0.5),
          "left and right turns": lambda t, yr: (yr > TURNING, yr < -TURNING)}
TURNING = 0.05  # rad/s: turning, for the split (3 deg/s; the heading-derived yaw rate's noise is ~0.01 rad/s)
SPLIT_INFO = 0.05  # a part must carry this share of the parameter's information (|X_part|^2 / |X|^2) to be used


def _row_labels(v) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(time as a fraction of the run, yaw rate) of every row of the blocks that have one (see blocks_of)."""
    r = v.residuals
    n = len(r["head_err_deg"])
    t, yr = np.linspace(0.0, 1.0, n), np.asarray(r["yaw_rate"], float)
    lab = {b: (np.concatenate([t, t]), np.concatenate([yr, yr])) for b in ("world_pos", "seg_pos")}
    lab.update({b: (t, yr) for b in ("world_head", "seg_head")})
    a = np.asarray(r.get("att_err_deg", []), float)
    if a.ndim == 2 and len(a) == n:
        lab["attitude"] = (np.repeat(t, a.shape[1]), np.repeat(yr, a.shape[1]))
    return lab


def split_masks(vals, blocks_per_case, names, split: str) -> tuple[np.ndarray, np.ndarray]:
    """The two parts of *split* as masks over ``vec(blocks_per_case, names)``."""
    m1, m2 = [], []
    for v, b in zip(vals, blocks_per_case):
        lab = _row_labels(v)
        for n in sorted(names):
            if n not in b:
                continue
            if n in lab and len(lab[n][0]) == len(b[n]):
                a, c = SPLITS[split](*lab[n])
            else:
                a = c = np.zeros(len(b[n]), bool)
            m1.append(a)
            m2.append(c)
    return (np.concatenate(m1), np.concatenate(m2)) if m1 else (np.zeros(0, bool), np.zeros(0, bool))


def stability(X: np.ndarray, r: np.ndarray, null_vecs: list[np.ndarray], m1, m2):
    """(p, d1, d2): the test that the parameters of columns X take one value on both parts (*d1*, *d2*: the
    first-order corrections to the joint fit that each part alone asks for), or None when a part does not
    determine them."""
    k, B = X.shape[1], len(null_vecs)
    info = np.sum(X ** 2, axis=0)
    if k == 0 or B <= k or not np.all(info > 0) or \
            min(float(np.min(np.sum(X[m] ** 2, axis=0) / info)) for m in (m1, m2)) < SPLIT_INFO:
        return None

    def est(y, m):
        return np.linalg.lstsq(X[m], -y[m], rcond=None)[0]

    d1, d2 = est(r, m1), est(r, m2)
    D = np.array([est(e, m1) - est(e, m2) for e in null_vecs])
    delta = d1 - d2
    T2 = float(delta @ np.linalg.pinv(D.T @ D / B) @ delta)
    return float(stats.f.sf(T2 * (B - k + 1) / (B * k), k, B - k + 1)), d1, d2
