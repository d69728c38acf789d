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

The modules, along the records they pass (:mod:`.records`): :mod:`.forward` the stepwise search on a
:class:`.records.StepState`, :mod:`.candidates` a step's :class:`.records.Candidate` records, :mod:`.checks`
the stand-ins and what is left unexplained, :mod:`.ranking` the ranking's entries, :mod:`.fitting` the
fitters (a :class:`.records.FitResult`), :mod:`.settings` the scales and levels; this module the entry point,
:func:`diagnose` (a :class:`.records.DiagnosisResult`), and the names scripts import from here.
"""
from __future__ import annotations

from ..effects import catalog
from ..validation.validate import model_effects, on_obstacles
from .candidates import _alike, _best, _candidates, _excess, _moot, _never_significant
from .checks import _drop_stand_ins, _unexplained, growth_by_phase, signature
from .costs import all_blocks, half_cost
from .fitting import _search_1d, fit_effects, fit_model, residual_vector
from .forward import stepwise
from .null import STEP_FACTORS
from .ranking import _kept_entries, _other_entries
from .records import BagCase, Candidate, DiagnosisResult, FitResult, StepState
from .settings import (ALL_METRICS, BACKWARD_EVALS, FALLBACKS, LINEARITY, METRIC_KEYS, NULL_COPIES, PARSIMONY,
                       RUNNER_UP, RUNNER_UP_EVALS, SIG, SIGMA_A, SIGMA_ATT, SIGMA_P, SIGMA_PSI, SIGMA_T, UNEXPLAINED)
from .stepwise import ALPHA

__all__ = ["ALL_METRICS", "BACKWARD_EVALS", "FALLBACKS", "LINEARITY", "METRIC_KEYS", "NULL_COPIES", "PARSIMONY",
           "RUNNER_UP", "RUNNER_UP_EVALS", "SIG", "SIGMA_A", "SIGMA_ATT", "SIGMA_P", "SIGMA_PSI", "SIGMA_T",
           "UNEXPLAINED", "BagCase", "Candidate", "DiagnosisResult", "FitResult", "StepState", "applicable",
           "diagnose", "fit_effects", "fit_model", "growth_by_phase", "residual_vector", "signature", "stepwise",
           "_alike", "_best", "_candidates", "_excess", "_moot", "_never_significant", "_search_1d"]


def applicable(effect_cls, cases) -> tuple[bool, str]:
    """Whether the bags can show the effect at all (its driven metric exists in them)."""
    terrains = [c.ground for c in cases]
    if effect_cls.metric == "vertical_acceleration" and not any(t in ("strips", "bump") for t in terrains):
        return False, "no vertical excitation in these bags (flat runs): the shocks cannot be seen"
    if effect_cls.metric == "torque" and not all(getattr(c.fd, "battery", None) is not None for c in cases):
        return False, "no /battery in the bags: no torque estimate (Eq. 11)"
    if effect_cls.metric == "torque" and all(on_obstacles(t) for t in terrains):
        return False, "the Eq. (11) torque is compared on smooth ground only; over obstacles impacts dominate it"
    return True, ""


def diagnose(cases: list[BagCase], cfg, effects: list[str] | None = None, workers: int = 2, max_effects: int = 4,
             null_copies: int = NULL_COPIES, seed: int = 0, next_run: bool = True, cache=None) -> DiagnosisResult:
    """Forward-stepwise diagnosis of the bags against the nominal model's own null (module doc of
    :mod:`polibot_sim.diagnosis.stepwise`).  Returns the ranking (kept effects first, in the order they
    were added, then the rest), the steps, the null, what stays unexplained and the run to drive next.
    Simulations go through *cache* (a :class:`polibot_sim.cache.SimCache`; default the user's, see
    :func:`polibot_sim.cache.default_root`): the null copies, the baselines and the evaluations of a bag
    diagnosed before are reused; ``result.cache`` counts them."""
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
        blocks_all = all_blocks(search)
        _drop_stand_ins(search, st, blocks_all, max_effects=max_effects)
        base_all = half_cost(search.base_blocks, blocks_all)
        kept, final_vals = _kept_entries(search, st, base_all, blocks_all)
        final_vals = search.base_vals if final_vals is None else final_vals
        ranking = kept + _other_entries(search, st, base_all)
        unexplained = _unexplained(search, st, final_vals, blocks_all)
        rec = None
        if next_run and st.confounded:
            from .next_run import recommend
            rec = recommend(search, st)
    finally:
        search.close()
    for e in ranking:
        e["metrics"] = _strip(e["metrics"])
    base_vals = search.base_vals
    return DiagnosisResult(
        baseline=_strip(base_vals[0].metrics if len(base_vals) == 1 else [v.metrics for v in base_vals]),
        ranking=ranking, not_applicable=skipped, selected=st.kept,
        model={"effects": [e.as_dict() for e in search.effects_at(st.kept, st.theta)],
               "metrics": _strip(final_vals[0].metrics if len(final_vals) == 1 else [v.metrics for v in final_vals])},
        steps=st.steps, unexplained=unexplained, next_run=rec,
        null={"copies": null_copies, "step_factors": list(STEP_FACTORS), "level": ALPHA, "simulations": search.n_sim},
        cache={"reused": cache.reused - reused0, "simulated": cache.simulated - simulated0,
               "speculative": cache.speculative - spec0, "dir": None if cache.root is None else str(cache.root)},
        threshold={"level": ALPHA, "null_copies": null_copies, "test": "F(k, k B) on the null copies' gains, "
                   "Bonferroni over each step's candidates"},
        base_vals=base_vals, final_vals=final_vals)


def _strip(m):
    if isinstance(m, list):
        return [_strip(x) for x in m]
    return {k: v for k, v in m.items() if k not in ("phases", "worst_windows_position")}
